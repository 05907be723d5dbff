//! The implicit relaxation (`dem.relaxation = "implicit"`): Newton iterations on the static
//! equilibrium of the bonded aggregate.
//!
//! Each iteration evaluates the residual (every particle's force and torque) with the pair law
//! of the explicit loop, at the current positions, the shear increments being the relative
//! tangential displacements of the contact points during the last iteration's move; then it
//! solves K dx = residual with the factored tangent stiffness K ([`Stiffness`]) and moves every
//! particle by dx, at most `implicit_step_limit` mean radii. The bonds are linear until one
//! breaks, so one iteration lands on the new equilibrium to ~1e-7 relative, except where K is
//! not the whole story: contacts that open or close, a contact sliding, a sphere rolling about
//! its neighbours (stiff only through its bond forces). The factor is kept from call to call
//! and refreshed when the force-carrying contacts, the wall contacts or the held particles
//! change, or when an iteration reduces the unbalanced force by less than
//! `implicit_refresh_ratio`.
//!
//! Bonds break only at equilibrium states: the iterations evaluate the law without breaking
//! ([`Breaking::Deferred`]); at an equilibrium where some bonds are over their strength, the one
//! that reached its strength first along the load path from the previous equilibrium (forces
//! interpolated linearly, the path of a linear system) breaks by the pair law, and the
//! iterations go on from there. An explicit relaxation breaks bonds at the states of its damped
//! dynamic path instead, which overshoots the static forces of a load step.

use super::RelaxOutcome;
use crate::contact::wall_stiffness;
use crate::engine::{
    Breaking, ContactKey, ContactSet, Simulation, StepStats, Stiffness, StiffnessError,
    StiffnessState, DOF,
};
use nalgebra::Vector3;
use run_config::DemConfig;

/// Diagonal regularisation of the stiffness matrix as a fraction of the mean pair stiffness:
/// far below the stiffness T / d that a bond force T gives a sphere rolling about its
/// neighbour (capillary forces of 1e-4 N on 0.2 mm spheres: ~1e-7 k_n), far above the
/// rounding of the factorisation (condition number ~1e11, error ~1e-5 of a step, which the
/// next iteration corrects).
const REGULARISATION: f64 = 1e-10;

/// Solves of one Newton step while contacts that the step closes are added to the matrix.
/// The additions only grow the set, so this ends; the cap only bounds the work of a step
/// that closes contacts one after another.
const CONTACT_SET_SOLVES: usize = 20;

/// The factor is refreshed when the residual asks for more than this many times its damping
/// (steps up to this many step limits, which the limit then cuts back).
const DAMPING_SLACK: f64 = 4.0;

/// Low-rank corrections of the factor (contacts that opened or closed since it was made) are
/// kept up to this many terms, and up to this many stored values (one vector of 6 N per
/// term); past either, the matrix is factored anew. A term costs one solve when it appears and
/// a dot product and an update per solve after; the factorisation of Mono 1000 costs ~20
/// solves.
const MAX_TERMS: usize = 48;
const CORRECTION_VALUES: usize = 8_000_000;

/// Bisection steps of the load fraction at which a bond reaches its shear strength (2^-60).
const FAILURE_BISECTIONS: usize = 60;

/// When a relaxation has converged (the same tests as the explicit relaxation).
#[derive(Clone, Copy, Debug)]
pub(super) struct Criterion {
    /// `unbalanced_force_tolerance`.
    pub tolerance: f64,
    /// Mean interaction force at the end of the last converged relaxation (N).
    pub force_scale: f64,
    /// `follow_cascades`: the absolute test is refused once a bond broke in the relaxation.
    pub follow_cascades: bool,
}

