/* The bonds of the LAMMPS adapter: dem-proc's pair law (model.md section 7, dem/src/contact/
 * law.rs) applied inside LAMMPS as fix external's callback, on every rank for its own atoms.
 *
 * Why here and not in a LAMMPS bond style: docs/external-engines.md ("The bonds"). Why C: the
 * callback runs every step; numpy costs ~0.4 ms per step on 163 bonds, this ~10 us.
 *
 * What the callback does each step, for every atom this rank owns:
 * - every bond of the atom, in bond-id order (one slot per bond in LAMMPS's per-atom array
 *   d2_bond, which LAMMPS carries with the atom between ranks: shear force x, y, z, intact
 *   flag, zero-force overlap): the pair law with breaking, evaluated for the pair (lower id,
 *   higher id) whichever end this rank owns, so both ends' ranks compute the same bits and
 *   keep the same state;
 * - its resultant summed as dem-proc sums it: the capillary force, its bond forces in bond-id
 *   order, then what LAMMPS has put into f (contacts of pairs never bonded), then the
 *   frictionless walls (dem-proc's: k = 2 E R times the overlap, at the packing's extents,
 *   bottom and four sides); the torque likewise from zero;
 * - dem-proc's integration step itself: Cundall local damping (F - lambda |F| sign(v) per
 *   component, undamped where v = 0) and v += (F_damped / m) dt, omega likewise, with dem-proc's
 *   masses and moments of inertia; then f and torque are zeroed, so that `fix nve/sphere` only
 *   moves, x += dt v, at the start of the next step (its half kicks add 0). So this must be the
 *   last fix that touches forces or velocities;
 * - held particles (no intact bond): no force, no torque, no velocity;
 * - at the step Python asked for, the terms of the unbalanced force ratio xi.
 * A LAMMPS step moves, then evaluates (and here kicks); a dem-proc iteration evaluates, kicks,
 * then moves. `run N pre no` does not evaluate again before its first step, so chunks of `run`
 * continue bit for bit as one run. A new load (capillary forces) must act from the next move on,
 * as dem-proc's relaxation starts by evaluating the current positions: drysim_reload redoes the
 * kick of the last evaluation with the new load (the pair law there does not depend on it).
 *
 * Plain C99, no LAMMPS headers: the adapter passes lammps_extract_atom and lammps_extract_global
 * of the wheel's library as function pointers and checks that tagint is 32-bit and bigint 64-bit
 * (LAMMPS's default LAMMPS_SMALLBIG). Compiled by setup.sh with -ffp-contract=off, so every
 * operation rounds as in examples/python_dem/pair_law.py (tested bit for bit). No I/O.
 */
#include <math.h>
#include <stdint.h>

typedef int64_t bigint;
typedef int32_t tagint;
typedef void *(*extract_fn)(void *lammps, const char *name);

enum { STATE = 5, INTACT = 3, REFERENCE = 4 };
enum { BREAK_NONE = 0, BREAK_TENSION = 1, BREAK_SHEAR = 2 };

