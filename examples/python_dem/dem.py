#!/usr/bin/env python3
"""A small bonded-sphere DEM that plays the DEM role of a drysim coupled run.

The physics is model.md section 7 (Yade's JCFpm as the thesis uses it), written with numpy so
it reads like the equations:

- bonds at the touching pairs of the packing (centre distance <= factor (R1 + R2)), force-free
  at bonding; k_n = 2 E R1 R2 / (R1 + R2), k_s = psi k_n;
- normal force k_n (overlap - overlap at bonding), tension allowed while bonded; mode 1 when the
  tension reaches F_n,max = sigma_t pi min(R)^2, mode 2 when the incremental shear force reaches
  c pi min(R)^2 + F_n tan(phi); a broken bond is a frictional contact without cohesion, from
  its bonding overlap or, with `contact_after_break = "reformed"`, re-formed at the overlap of
  the moment when it opens (JCFpm);
- frictionless walls (stiffness 2 E R) at the packing's extents, bottom and four sides;
- Cundall local damping, explicit integration, equilibrium when the unbalanced force ratio xi
  (thesis Eq. 6.10) drops below the tolerance;
- a particle without an intact bond is held: no force applied, it does not move.

The protocol lives in drysim_peer.py; this file is what you replace with your own DEM. Run by
the orchestrator as `dem.py serve --run-id ... --config ... --packing ... --work-dir ...`.
"""

from __future__ import annotations

import math
import signal
import sys
import time

import numpy as np

from drysim_peer import (
    BREAK_SHEAR,
    BREAK_TENSION,
    EXIT_FAILURE,
    DemPeer,
    PeerError,
    Setup,
    fail,
    read_config,
    read_packing,
    relaxation_converged,
    run_coupling,
    serve_arguments,
    write_run_files,
)


def _norm(v: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("ij,ij->i", v, v))