impl Criterion {
    /// `Some(absolute)` when `stats` meet xi < tol (`absolute` false) or mean unbalanced force
    /// < tol x force scale (`absolute` true; not with `follow_cascades` once `bond_broke`, a
    /// bond having broken since the relaxation began).
    pub(super) fn met(&self, stats: &StepStats, bond_broke: bool) -> Option<bool> {
        if stats.unbalanced_force_ratio < self.tolerance {
            Some(false)
        } else if !(self.follow_cascades && bond_broke)
            && stats.mean_resultant < self.tolerance * self.force_scale
        {
            Some(true)
        } else {
            None
        }
    }
}

/// The implicit solver's state kept between relaxations: the factor and its damping, the
/// contacts it treats as closed, and the start of the current load path.
#[derive(Clone, Debug)]
pub(super) struct ImplicitSolver {
    stiffness: Stiffness,
    /// The factor fits the current bonds and held particles, the contacts `assembled` and the
    /// damping `damping`.
    valid: bool,
    /// Damping on the diagonal of the factor (N/m).
    damping: f64,
    /// Contacts without bond closed in the factor.
    assembled: ContactSet,
    /// Contacts without bond closed in the factor with its low-rank corrections.
    corrected: ContactSet,
    /// Step limit of the current relaxation (m).
    cap: f64,
    /// Contacts without bond the current step treats as closed.
    closed: ContactSet,
    /// Residual, then step, per particle (force, torque / r_mean).
    step: Vec<f64>,
    /// Positions and shear forces at the start of the load path (the last equilibrium).
    path_pos: Vec<Vector3<f64>>,
    path_shear: Vec<Vector3<f64>>,
    /// Neighbour-list build the path's pair indices refer to.
    path_rebuild: u64,
    /// Positions, shear forces and zero-force overlaps (which a pair without bond that opens
    /// may re-form, `dem.contact_after_break`) before the current Newton step, to undo it.
    saved_pos: Vec<Vector3<f64>>,
    saved_shear: Vec<Vector3<f64>>,
    saved_reference: Vec<f64>,
    /// Neighbour-list build the saved shear forces refer to.
    saved_rebuild: u64,
}

/// What an [`ImplicitSolver`] carries from one relaxation to the next, as it goes into a
/// checkpoint (docs/restart.md): the factor (as the matrix it was made from, with its low-rank
/// corrections: [`StiffnessState`]), whether it is still valid, its damping and the contact
/// sets it was made and corrected for. Everything else of the solver is set at the start of
/// each relaxation (step limit, load path) or of each Newton step (residual, saved state,
/// contacts treated as closed). Without a valid factor the matrix is left out: the next step
/// assembles anew, from the aggregate's state alone.
#[derive(serde::Serialize, serde::Deserialize)]
struct ImplicitState {
    stiffness: StiffnessState,
    valid: bool,
    damping: f64,
    assembled: ContactSet,
    corrected: ContactSet,
}

impl serde::Serialize for ImplicitSolver {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        ImplicitState {
            stiffness: self.stiffness.state(self.valid),
            valid: self.valid,
            damping: self.damping,
            assembled: self.assembled.clone(),
            corrected: self.corrected.clone(),
        }
        .serialize(serializer)
    }
}

impl<'de> serde::Deserialize<'de> for ImplicitSolver {
    /// The solver of a checkpoint, its factor made again from the saved matrix (the same bits).
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let state = ImplicitState::deserialize(deserializer)?;
        let stiffness = Stiffness::from_state(state.stiffness).map_err(serde::de::Error::custom)?;
        if state.valid && !stiffness.factored() {
            return Err(serde::de::Error::custom(
                "saved implicit solver is valid but has no factored matrix",
            ));
        }
        let mut solver = Self::with_stiffness(stiffness);
        solver.valid = state.valid;
        solver.damping = state.damping;
        solver.assembled = state.assembled;
        solver.corrected = state.corrected;
        Ok(solver)
    }
}

impl ImplicitSolver {
    /// A solver for `sim` (rotations scaled by its mean radius).
    pub(super) fn new(sim: &Simulation) -> Self {
        let r = &sim.particles.radius;
        let mean = r.iter().sum::<f64>() / r.len().max(1) as f64;
        Self::with_stiffness(Stiffness::new(mean, REGULARISATION))
    }