/* Shared with Python (adapters/lammps/drysim_lammps.py, class Kernel): same order and types. */
struct kernel {
    void *lammps;
    extract_fn extract_atom;
    extract_fn extract_global;
    int64_t particles, bonds, slots;
    int64_t reformed;                   /* [dem] contact_after_break = "reformed" */
    const int64_t *bond_i, *bond_j;     /* per bond: its particles, lower id first */
    const double *kn, *ks;              /* per bond: stiffnesses (N/m) */
    const double *tensile, *cohesion;   /* per bond: F_n,max and c A (N) */
    const double *radius;               /* per particle */
    const double *inv_mass, *inv_inertia;  /* per particle, dem-proc's (density scaling) */
    const int64_t *slot_bond;           /* (particles, slots): bond id, -1 after the last */
    const int64_t *slot_other;          /* (particles, slots): the particle at the other end */
    double friction_tan, dt, young_modulus, damping;
    double lo[3], hi[3];                /* walls: bottom and four sides (no top) */
    const double *capillary;            /* (particles, 3), N, set by Python between runs */
    /* work and state kept between calls */
    int64_t *lookup;                    /* particle id -> local or ghost index, -1 */
    double *bond_force;                 /* (particles, slots, 3): last step's bond forces, by id */
    double *bond_torque;                /* (particles, 3): last step's bond torque sums, by id */
    double *velocity, *spin;            /* (particles, 3): v and omega the last step saw, by id */
    double *base_force, *base_torque;   /* (particles, 3): LAMMPS's part (pairs), by id */
    uint8_t *held;                      /* by id, for the atoms of this rank */
    int64_t last_step;
    int64_t check_at;                   /* step whose statistics to record, -1 for none */
    int64_t missing;                    /* bonds whose partner was not on this rank */
    int64_t repeated;                   /* calls for a step already evaluated (must stay 0) */
    /* breaks since Python last read them (on the rank owning the bond's lower-id end) */
    int64_t breaks, break_capacity;
    int64_t *break_step, *break_bond;
    int64_t *break_mode;
    double *break_at;                   /* (capacity, 3) contact point at failure */
    /* statistics of the check step */
    int64_t n_resultant, n_interaction;
    double *resultant;                  /* |resultant| of each free local particle */
    double *interaction;                /* |F| of each bond (once) and wall contact */
    double max_utilisation;             /* max |F_n| / F_n,max over intact bonds */
};

struct pair_out {
    double normal[3], force[3], arm[3];  /* unit normal i->j, force on j, n x F_s */
    double normal_force, overlap;
    int active, broke;
};

static double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static void cross3(const double *a, const double *b, double *out)
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

/* dem-proc's PairState::follow_opening for a pair without bond and without force: with the
 * "reformed" rule, an overlap below the reference re-forms it at max(overlap, 0). */
static void follow_opening(double overlap, double *reference, int reformed)
{
    if (reformed && overlap < *reference) *reference = overlap > 0.0 ? overlap : 0.0;
}

/* One step of one interaction, seen from j (law.rs): `shear`, `intact` and `reference` (the
 * zero-force overlap, m) are updated. */
static void pair_law(const double *xi, const double *xj, const double *vi, const double *vj,
                     const double *wi, const double *wj, double ri, double rj, double kn, double ks,
                     double *reference, int reformed, double *shear, int *intact, double tensile,
                     double cohesion, double friction_tan, double dt, struct pair_out *o)
{
    double d[3], n[3], a[3], b[3], ci[3], cj[3], vt[3];
    int k;
    for (k = 0; k < 3; k++) d[k] = xj[k] - xi[k];
    double dist2 = dot3(d, d);
    o->active = 0;
    o->broke = BREAK_NONE;
    o->normal_force = 0.0;
    o->overlap = 0.0;
    for (k = 0; k < 3; k++) o->normal[k] = o->force[k] = o->arm[k] = 0.0;
    if (!*intact) {
        double reach = ri + rj - *reference;
        if (dist2 >= reach * reach) {
            for (k = 0; k < 3; k++) shear[k] = 0.0;
            follow_opening((ri + rj) - sqrt(dist2), reference, reformed);
            return;
        }
    }
    double dist = sqrt(dist2);
    double inv = 1.0 / dist;
    for (k = 0; k < 3; k++) n[k] = d[k] * inv;
    /* The old shear force turned into the new tangent plane, with its magnitude. */
    double old = sqrt(dot3(shear, shear));
    if (old > 0.0) {
        double along = dot3(shear, n);
        double p[3];
        for (k = 0; k < 3; k++) p[k] = shear[k] - n[k] * along;
        double now = sqrt(dot3(p, p));
        for (k = 0; k < 3; k++) shear[k] = now > 0.0 ? p[k] * (old / now) : 0.0;
    }
    /* Increment: the relative tangential velocity of the contact points times dt. */
    for (k = 0; k < 3; k++) a[k] = n[k] * ri;
    cross3(wi, a, b);
    for (k = 0; k < 3; k++) ci[k] = vi[k] + b[k];
    for (k = 0; k < 3; k++) a[k] = n[k] * rj;
    cross3(wj, a, b);
    for (k = 0; k < 3; k++) cj[k] = vj[k] - b[k];
    double vrel[3];
    for (k = 0; k < 3; k++) vrel[k] = cj[k] - ci[k];
    double vn = dot3(vrel, n);
    for (k = 0; k < 3; k++) vt[k] = vrel[k] - n[k] * vn;
    for (k = 0; k < 3; k++) shear[k] -= (vt[k] * dt) * ks;
    double shear_norm = sqrt(dot3(shear, shear));
    double overlap = (ri + rj) - dist;
    double stretch = overlap - *reference;
    double fn = kn * stretch;
    o->overlap = overlap;
    for (k = 0; k < 3; k++) o->normal[k] = n[k];
    if (*intact) {
        if (-fn >= tensile) {
            *intact = 0;
            o->broke = BREAK_TENSION;
        } else if (shear_norm >= cohesion + fn * friction_tan) {
            *intact = 0;
            o->broke = BREAK_SHEAR;
        }
    }
    if (!*intact) {
        /* A frictional contact without cohesion (broken before or in this step). */
        if (stretch <= 0.0) {
            for (k = 0; k < 3; k++) shear[k] = 0.0;
            follow_opening(overlap, reference, reformed);
            return;
        }
        double limit = fn * friction_tan;
        if (shear_norm > limit) {
            for (k = 0; k < 3; k++) shear[k] = shear_norm > 0.0 ? shear[k] * (limit / shear_norm) : 0.0;
        }
    }
    o->active = 1;
    o->normal_force = fn;
    for (k = 0; k < 3; k++) o->force[k] = n[k] * fn + shear[k];
    cross3(n, shear, o->arm);
}