def _scatter(n: int, index: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Sums rows of `values` (k, 3) into an (n, 3) array at rows `index`."""
    return np.column_stack([np.bincount(index, values[:, c], minlength=n) for c in range(3)])


class BondedAggregate:
    """The bonded packing and its quasi-static relaxation."""

    def __init__(self, centres: np.ndarray, radii: np.ndarray, dem: dict):
        self.cfg = dem
        n = len(radii)
        self.pos = centres.copy()
        self.r = radii.copy()
        self.vel = np.zeros((n, 3))
        self.omega = np.zeros((n, 3))
        self.external = np.zeros((n, 3))
        E = dem["young_modulus"]
        # Masses as dem-proc: time step from the stiffest contact a particle can have (a wall,
        # 2 E R); with density scaling every particle gets the largest particle's time scale.
        mass = dem["density"] * 4.0 / 3.0 * math.pi * self.r**3
        t_crit = np.sqrt(mass / (2.0 * E * self.r))
        if dem["density_scaling"]:
            t = t_crit.max()
            mass = np.maximum(mass, t * t * 2.0 * E * self.r)
        else:
            t = t_crit.min()
        self.dt = dem["time_step_safety"] * t
        self.inv_mass = 1.0 / mass
        self.inv_inertia = 1.0 / (0.4 * mass * self.r**2)
        self.friction = math.tan(math.radians(dem["friction_angle_deg"]))
        self.lo = (self.pos - self.r[:, None]).min(axis=0)
        self.hi = (self.pos + self.r[:, None]).max(axis=0)
        # Bonds: touching pairs in (i, j) order, i < j; the bond id is the index.
        i, j, d = self._pairs_within(dem["bond_detection_factor"])
        self.bond_pairs = np.column_stack([i, j])
        self.skin = dem["neighbour_skin"] * self.r.mean()
        self._build_interactions(bonded=(i, j, self.r[i] + self.r[j] - d))
        area = math.pi * np.minimum(self.r[i], self.r[j]) ** 2
        scale = dem["strength_scale"]
        self.tensile = dem["tensile_strength"] * scale * area
        self.cohesion = dem["cohesion"] * scale * area
        self.weakest = float(self.tensile.min()) if len(self.tensile) else math.inf
        self.force_scale_reached = 0.0
        self.held = np.zeros(n, dtype=bool)
        self._update_held()

    # -- interactions ----------------------------------------------------------------------

    def _pairs_within(self, factor: float):
        """Pairs (i < j) with centre distance <= factor (R_i + R_j), and their distances."""
        n = len(self.r)
        ii, jj, dd = [], [], []
        for a in range(n - 1):
            d = self.pos[a + 1 :] - self.pos[a]
            dist = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
            hit = np.nonzero(dist <= factor * (self.r[a] + self.r[a + 1 :]))[0]
            ii.append(np.full(len(hit), a))
            jj.append(a + 1 + hit)
            dd.append(dist[hit])
        cat = lambda parts, t: np.concatenate(parts).astype(t) if parts else np.zeros(0, t)
        return cat(ii, np.int64), cat(jj, np.int64), cat(dd, np.float64)

    def _build_interactions(self, bonded=None):
        """Interaction list: every bond made (intact or broken) plus the unbonded pairs within
        the skin. Per interaction: i, j, k_n, reference overlap, shear force, bond id (-1 for
        none), intact flag."""
        i, j, _ = self._pairs_within(1.0 + self.skin / self.r.min())
        if bonded is not None:
            bi, bj, overlap0 = bonded
            self.n_bonds = len(bi)
            self.ref_bonds = overlap0
            self.intact_bonds = np.ones(len(bi), dtype=bool)
            self.shear_bonds = np.zeros((len(bi), 3))
        key_b = set(zip(self.bond_pairs[:, 0].tolist(), self.bond_pairs[:, 1].tolist()))
        keep = np.array([(a, b) not in key_b for a, b in zip(i.tolist(), j.tolist())], dtype=bool)
        ci, cj = i[keep], j[keep]
        old = getattr(self, "contacts", None)
        shear = np.zeros((len(ci), 3))
        if old is not None and len(old[0]):
            # Keep the shear history of contacts that stay in the list.
            index = {(a, b): k for k, (a, b) in enumerate(zip(old[0].tolist(), old[1].tolist()))}
            for k, (a, b) in enumerate(zip(ci.tolist(), cj.tolist())):
                if (a, b) in index:
                    shear[k] = self.shear_contacts[index[(a, b)]]
        self.contacts = (ci, cj)
        self.shear_contacts = shear
        self.built_at = self.pos.copy()
        E, r = self.cfg["young_modulus"], self.r
        self.kn_bonds = 2.0 * E * r[self.bond_pairs[:, 0]] * r[self.bond_pairs[:, 1]] / (
            r[self.bond_pairs[:, 0]] + r[self.bond_pairs[:, 1]]
        )
        self.kn_contacts = 2.0 * E * r[ci] * r[cj] / (r[ci] + r[cj])

    def _update_held(self):
        n = len(self.r)
        bonded = self.bond_pairs[self.intact_bonds]
        count = np.bincount(bonded.reshape(-1), minlength=n) if len(bonded) else np.zeros(n)
        newly = (count == 0) & ~self.held
        self.held |= count == 0
        self.vel[newly] = 0.0
        self.omega[newly] = 0.0

    # -- one step ----------------------------------------------------------------------------

    def _pair_forces(self, i, j, kn, ref, shear, bonded_intact):
        """Forces of pairs (i, j): the contact law of model.md section 7, vectorised.

        Returns the unit normals (k, 3), the mask of pairs in contact, normal force, |shear|,
        the shear force (k, 3) and the overlaps."""
        d = self.pos[j] - self.pos[i]
        dist = _norm(d)
        nrm = d / dist[:, None]
        overlap = self.r[i] + self.r[j] - dist
        stretch = overlap - ref
        touching = bonded_intact | (stretch > 0.0)
        # Old shear force turned into the new tangent plane, keeping its magnitude.
        old = _norm(shear)
        proj = shear - nrm * np.einsum("ij,ij->i", shear, nrm)[:, None]
        now = _norm(proj)
        ratio = np.divide(old, now, out=np.zeros_like(old), where=now > 0)
        shear = proj * ratio[:, None]
        # Increment: relative tangential velocity of the contact point times dt.
        vi = self.vel[i] + np.cross(self.omega[i], nrm * self.r[i][:, None])
        vj = self.vel[j] - np.cross(self.omega[j], nrm * self.r[j][:, None])
        vrel = vj - vi
        vt = vrel - nrm * np.einsum("ij,ij->i", vrel, nrm)[:, None]
        ks = self.cfg["stiffness_ratio"] * kn
        shear = shear - vt * (self.dt * ks)[:, None]
        shear[~touching] = 0.0
        fn = kn * stretch
        fs = _norm(shear)
        return nrm, touching, fn, fs, shear, overlap

    def step(self, stats: bool):
        """One explicit step; returns (xi, mean resultant, mean interaction force, max
        utilisation) when `stats`, and the list of (bond id, mode, position) broken."""
        n = len(self.r)
        if np.abs(self.pos - self.built_at).max() > 0.5 * self.skin:
            self._build_interactions()
        force = np.where(self.held[:, None], 0.0, self.external)
        torque = np.zeros((n, 3))
        broken = []
        contact_sum, loaded, max_util = 0.0, 0, 0.0
        # Bonds (intact and broken: a broken bond is a contact from its bonding distance).
        bi, bj = self.bond_pairs[:, 0], self.bond_pairs[:, 1]
        if len(bi):
            nrm, active, fn, fs, shear, overlap = self._pair_forces(
                bi, bj, self.kn_bonds, self.ref_bonds, self.shear_bonds, self.intact_bonds
            )
            intact = self.intact_bonds
            tension = intact & (-fn >= self.tensile)
            shearing = intact & ~tension & (fs >= self.cohesion + fn * self.friction)
            for k in np.nonzero(tension | shearing)[0]:
                a = int(bi[k])
                at = self.pos[a] + nrm[k] * (self.r[a] - 0.5 * overlap[k])
                mode = BREAK_TENSION if tension[k] else BREAK_SHEAR
                broken.append((int(k), mode, tuple(float(v) for v in at)))
            intact = intact & ~(tension | shearing)
            self.intact_bonds = intact
            # Unbonded (broken) bonds: unilateral, friction-limited.
            loose = ~intact
            active = intact | (loose & (fn > 0.0))
            if self.cfg["contact_after_break"] == "reformed":
                # dem-proc's PairState::follow_opening: a broken bond's contact without force
                # whose overlap fell below its zero-force overlap has it re-formed at
                # max(overlap, 0) (JCFpm re-creates such a contact at the overlap of the moment).
                follow = loose & ~active & (overlap < self.ref_bonds)
                self.ref_bonds[follow] = np.maximum(overlap[follow], 0.0)
            limit = np.where(loose, np.maximum(fn, 0.0) * self.friction, np.inf)
            over = loose & (fs > limit)
            shear[over] *= np.divide(limit[over], fs[over])[:, None]
            shear[~active] = 0.0
            fn = np.where(active, fn, 0.0)
            self.shear_bonds = shear
            f = nrm * fn[:, None] + shear
            force += _scatter(n, bj, f) - _scatter(n, bi, f)
            t = np.cross(nrm, shear)
            torque -= _scatter(n, bi, t * self.r[bi][:, None]) + _scatter(n, bj, t * self.r[bj][:, None])
            if stats:
                mag = _norm(f)
                contact_sum += float(mag[mag > 0].sum())
                loaded += int((mag > 0).sum())
                if intact.any():
                    max_util = float((np.abs(fn[intact]) / self.tensile[intact]).max())
        # Contacts that were never bonded.
        ci, cj = self.contacts
        if len(ci):
            nrm, active, fn, fs, shear, _ = self._pair_forces(
                ci, cj, self.kn_contacts, np.zeros(len(ci)), self.shear_contacts,
                np.zeros(len(ci), dtype=bool),
            )
            limit = np.maximum(fn, 0.0) * self.friction
            over = active & (fs > limit)
            shear[over] *= np.divide(limit[over], fs[over])[:, None]
            shear[~active] = 0.0
            fn = np.where(active, fn, 0.0)
            self.shear_contacts = shear
            f = nrm * fn[:, None] + shear
            force += _scatter(n, cj, f) - _scatter(n, ci, f)
            t = np.cross(nrm, shear)
            torque -= _scatter(n, ci, t * self.r[ci][:, None]) + _scatter(n, cj, t * self.r[cj][:, None])
            if stats:
                mag = _norm(f)
                contact_sum += float(mag[mag > 0].sum())
                loaded += int((mag > 0).sum())
        # Frictionless walls: bottom and the four sides.
        kw = 2.0 * self.cfg["young_modulus"] * self.r
        for axis, upper in ((0, False), (0, True), (1, False), (1, True), (2, False)):
            if upper:
                overlap = self.pos[:, axis] + self.r - self.hi[axis]
            else:
                overlap = self.lo[axis] - (self.pos[:, axis] - self.r)
            touch = overlap > 0.0
            fw = kw * np.where(touch, overlap, 0.0)
            force[:, axis] += -fw if upper else fw
            if stats:
                contact_sum += float(fw[touch].sum())
                loaded += int(touch.sum())
        if broken:
            self._update_held()
        # Cundall local damping, then integration; held particles stay.
        lam = self.cfg["local_damping"]
        damped_f = force - lam * np.abs(force) * np.sign(self.vel)
        damped_t = torque - lam * np.abs(torque) * np.sign(self.omega)
        moving = ~self.held
        self.vel[moving] += damped_f[moving] * (self.inv_mass[moving] * self.dt)[:, None]
        self.omega[moving] += damped_t[moving] * (self.inv_inertia[moving] * self.dt)[:, None]
        self.pos[moving] += self.vel[moving] * self.dt
        result = None
        if stats:
            mean_resultant = float(_norm(force[moving]).mean()) if moving.any() else 0.0
            mean_contact = contact_sum / loaded if loaded else 0.0
            if mean_contact > 0:
                xi = mean_resultant / mean_contact
            else:
                xi = math.inf if mean_resultant > 0 else 0.0
            result = (xi, mean_resultant, mean_contact, max_util)
        return result, broken

    def relax(self):
        """Steps until dem-proc's stopping rule holds at a check (drysim_peer's
        relaxation_converged: xi < tolerance, or the mean unbalanced force below tolerance x the
        mean interaction force of the last equilibrium, unless `follow_cascades` and a bond
        broke), checked after the first iteration and every check_interval, or max_iterations."""
        interval = self.cfg["check_interval"]
        iterations, converged, xi, util = 0, False, math.inf, 0.0
        broken = []
        while iterations < self.cfg["max_iterations"]:
            iterations += 1
            check = iterations % interval == 0 or iterations == 1
            stats, now_broken = self.step(check)
            broken += now_broken
            if stats is not None:
                xi, mean_resultant, mean_contact, max_util = stats
                util = max(util, max_util)
                if relaxation_converged(
                    xi, mean_resultant, self.cfg, self.force_scale_reached, bool(broken)
                ):
                    converged = True
                    self.force_scale_reached = mean_contact
                    break
        return iterations, converged, xi, util, broken

    # The engine side of drysim_peer.run_coupling.
    def apply_load(self, forces: np.ndarray) -> None:
        """The external forces (N, 3), N: set, not accumulated."""
        self.external = forces

    def positions(self) -> np.ndarray:
        return self.pos

    def intact_count(self) -> int:
        return int(self.intact_bonds.sum())


def serve(args) -> int:
    cfg = read_config(args.config)
    centres, radii = read_packing(args.packing)
    t = time.perf_counter()
    aggregate = BondedAggregate(centres, radii, cfg["dem"])
    timings = {"bonding": time.perf_counter() - t, "relax": 0.0, "exchange": 0.0, "output": 0.0}
    print(
        f"INFO bonded aggregate: {len(radii)} particles, {aggregate.n_bonds} bonds, "
        f"dt = {aggregate.dt:.3e} s",
        file=sys.stderr,
        flush=True,
    )
    setup = Setup.from_config(cfg, centres, radii, aggregate.n_bonds)
    with DemPeer.connect(args.run_id, setup) as peer:
        steps = run_coupling(peer, aggregate, cfg["dem"], timings)
    write_run_files(args.work_dir, aggregate.pos, timings)
    print(f"INFO run finished: {steps} steps", file=sys.stderr, flush=True)
    return 0


def main(argv: list[str]) -> int:
    # The orchestrator stops a peer with the Stop command; SIGTERM/SIGINT sent to this process
    # directly are turned into an orderly exit 130 by iceoryx2's handler (drysim_peer).
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    args = serve_arguments(argv, "bonded-sphere DEM peer for drysim (PROTOCOL.md)")
    try:
        return serve(args)
    except PeerError as e:
        return fail(str(e), e.code)
    except Exception as e:  # a bug: report it as an internal error, with its type
        return fail(f"internal error: {type(e).__name__}: {e}", EXIT_FAILURE)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