    /// A solver without a valid factor around `stiffness`.
    fn with_stiffness(stiffness: Stiffness) -> Self {
        Self {
            stiffness,
            valid: false,
            damping: 0.0,
            assembled: ContactSet::default(),
            corrected: ContactSet::default(),
            cap: 0.0,
            closed: ContactSet::default(),
            step: Vec::new(),
            path_pos: Vec::new(),
            path_shear: Vec::new(),
            path_rebuild: u64::MAX,
            saved_pos: Vec::new(),
            saved_shear: Vec::new(),
            saved_reference: Vec::new(),
            saved_rebuild: u64::MAX,
        }
    }

    /// Newton iterations towards equilibrium under `sim`'s external forces, recording into
    /// `out` (iterations = force evaluations), at most `dem.implicit_iterations` of them and
    /// at most `dem.max_iterations` evaluations. Sets `out.converged` when the criterion is
    /// met. A step that does not reduce the mean unbalanced force is undone (when the pair list
    /// is unchanged) and ends the Newton iterations; the caller then finishes with explicit
    /// steps from the state left here.
    pub(super) fn relax(
        &mut self,
        sim: &mut Simulation,
        cfg: &DemConfig,
        criterion: Criterion,
        out: &mut RelaxOutcome,
    ) -> Result<(), StiffnessError> {
        let cap = cfg.implicit_step_limit * self.stiffness.scale();
        self.cap = cap;
        if self.stiffness.unknowns() != DOF * sim.particles.len() {
            // A solver of another aggregate (a state file not of this one): start afresh.
            self.valid = false;
        }
        let factorizations = self.stiffness.stats.factorizations;
        stop(sim);
        self.start_path(sim);
        let mut stats = sim.evaluate(Breaking::Deferred);
        record(out, &stats, true);
        let mut newton = 0u64;
        // Whether the last Newton step cut the mean unbalanced force below
        // `implicit_refresh_ratio` of its value before (true before the first step).
        let mut progress = true;
        loop {
            let capped = out.iterations >= cfg.max_iterations || newton >= cfg.implicit_iterations;
            if let Some(absolute) = criterion.met(&stats, !sim.breakages.is_empty()) {
                // The absolute criterion is looser than xi by the factor the interaction forces
                // fell below the scale (vanishing loads). A Newton iterate can meet it while it
                // still carries a self-balanced part of the old forces (a damped step leaves
                // the soft modes short of their equilibrium, and the bonds stretched with
                // them: 4 % of the loaded forces on Mono 37, docs/dem.md): while the steps
                // still make progress, they go on.
                if !(absolute && progress && !capped) {
                    if let Some(k) = self.first_failure(sim) {
                        // An equilibrium with a bond over its strength: break that one here.
                        self.start_path(sim);
                        stop(sim);
                        stats = sim.evaluate(Breaking::Only(k));
                        record(out, &stats, true);
                        self.valid = false;
                        progress = true;
                        continue;
                    }
                    out.converged = true;
                    out.converged_absolute = absolute;
                    break;
                }
            }
            if capped {
                break;
            }
            newton += 1;
            let held = sim.held_count();
            self.save(sim);
            let refreshed = self.solve_step(sim)?;
            limit_step(&mut self.step, sim, self.stiffness.scale(), cap);
            self.take_step(sim);
            let before = stats.mean_resultant;
            let after = sim.evaluate(Breaking::Deferred);
            if after.mean_resultant >= before {
                // The linearisation does not hold here (contacts, rolling, a stale factor):
                // back to the state before the step; its state is not one of the path, so
                // its bond utilisations are not recorded.
                self.valid = false;
                progress = false;
                if self.restore(sim) {
                    record(out, &after, false);
                    stop(sim);
                    stats = sim.evaluate(Breaking::Deferred);
                    record(out, &stats, true);
                } else {
                    // The pair list was rebuilt: the step stays.
                    record(out, &after, true);
                    stats = after;
                }
                if criterion.met(&stats, !sim.breakages.is_empty()).is_some() {
                    continue;
                }
                // Explicit steps take over.
                break;
            }
            record(out, &after, true);
            progress = after.mean_resultant <= cfg.implicit_refresh_ratio * before;
            stats = after;
            if !progress && !refreshed {
                // A slow iteration with a factor of an earlier state: refresh it here.
                self.valid = false;
            }
            if sim.held_count() != held {
                self.valid = false;
            }
        }
        stop(sim);
        out.factorizations = self.stiffness.stats.factorizations - factorizations;
        Ok(())
    }