/* The law over k independent pairs given as (k, 3) and (k,) arrays: for the test against
 * pair_law.py. `broke` receives BREAK_NONE, BREAK_TENSION or BREAK_SHEAR per pair; `shear`,
 * `intact` and `reference` are updated as the law updates them. */
void drysim_pair_law_many(int64_t count, const double *xi, const double *xj, const double *vi,
                          const double *vj, const double *wi, const double *wj, const double *ri,
                          const double *rj, const double *kn, const double *ks,
                          double *reference, int64_t reformed, double *shear, int64_t *intact,
                          const double *tensile, const double *cohesion, double friction_tan,
                          double dt, double *force, double *arm, double *normal_force,
                          int64_t *active, int64_t *broke)
{
    for (int64_t p = 0; p < count; p++) {
        struct pair_out o;
        int flag = (int)intact[p];
        pair_law(xi + 3 * p, xj + 3 * p, vi + 3 * p, vj + 3 * p, wi + 3 * p, wj + 3 * p, ri[p],
                 rj[p], kn[p], ks[p], reference + p, (int)reformed, shear + 3 * p, &flag,
                 tensile[p], cohesion[p], friction_tan, dt, &o);
        intact[p] = flag;
        for (int k = 0; k < 3; k++) {
            force[3 * p + k] = o.force[k];
            arm[3 * p + k] = o.arm[k];
        }
        normal_force[p] = o.normal_force;
        active[p] = o.active;
        broke[p] = o.broke;
    }
}

/* Cundall local damping of one component (dem/src/engine/simulation.rs). */
static double damped(double f, double v, double lambda)
{
    if (v > 0.0) return f - lambda * fabs(f);
    if (v < 0.0) return f + lambda * fabs(f);
    return f;
}

static double *rows(struct kernel *K, const char *name)
{
    double **a = (double **)K->extract_atom(K->lammps, name);
    return a ? a[0] : 0;
}

/* dem-proc's integration of one particle: held, it stays (no force, no velocity); free, its
 * velocities get the damped force and torque in f and t (v += (F / m) dt). f, t and the
 * external force are zeroed, so that fix nve/sphere adds nothing and only moves. */
static void kick(struct kernel *K, int64_t p, int a, double *f, double *t, double *v, double *w,
                 double *fext)
{
    for (int k = 0; k < 3; k++) {
        if (K->held[p]) {
            v[3 * a + k] = w[3 * a + k] = 0.0;
        } else {
            v[3 * a + k] += f[3 * a + k] * K->inv_mass[p] * K->dt;
            w[3 * a + k] += t[3 * a + k] * K->inv_inertia[p] * K->dt;
        }
        f[3 * a + k] = t[3 * a + k] = 0.0;
        if (fext) fext[3 * a + k] = 0.0;
    }
}

/* The push of the walls on a sphere of radius `radius` at `x`, added to `force` as dem-proc's
 * wall loop adds it (one wall per axis can touch); with `record`, each contact's |F| is kept
 * for xi. */
static void walls(struct kernel *K, double radius, const double *x, double *force, int record)
{
    double kw = 2.0 * K->young_modulus * radius;
    for (int axis = 0; axis < 3; axis++) {
        double below = K->lo[axis] - (x[axis] - radius);
        if (below > 0.0) {
            double push = kw * below;
            force[axis] += push;
            if (record) K->interaction[K->n_interaction++] = push;
        }
        if (axis < 2) {
            double above = x[axis] + radius - K->hi[axis];
            if (above > 0.0) {
                double push = kw * above;
                force[axis] += -push;
                if (record) K->interaction[K->n_interaction++] = push;
            }
        }
    }
}

/* fix external's callback (FixExternal::FnPtr). */
void drysim_on_force(void *ptr, bigint step, int nlocal, tagint *id, double **x_rows, double **fext_rows)
{
    struct kernel *K = (struct kernel *)ptr;
    if (step == K->last_step) {
        /* A second evaluation of the same positions would add the shear increments twice. */
        K->repeated++;
        return;
    }
    int check = step == K->check_at;
    if (check) {
        K->n_resultant = K->n_interaction = 0;
        K->max_utilisation = 0.0;
    }
    if (nlocal <= 0) {
        K->last_step = step;
        return;
    }
    int nghost = *(int *)K->extract_global(K->lammps, "nghost");
    int total = nlocal + nghost;
    double *x = x_rows[0], *fext = fext_rows[0];
    double *v = rows(K, "v"), *w = rows(K, "omega"), *f = rows(K, "f"), *t = rows(K, "torque");
    double *state = rows(K, "d2_bond");
    /* Ghosts first, so that an atom's own index wins. */
    for (int m = total - 1; m >= 0; m--) K->lookup[id[m] - 1] = m;
    for (int a = 0; a < nlocal; a++) {
        int64_t p = id[a] - 1;
        double force[3], moment[3] = {0.0, 0.0, 0.0};
        for (int k = 0; k < 3; k++) force[k] = K->capillary[3 * p + k];
        int bonded = 0;
        for (int64_t s = 0; s < K->slots; s++) {
            int64_t b = K->slot_bond[p * K->slots + s];
            if (b < 0) break;
            int64_t m = K->lookup[K->slot_other[p * K->slots + s]];
            if (m < 0) {
                K->missing++;
                continue;
            }
            int own_is_i = p == K->bond_i[b];
            int64_t i = own_is_i ? a : m, j = own_is_i ? m : a;
            double *st = state + (a * K->slots + s) * STATE;
            int intact = st[INTACT] > 0.5;
            struct pair_out o;
            pair_law(x + 3 * i, x + 3 * j, v + 3 * i, v + 3 * j, w + 3 * i, w + 3 * j,
                     K->radius[K->bond_i[b]], K->radius[K->bond_j[b]], K->kn[b], K->ks[b],
                     st + REFERENCE, (int)K->reformed, st, &intact, K->tensile[b],
                     K->cohesion[b], K->friction_tan, K->dt, &o);
            st[INTACT] = intact ? 1.0 : 0.0;
            bonded += intact;
            double sign = own_is_i ? -1.0 : 1.0, r_own = K->radius[p];
            double *kept = K->bond_force + (p * K->slots + s) * 3;
            for (int k = 0; k < 3; k++) {
                kept[k] = sign * o.force[k];
                force[k] += kept[k];
                moment[k] += -o.arm[k] * r_own;
            }
            if (!own_is_i) continue;
            if (o.broke != BREAK_NONE && K->breaks < K->break_capacity) {
                int64_t e = K->breaks++;
                double ri = K->radius[K->bond_i[b]];
                K->break_step[e] = step;
                K->break_bond[e] = b;
                K->break_mode[e] = o.broke;
                for (int k = 0; k < 3; k++)
                    K->break_at[3 * e + k] = x[3 * i + k] + o.normal[k] * (ri - 0.5 * o.overlap);
            }
            if (check) {
                double mag = sqrt(dot3(o.force, o.force));
                if (o.active && mag > 0.0) K->interaction[K->n_interaction++] = mag;
                if (intact) {
                    double u = fabs(o.normal_force) / K->tensile[b];
                    if (u > K->max_utilisation) K->max_utilisation = u;
                }
            }
        }
        K->held[p] = bonded == 0;
        for (int k = 0; k < 3; k++) K->bond_torque[3 * p + k] = moment[k];
        double res[3];
        for (int k = 0; k < 3; k++) {
            K->base_force[3 * p + k] = f[3 * a + k];
            K->base_torque[3 * p + k] = t[3 * a + k];
            res[k] = force[k] + f[3 * a + k];
        }
        walls(K, K->radius[p], x + 3 * a, res, check);
        if (K->held[p]) {
            for (int k = 0; k < 3; k++) K->velocity[3 * p + k] = K->spin[3 * p + k] = 0.0;
            continue;
        }
        for (int k = 0; k < 3; k++) {
            /* The damped resultant, kicked into the velocities after the loop. */
            f[3 * a + k] = damped(res[k], v[3 * a + k], K->damping);
            t[3 * a + k] = damped(moment[k] + t[3 * a + k], w[3 * a + k], K->damping);
            K->velocity[3 * p + k] = v[3 * a + k];
            K->spin[3 * p + k] = w[3 * a + k];
        }
        if (check) K->resultant[K->n_resultant++] = sqrt(dot3(res, res));
    }
    for (int m = 0; m < total; m++) K->lookup[id[m] - 1] = -1;
    /* After every bond of this rank: the velocities the pair law read stay those the step
     * started with (as on the other ranks, whose ghosts of these atoms carry them). */
    for (int a = 0; a < nlocal; a++) kick(K, id[a] - 1, a, f, t, v, w, fext);
    K->last_step = step;
}