    /// Work of the factor so far, and its entries.
    pub(super) fn work(&self) -> (crate::engine::StiffnessStats, usize) {
        (self.stiffness.stats, self.stiffness.factor_entries())
    }

    /// Remembers positions, shear forces and zero-force overlaps before a Newton step.
    fn save(&mut self, sim: &Simulation) {
        self.saved_pos.clone_from(&sim.particles.pos);
        self.saved_shear.clear();
        self.saved_shear
            .extend(sim.pairs.iter().map(|p| p.state.shear));
        self.saved_reference.clear();
        self.saved_reference
            .extend(sim.pairs.iter().map(|p| p.state.reference_overlap));
        self.saved_rebuild = sim.neighbour_rebuilds();
    }

    /// Puts back the state of [`ImplicitSolver::save`]; false (and nothing changed) when the
    /// pair list was rebuilt since, so that the saved shear forces no longer match it.
    fn restore(&self, sim: &mut Simulation) -> bool {
        if self.saved_rebuild != sim.neighbour_rebuilds()
            || self.saved_shear.len() != sim.pairs.len()
        {
            return false;
        }
        sim.particles.pos.clone_from(&self.saved_pos);
        for ((pair, &shear), &reference) in sim
            .pairs
            .iter_mut()
            .zip(&self.saved_shear)
            .zip(&self.saved_reference)
        {
            pair.state.shear = shear;
            pair.state.reference_overlap = reference;
        }
        true
    }

    /// The step of the last evaluation into `self.step`: K dx = residual, K with the contacts
    /// that touch now and those the step closes, re-solving while the step closes more. The
    /// contacts that differ from the factor's enter as low-rank corrections
    /// ([`Stiffness::correct`]) while they are few. The factor carries a damping
    /// (Levenberg-Marquardt) of the largest residual force over the step limit, set when it
    /// is made and refreshed when the residual asks for more than [`DAMPING_SLACK`] times
    /// it: the soft modes (spheres rolling about their neighbours, stiff only through their
    /// bond forces, and the aggregate sliding along its walls) then move at most about one
    /// step limit per iteration, while the damping is negligible against the bond stiffnesses
    /// (~1e-6 of k_n for capillary forces), which leaves the elastic part of the step exact. A
    /// slow iteration refreshes the factor, and with it the damping. Returns true when the
    /// factor was refreshed for this step.
    fn solve_step(&mut self, sim: &Simulation) -> Result<bool, StiffnessError> {
        let mut refreshed = false;
        self.closed = touching(sim);
        if self.assembled.rebuild != sim.neighbour_rebuilds() {
            self.valid = false;
        }
        let max_terms = (CORRECTION_VALUES / (DOF * sim.particles.len()).max(1)).min(MAX_TERMS);
        self.residual(sim);
        let wanted = largest_force(&self.step) / self.cap;
        if self.damping * DAMPING_SLACK < wanted {
            self.valid = false;
        }
        for _ in 0..CONTACT_SET_SOLVES {
            if self.valid && self.closed != self.corrected {
                let changes = differences(&self.assembled, &self.closed);
                if Stiffness::terms_needed(&changes) > max_terms
                    || !self.stiffness.correct(sim, &changes)
                {
                    self.valid = false;
                } else {
                    self.corrected.clone_from(&self.closed);
                }
            }
            if !self.valid {
                self.damping = wanted;
                self.stiffness.assemble(sim, &self.closed, self.damping)?;
                self.assembled.clone_from(&self.closed);
                self.corrected.clone_from(&self.closed);
                self.valid = true;
                refreshed = true;
            }
            self.residual(sim);
            self.stiffness.solve(&mut self.step);
            if !self.close_reached(sim) {
                break;
            }
        }
        Ok(refreshed)
    }