/* After Python changed the capillary forces between two runs: the kick of the last evaluation
 * again, from the velocities it saw, with the resultant under the new load (summed in the same
 * order). With `stats`, the |resultant| of each free local particle is recorded for xi (the
 * interaction terms stay those of the evaluation). */
void drysim_reload(struct kernel *K, int stats)
{
    int nlocal = *(int *)K->extract_global(K->lammps, "nlocal");
    tagint *id = (tagint *)K->extract_atom(K->lammps, "id");
    double *v = rows(K, "v"), *w = rows(K, "omega"), *f = rows(K, "f"), *t = rows(K, "torque");
    double *x = rows(K, "x");
    if (stats) K->n_resultant = 0;
    for (int a = 0; a < nlocal; a++) {
        int64_t p = id[a] - 1;
        if (K->held[p]) continue;
        double res[3];
        for (int k = 0; k < 3; k++) res[k] = K->capillary[3 * p + k];
        for (int64_t s = 0; s < K->slots && K->slot_bond[p * K->slots + s] >= 0; s++)
            for (int k = 0; k < 3; k++) res[k] += K->bond_force[(p * K->slots + s) * 3 + k];
        for (int k = 0; k < 3; k++) res[k] += K->base_force[3 * p + k];
        walls(K, K->radius[p], x + 3 * a, res, 0);
        for (int k = 0; k < 3; k++) {
            v[3 * a + k] = K->velocity[3 * p + k];
            w[3 * a + k] = K->spin[3 * p + k];
            f[3 * a + k] = damped(res[k], v[3 * a + k], K->damping);
            t[3 * a + k] = damped(K->bond_torque[3 * p + k] + K->base_torque[3 * p + k],
                                  w[3 * a + k], K->damping);
        }
        if (stats) K->resultant[K->n_resultant++] = sqrt(dot3(res, res));
        kick(K, p, a, f, t, v, w, 0);
    }
}