    /// The residual into `self.step`: per particle that is not held, its force and torque /
    /// r_mean, plus, for every contact treated as closed that is still open, the spring force
    /// of its (negative) overlap, so that the linear step closes it exactly.
    fn residual(&mut self, sim: &Simulation) {
        let scale = self.stiffness.scale();
        let p = &sim.particles;
        let n = p.len();
        self.step.clear();
        self.step.resize(DOF * n, 0.0);
        for i in 0..n {
            if p.held[i] {
                continue;
            }
            let s = &mut self.step[DOF * i..DOF * (i + 1)];
            s[..3].copy_from_slice(p.force[i].as_slice());
            let t = p.torque[i] / scale;
            s[3..].copy_from_slice(t.as_slice());
        }
        for (k, pair) in sim.pairs.iter().enumerate() {
            if pair.state.bond.is_some() || self.closed.pairs.get(k) != Some(&true) {
                continue;
            }
            let (i, j) = (pair.i as usize, pair.j as usize);
            let d = p.pos[j] - p.pos[i];
            let dist = d.norm();
            let stretch = p.radius[i] + p.radius[j] - dist - pair.state.reference_overlap;
            if stretch < 0.0 {
                let f = d * (pair.kn * stretch / dist);
                for (particle, sign) in [(j, 1.0), (i, -1.0)] {
                    if !p.held[particle] {
                        for a in 0..3 {
                            self.step[DOF * particle + a] += sign * f[a];
                        }
                    }
                }
            }
        }
        let young = sim.material.young_modulus;
        for (w, i) in self.closed.closed_walls(sim) {
            let overlap = wall_overlap(w, p.pos[i][w.axis], p.radius[i]);
            if overlap < 0.0 && !p.held[i] {
                let f = wall_stiffness(young, p.radius[i]) * overlap;
                self.step[DOF * i + w.axis] += if w.upper { -f } else { f };
            }
        }
    }

    /// Adds to `closed` every contact without bond that `self.step` makes touch; returns
    /// whether there was one.
    fn close_reached(&mut self, sim: &Simulation) -> bool {
        let p = &sim.particles;
        let step = &self.step;
        let du = |i: usize| {
            let s = &step[DOF * i..DOF * i + 3];
            Vector3::new(s[0], s[1], s[2])
        };
        let mut added = false;
        for (k, pair) in sim.pairs.iter().enumerate() {
            if pair.state.bond.is_some() || self.closed.pairs[k] {
                continue;
            }
            let (i, j) = (pair.i as usize, pair.j as usize);
            let d = p.pos[j] + du(j) - p.pos[i] - du(i);
            let reach = p.radius[i] + p.radius[j] - pair.state.reference_overlap;
            if d.norm_squared() < reach * reach {
                self.closed.pairs[k] = true;
                added = true;
            }
        }
        for ((w, candidates), closed) in sim
            .walls
            .list
            .iter()
            .zip(sim.wall_candidates())
            .zip(self.closed.walls.iter_mut())
        {
            for (&i, c) in candidates.iter().zip(closed.iter_mut()) {
                let i = i as usize;
                if !*c && wall_overlap(w, p.pos[i][w.axis] + du(i)[w.axis], p.radius[i]) > 0.0 {
                    *c = true;
                    added = true;
                }
            }
        }
        added
    }

    /// Moves every particle that is not held by its part of `self.step` (already limited).
    /// The velocities are set to the move / dt so that the next evaluation's shear increment
    /// is this move.
    fn take_step(&self, sim: &mut Simulation) {
        let scale = self.stiffness.scale();
        let dt = sim.dt;
        let p = &mut sim.particles;
        for i in 0..p.len() {
            if p.held[i] {
                continue;
            }
            let s = &self.step[DOF * i..DOF * (i + 1)];
            let du = Vector3::new(s[0], s[1], s[2]);
            let dtheta = Vector3::new(s[3], s[4], s[5]) / scale;
            p.pos[i] += du;
            p.vel[i] = du / dt;
            p.ang_vel[i] = dtheta / dt;
        }
    }

    /// Remembers the current state as the start of the load path of the next failure.
    fn start_path(&mut self, sim: &Simulation) {
        self.path_pos.clone_from(&sim.particles.pos);
        self.path_shear.clear();
        self.path_shear
            .extend(sim.pairs.iter().map(|p| p.state.shear));
        self.path_rebuild = sim.neighbour_rebuilds();
    }

    /// Of the bonds over their strength at the last evaluation, the pair whose bond reached
    /// its strength first on the straight path from the start state to now (smallest load
    /// fraction; the first in pair order on a tie). Without a usable path (the pair list was
    /// rebuilt since), the most overloaded one.
    fn first_failure(&self, sim: &Simulation) -> Option<usize> {
        let over = sim.overloaded();
        let first = over.first()?;
        let friction_tan = sim.material.friction_tan;
        if self.path_rebuild != sim.neighbour_rebuilds() {
            let ratio =
                |b: &crate::contact::Breakage, k: usize| {
                    let bond = sim.pairs[k].state.bond?;
                    Some((-b.normal_force / bond.strength.tensile).max(
                        b.shear_force / bond.strength.shear_limit(b.normal_force, friction_tan),
                    ))
                };
            return over
                .iter()
                .filter_map(|(k, b)| ratio(b, *k).map(|r| (*k, r)))
                .fold(None, |best: Option<(usize, f64)>, (k, r)| match best {
                    Some((_, rb)) if rb >= r => best,
                    _ => Some((k, r)),
                })
                .map(|(k, _)| k)
                .or(Some(first.0));
        }
        let p = &sim.particles;
        let mut best: Option<(usize, f64)> = None;
        for &(k, _) in over {
            let pair = &sim.pairs[k];
            let Some(bond) = pair.state.bond else {
                continue;
            };
            let (i, j) = (pair.i as usize, pair.j as usize);
            let rsum = p.radius[i] + p.radius[j];
            let normal_force = |pos: &[Vector3<f64>]| {
                pair.kn * (rsum - (pos[j] - pos[i]).norm() - pair.state.reference_overlap)
            };
            let (fn0, fn1) = (normal_force(&self.path_pos), normal_force(&p.pos));
            let (s0, s1) = (self.path_shear[k], pair.state.shear);
            let at = |lambda: f64| {
                let fnl = fn0 + lambda * (fn1 - fn0);
                let fs = (s0 + (s1 - s0) * lambda).norm();
                bond.failure(fnl, fs, friction_tan).is_some()
            };
            let lambda = if at(0.0) {
                0.0
            } else {
                let (mut lo, mut hi) = (0.0, 1.0);
                for _ in 0..FAILURE_BISECTIONS {
                    let mid = 0.5 * (lo + hi);
                    if at(mid) {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                hi
            };
            if best.is_none_or(|(_, l)| lambda < l) {
                best = Some((k, lambda));
            }
        }
        best.map(|(k, _)| k)
    }
}

/// The contacts whose state differs between `from` and `to`: (contact, closed in `to`), in
/// the order of the pair list, then of the walls and their candidates.
fn differences(from: &ContactSet, to: &ContactSet) -> Vec<(ContactKey, bool)> {
    let mut out = Vec::new();
    for (k, (a, b)) in from.pairs.iter().zip(&to.pairs).enumerate() {
        if a != b {
            out.push((ContactKey::Pair(k), *b));
        }
    }
    for (w, (fa, fb)) in from.walls.iter().zip(&to.walls).enumerate() {
        for (c, (a, b)) in fa.iter().zip(fb).enumerate() {
            if a != b {
                out.push((ContactKey::Wall(w, c), *b));
            }
        }
    }
    out
}

/// The contacts without bond that touch now.
fn touching(sim: &Simulation) -> ContactSet {
    let p = &sim.particles;
    let pairs = sim
        .pairs
        .iter()
        .map(|pair| {
            let (i, j) = (pair.i as usize, pair.j as usize);
            let reach = p.radius[i] + p.radius[j] - pair.state.reference_overlap;
            pair.state.bond.is_none() && (p.pos[j] - p.pos[i]).norm_squared() < reach * reach
        })
        .collect();
    let walls = sim
        .walls
        .list
        .iter()
        .zip(sim.wall_candidates())
        .map(|(w, candidates)| {
            candidates
                .iter()
                .map(|&i| wall_overlap(w, p.pos[i as usize][w.axis], p.radius[i as usize]) > 0.0)
                .collect()
        })
        .collect();
    ContactSet {
        rebuild: sim.neighbour_rebuilds(),
        pairs,
        walls,
    }
}

/// Largest force of a residual vector (N): the largest |F| of its particles.
fn largest_force(residual: &[f64]) -> f64 {
    residual
        .chunks_exact(DOF)
        .map(|s| (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt())
        .fold(0.0, f64::max)
}

/// Limits `step` to `cap` (m) of displacement and of rotation times radius per particle
/// (rotations scaled by `scale`), the displacement and rotation of a particle scaled by one
/// factor so that a rolling step stays a rolling step. A safety net: the damping of the solve
/// keeps steps near the limit already.
fn limit_step(step: &mut [f64], sim: &Simulation, scale: f64, cap: f64) -> bool {
    let p = &sim.particles;
    let mut limited = false;
    for (s, &r) in step.chunks_exact_mut(DOF).zip(&p.radius) {
        let moved = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        let turned = (s[3] * s[3] + s[4] * s[4] + s[5] * s[5]).sqrt() / scale * r;
        let largest = moved.max(turned);
        if largest > cap {
            let f = cap / largest;
            s.iter_mut().for_each(|v| *v *= f);
            limited = true;
        }
    }
    limited
}

/// Overlap of a sphere of radius `r` at coordinate `x` (on the wall's axis) with wall `w` (m,
/// positive when they interpenetrate).
fn wall_overlap(w: &crate::engine::Wall, x: f64, r: f64) -> f64 {
    if w.upper {
        x + r - w.position
    } else {
        w.position - (x - r)
    }
}

/// Sets every velocity to zero: a state at rest, whose next evaluation adds no shear.
fn stop(sim: &mut Simulation) {
    sim.particles
        .vel
        .iter_mut()
        .for_each(|v| *v = Vector3::zeros());
    sim.particles
        .ang_vel
        .iter_mut()
        .for_each(|v| *v = Vector3::zeros());
}

/// Records one evaluation's statistics into the outcome (as a check of the explicit loop);
/// the bond utilisations only of a state the solver keeps (`kept`), not of an undone step.
fn record(out: &mut RelaxOutcome, stats: &StepStats, kept: bool) {
    out.iterations += 1;
    out.unbalanced_force_ratio = stats.unbalanced_force_ratio;
    out.mean_unbalanced_force = stats.mean_resultant;
    out.mean_interaction_force = stats.mean_contact_force;
    if kept {
        out.max_bond_utilisation = out.max_bond_utilisation.max(stats.max_bond_utilisation);
        out.max_shear_utilisation = out.max_shear_utilisation.max(stats.max_shear_utilisation);
    }
}
