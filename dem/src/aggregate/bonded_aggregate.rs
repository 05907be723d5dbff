//! [`BondedAggregate`]: bonds at the contacts of a packing, relaxed under external forces.

use super::implicit::{Criterion, ImplicitSolver};
use crate::contact::{Bond, BondId, BondStrength, Breakage, PairState};
use crate::engine::{BrokenBond, Particles, Simulation, Wall, Walls};
use crate::error::DemError;
use nalgebra::Vector3;
use protocol::messages::BreakMode;
use protocol::packing::Packing;
use run_config::{DemConfig, Relaxation};

/// Result of one [`BondedAggregate::relax`].
#[derive(Clone, Debug, PartialEq)]
pub struct RelaxOutcome {
    /// True when the relaxation reached equilibrium: xi < `dem.unbalanced_force_tolerance`, or
    /// the mean unbalanced force below that tolerance times the aggregate's force scale (not
    /// after a break with `dem.follow_cascades`; see [`BondedAggregate::relax`]).
    pub converged: bool,
    /// True when it was the absolute criterion (mean unbalanced force against the force scale)
    /// that was met while xi was not.
    pub converged_absolute: bool,
    /// Iterations done: explicit time steps, or force evaluations of the implicit solve.
    pub iterations: u64,
    /// Numeric factorisations of the stiffness matrix (implicit relaxation; 0 otherwise).
    pub factorizations: u64,
    /// True when the Newton iterations of the implicit relaxation stopped short of the
    /// criterion and explicit steps finished this call.
    pub explicit_fallback: bool,
    /// xi (Eq. 6.10) at the last check.
    pub unbalanced_force_ratio: f64,
    /// Bonds broken during this call, in the order they failed (`step` counts the steps of
    /// the aggregate since [`BondedAggregate::new`]).
    pub broken: Vec<BrokenBond>,
    /// Largest |F_n| / F_n,max over intact bonds seen at the checks of this call (-).
    pub max_bond_utilisation: f64,
    /// Largest |F_s| / F_s,max over intact bonds seen at the checks of this call (-).
    pub max_shear_utilisation: f64,
    /// Intact bonds after the call.
    pub intact_bonds: usize,
    /// Mean |resultant| over the particles that are not held, at the last check (N).
    pub mean_unbalanced_force: f64,
    /// Mean |F_ij| over the interactions carrying force, at the last check (N).
    pub mean_interaction_force: f64,
    /// Particles held after the call (no intact bond; see [`BondedAggregate::new`]).
    pub held_particles: usize,
    /// Held particles with a non-zero external force set: forces the model does not apply.
    pub held_loaded: usize,
    /// Largest |external force| on a held particle (N, after `force_scale`), not applied.
    pub held_max_force: f64,
}

/// Bond statistics since [`BondedAggregate::new`] (model.md sec. 8). The coupled run's
/// `damage.json` is built by the orchestrator from the DEM's reports, not from this.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BondDamage {
    /// Bonds made at construction.
    pub initiated: usize,
    /// Broken in tension (mode 1).
    pub broken_tension: usize,
    /// Broken in shear (mode 2).
    pub broken_shear: usize,
    /// (broken_tension + broken_shear) / initiated (-), 0 without bonds.
    pub damage_fraction: f64,
    /// Largest |F_n| / F_n,max ever seen at a check (-).
    pub max_bond_utilisation: f64,
}

/// One bond made by [`BondedAggregate::new`] and what became of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct BondStatus {
    /// Its two particles, lower id first.
    pub particles: [u32; 2],
    /// How it broke; `None` while intact.
    pub broken: Option<BreakMode>,
}

/// What the relaxations since [`BondedAggregate::new`] did: how they ended and the held
/// particles they met (largest counts of any call).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RelaxationSummary {
    /// Calls of [`BondedAggregate::relax`].
    pub relaxations: u64,
    /// Iterations of all of them.
    pub iterations: u64,
    /// Stiffness factorisations of all of them (implicit relaxation).
    pub factorizations: u64,
    /// Calls of the implicit relaxation that explicit steps finished.
    pub explicit_fallbacks: u64,
    /// Calls that stopped at `max_iterations` without converging.
    pub unconverged: u64,
    /// Calls that converged by the absolute criterion while xi was not met.
    pub converged_absolute: u64,
    /// Largest number of held particles after a call.
    pub held_particles: usize,
    /// Largest number of held particles with a non-zero external force in a call.
    pub held_loaded: usize,
    /// Largest |external force| on a held particle (N, after `force_scale`), not applied.
    pub held_max_force: f64,
}

impl RelaxationSummary {
    fn add(&mut self, o: &RelaxOutcome) {
        self.relaxations += 1;
        self.iterations += o.iterations;
        self.factorizations += o.factorizations;
        self.explicit_fallbacks += u64::from(o.explicit_fallback);
        self.unconverged += u64::from(!o.converged);
        self.converged_absolute += u64::from(o.converged_absolute);
        self.held_particles = self.held_particles.max(o.held_particles);
        self.held_loaded = self.held_loaded.max(o.held_loaded);
        self.held_max_force = self.held_max_force.max(o.held_max_force);
    }
}

/// A packing whose touching pairs are bonded, held by frictionless walls on the bottom and the
/// four sides (top open), relaxed quasi-statically under one external force per particle.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct BondedAggregate {
    sim: Simulation,
    cfg: DemConfig,
    /// Every bond made, indexed by [`BondId`], broken ones included.
    bonds: Vec<BondStatus>,
    /// Smallest F_n,max of the bonds made; `None` without bonds.
    min_tensile_strength: Option<f64>,
    max_external: f64,
    damage: BondDamage,
    relaxations: RelaxationSummary,
    /// Force scale of the absolute convergence criterion: the mean interaction force at the
    /// end of the last converged relaxation (N), 0 before the first.
    force_scale_reached: f64,
    /// The implicit relaxation's factor and its corrections, kept between calls; in a
    /// checkpoint as the matrix it was made from (the factor is made again on reading, to
    /// the bit: `ImplicitSolver`'s serde).
    implicit: Option<ImplicitSolver>,
}

impl BondedAggregate {
    /// Bonds at touching pairs of the packing (centre distance <= `bond_detection_factor`
    /// (R1 + R2)), reference distance = current, so no bond starts with a force; frictionless
    /// non-cohesive walls at the packing extents on the bottom (z min) and the four sides, top
    /// open. Strengths are sigma_t and c times `strength_scale`.
    ///
    /// Particles without any bond (rattlers), and later every particle whose last bond breaks,
    /// are held where they are: no external force is applied to them and they do not move,
    /// while their contacts still push the neighbours that run into them. Nothing in the model
    /// can balance a force on such a particle (walls and broken bonds only push, liquid
    /// bridges are not modelled): it would accelerate until it hit something or left through
    /// the open top, and the relaxation would never reach equilibrium. The forces they would
    /// have received are reported in [`RelaxOutcome`] (`held_loaded`, `held_max_force`).
    pub fn new(packing: &Packing, cfg: &DemConfig) -> Result<Self, DemError> {
        cfg.validate()?;
        let spheres = packing.spheres();
        let centres: Vec<Vector3<f64>> = spheres.iter().map(|s| s.centre.into()).collect();
        let radii: Vec<f64> = spheres.iter().map(|s| s.radius).collect();
        let mean_radius = radii.iter().sum::<f64>() / radii.len() as f64;
        let max_radius = radii.iter().copied().fold(0.0, f64::max);
        let (lo, hi) = packing.extents();
        // The neighbour list must see every pair the detection factor can bond.
        let detection_reach = (cfg.bond_detection_factor - 1.0).max(0.0) * 2.0 * max_radius;
        let skin = (cfg.neighbour_skin * mean_radius).max(2.0 * detection_reach);
        let mut sim = Simulation::from_config(
            Particles::new(centres, radii),
            Walls::box_faces(lo, hi, false),
            cfg,
            cfg.friction_tan(),
            skin,
        );
        let sigma_t = cfg.tensile_strength * cfg.strength_scale;
        let cohesion = cfg.cohesion * cfg.strength_scale;
        let touching = sim.touching_pairs(cfg.bond_detection_factor);
        let mut min_tensile: Option<f64> = None;
        let mut bonds = Vec::with_capacity(touching.len());
        let mut k = 0;
        for (i, j, overlap) in touching {
            while (sim.pairs[k].i, sim.pairs[k].j) != (i, j) {
                k += 1;
            }
            let r = &sim.particles.radius;
            let strength = BondStrength::new(r[i as usize], r[j as usize], sigma_t, cohesion);
            min_tensile = Some(min_tensile.map_or(strength.tensile, |m| m.min(strength.tensile)));
            let id = BondId(bonds.len() as u32);
            sim.pairs[k].state = PairState::bonded(Bond { id, strength }, overlap);
            bonds.push(BondStatus {
                particles: [i, j],
                broken: None,
            });
        }
        sim.hold_unbonded();
        Ok(Self {
            sim,
            cfg: cfg.clone(),
            damage: BondDamage {
                initiated: bonds.len(),
                ..BondDamage::default()
            },
            bonds,
            min_tensile_strength: min_tensile,
            max_external: 0.0,
            relaxations: RelaxationSummary::default(),
            force_scale_reached: 0.0,
            implicit: None,
        })
    }

    /// Intact bonds now.
    pub fn bond_count(&self) -> usize {
        self.sim.intact_bonds()
    }

    /// Bonds made by [`BondedAggregate::new`].
    pub fn bonds_initiated(&self) -> usize {
        self.bonds.len()
    }

    /// Number of particles N.
    pub fn particle_count(&self) -> usize {
        self.sim.particles.len()
    }

    /// Time step (s).
    pub fn time_step(&self) -> f64 {
        self.sim.dt
    }

    /// Interactions in the neighbour list (bonded, touching or within the skin).
    pub fn interaction_count(&self) -> usize {
        self.sim.pairs.len()
    }

    /// SETS (does not accumulate) the external force of every particle, multiplied by
    /// `force_scale`: `forces` = [fx0, fy0, fz0, fx1, ...] (N), length 3 N.
    pub fn set_external_forces(&mut self, forces: &[f64]) -> Result<(), DemError> {
        let n = self.particle_count();
        if forces.len() != 3 * n {
            return Err(DemError::ForceLength {
                expected: 3 * n,
                found: forces.len(),
            });
        }
        if let Some((k, &value)) = forces.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(DemError::ForceNotFinite {
                particle: k / 3,
                component: k % 3,
                value,
            });
        }
        let scale = self.cfg.force_scale;
        let mut max_external = 0.0f64;
        for (ext, f) in self
            .sim
            .particles
            .external
            .iter_mut()
            .zip(forces.chunks_exact(3))
        {
            *ext = Vector3::new(f[0] * scale, f[1] * scale, f[2] * scale);
            max_external = max_external.max(ext.norm());
        }
        self.max_external = max_external;
        Ok(())
    }

    /// Relaxes to equilibrium under the forces set, by `dem.relaxation`: explicit damped steps
    /// (default) or Newton iterations of the implicit solve (module `implicit`). Either stops
    /// at a check (every evaluation of the implicit solve; every `check_interval` explicit
    /// steps and after the first) when xi < tol (`unbalanced_force_tolerance`, Eq. 6.10), or
    /// the mean unbalanced force is below tol times the force scale, or at `max_iterations`.
    ///
    /// The force scale is the mean interaction force (xi's denominator) at the end of the last
    /// converged relaxation. xi alone is ill-conditioned once the external forces have
    /// (nearly) vanished, as in the last coupling step of a drying run: the interaction forces
    /// then relax towards zero together with the resultants and their ratio stays of order 1.
    /// The absolute criterion stops the relaxation when the residual forces are negligible
    /// against the forces the aggregate carried at its last equilibrium. It is looser than xi
    /// only in a call in which mean |F_ij| falls below that scale, by the factor it falls;
    /// when the load changes little from one call to the next both are the same test. (A
    /// running maximum over all equilibria would loosen every later step in which the
    /// aggregate carries less than at its peak.) A second force-free call in a row starts
    /// with a scale that is itself ~0 and relies on xi alone.
    ///
    /// With `dem.follow_cascades` the absolute criterion is refused for the rest of a call once
    /// a bond broke in it: the interaction forces drop with the broken bond's while the load it
    /// carried is still on its way through the aggregate, so the scale of the last
    /// equilibrium would stop the call before that load reaches (and possibly breaks) the next
    /// bond. Such a call ends by xi, or at `max_iterations`.
    pub fn relax(&mut self) -> RelaxOutcome {
        // Placeholders until the first iteration, which is always a check
        // (`max_iterations` >= 1).
        let mut outcome = RelaxOutcome {
            converged: false,
            converged_absolute: false,
            iterations: 0,
            factorizations: 0,
            explicit_fallback: false,
            unbalanced_force_ratio: f64::INFINITY,
            broken: Vec::new(),
            max_bond_utilisation: 0.0,
            max_shear_utilisation: 0.0,
            intact_bonds: 0,
            mean_unbalanced_force: f64::INFINITY,
            mean_interaction_force: 0.0,
            held_particles: 0,
            held_loaded: 0,
            held_max_force: 0.0,
        };
        let criterion = Criterion {
            tolerance: self.cfg.unbalanced_force_tolerance,
            force_scale: self.force_scale_reached,
            follow_cascades: self.cfg.follow_cascades,
        };
        match self.cfg.relaxation {
            Relaxation::Explicit => self.relax_explicit(criterion, &mut outcome),
            Relaxation::Implicit => {
                let solver = self
                    .implicit
                    .get_or_insert_with(|| ImplicitSolver::new(&self.sim));
                if solver
                    .relax(&mut self.sim, &self.cfg, criterion, &mut outcome)
                    .is_err()
                {
                    // The matrix is positive definite by construction; should rounding still
                    // defeat the factorisation, the next call starts with a new solver.
                    self.implicit = None;
                }
                if !outcome.converged && outcome.iterations < self.cfg.max_iterations {
                    // The Newton iterations stopped short of the criterion: explicit steps
                    // finish from where they left off.
                    outcome.explicit_fallback = true;
                    self.relax_explicit(criterion, &mut outcome);
                }
            }
        }
        if outcome.converged {
            self.force_scale_reached = outcome.mean_interaction_force;
        }
        self.finish(outcome)
    }

    /// Explicit damped steps until `criterion` is met at a check or `max_iterations`.
    fn relax_explicit(&mut self, criterion: Criterion, outcome: &mut RelaxOutcome) {
        let interval = self.cfg.check_interval;
        let start = outcome.iterations;
        while outcome.iterations < self.cfg.max_iterations {
            outcome.iterations += 1;
            let done = outcome.iterations - start;
            let check = done.is_multiple_of(interval) || done == 1;
            if let Some(stats) = self.sim.step(check) {
                outcome.unbalanced_force_ratio = stats.unbalanced_force_ratio;
                outcome.mean_unbalanced_force = stats.mean_resultant;
                outcome.mean_interaction_force = stats.mean_contact_force;
                outcome.max_bond_utilisation =
                    outcome.max_bond_utilisation.max(stats.max_bond_utilisation);
                outcome.max_shear_utilisation = outcome
                    .max_shear_utilisation
                    .max(stats.max_shear_utilisation);
                if let Some(absolute) = criterion.met(&stats, !self.sim.breakages.is_empty()) {
                    outcome.converged = true;
                    outcome.converged_absolute = absolute;
                    break;
                }
            }
        }
    }

    /// Books the failures and held particles of a relaxation into the aggregate's records.
    fn finish(&mut self, mut outcome: RelaxOutcome) -> RelaxOutcome {
        outcome.broken = std::mem::take(&mut self.sim.breakages);
        for b in &outcome.broken {
            match b.failure.mode {
                BreakMode::Tension => self.damage.broken_tension += 1,
                BreakMode::Shear => self.damage.broken_shear += 1,
                // This DEM's break rule always knows the mode (model.md 7).
                BreakMode::Unknown => {}
            }
            self.bonds[b.bond.index()].broken = Some(b.failure.mode);
        }
        outcome.intact_bonds = self.sim.intact_bonds();
        let p = &self.sim.particles;
        for (ext, _) in p.external.iter().zip(&p.held).filter(|(_, &h)| h) {
            outcome.held_particles += 1;
            let f = ext.norm();
            if f > 0.0 {
                outcome.held_loaded += 1;
                outcome.held_max_force = outcome.held_max_force.max(f);
            }
        }
        self.damage.max_bond_utilisation = self
            .damage
            .max_bond_utilisation
            .max(outcome.max_bond_utilisation);
        let broken = self.damage.broken_tension + self.damage.broken_shear;
        self.damage.damage_fraction = if self.damage.initiated > 0 {
            broken as f64 / self.damage.initiated as f64
        } else {
            0.0
        };
        self.relaxations.add(&outcome);
        outcome
    }

    /// The intact bonds whose forces in the current state reach their strength, with those
    /// forces (see `Simulation::bonds_over_strength`): none after a converged relaxation.
    pub fn bonds_over_strength(&self) -> Vec<(BondId, Breakage)> {
        self.sim
            .bonds_over_strength()
            .into_iter()
            .filter_map(|(k, b)| self.sim.pairs[k].state.bond.map(|bond| (bond.id, b)))
            .collect()
    }

    /// Particle centres (m), indexed by particle id.
    pub fn positions(&self) -> &[Vector3<f64>] {
        &self.sim.particles.pos
    }

    /// Particle radii (m), indexed by particle id.
    pub fn radii(&self) -> &[f64] {
        &self.sim.particles.radius
    }

    /// Per bond made ([`BondId`] order), the force it carries in the current state (N, global
    /// frame: k_n x stretch along the unit vector from its lower to its higher particle, plus
    /// its shear force), `None` once broken.
    pub fn bond_forces(&self) -> Vec<Option<Vector3<f64>>> {
        let p = &self.sim.particles;
        let mut out = vec![None; self.bonds.len()];
        for pair in &self.sim.pairs {
            let Some(bond) = pair.state.bond else {
                continue;
            };
            let (i, j) = (pair.i as usize, pair.j as usize);
            let d = p.pos[j] - p.pos[i];
            let dist = d.norm();
            let stretch = p.radius[i] + p.radius[j] - dist - pair.state.reference_overlap;
            out[bond.id.index()] = Some(d * (pair.kn * stretch / dist) + pair.state.shear);
        }
        out
    }

    /// Writes the centres as [x0, y0, z0, x1, ...] (m) into `out` of length 3 N.
    pub fn write_positions(&self, out: &mut [f64]) -> Result<(), DemError> {
        let n = self.particle_count();
        if out.len() != 3 * n {
            return Err(DemError::PositionLength {
                expected: 3 * n,
                found: out.len(),
            });
        }
        for (o, x) in out.chunks_exact_mut(3).zip(&self.sim.particles.pos) {
            o.copy_from_slice(x.as_slice());
        }
        Ok(())
    }

    /// The walls (bottom and four sides) with the normal force each carried in the last
    /// iteration (N).
    pub fn walls(&self) -> &[Wall] {
        &self.sim.walls.list
    }

    /// Smallest F_n,max among the bonds made (N, with `strength_scale`); `None` without bonds.
    pub fn min_tensile_strength(&self) -> Option<f64> {
        self.min_tensile_strength
    }

    /// Largest |external force| currently set (N, after `force_scale`).
    pub fn max_external_force(&self) -> f64 {
        self.max_external
    }

    /// Pi = max |F_cap| / min F_n,max (model.md sec. 8) for the forces currently set (-);
    /// `None` without bonds.
    pub fn load_ratio(&self) -> Option<f64> {
        self.min_tensile_strength.map(|s| self.max_external / s)
    }

    /// Two-way coupling (model.md section 9): from now on a particle without an intact bond
    /// is held only while it touches no other particle (walls do not count: see
    /// `Simulation::release_touching`); in contact it moves under its contacts and its
    /// external force.
    pub fn release_touching(&mut self) {
        self.sim.release_touching();
    }

    /// Held particles (no intact bond; with [`BondedAggregate::release_touching`] also no
    /// contact), by id.
    pub fn held(&self) -> &[bool] {
        &self.sim.particles.held
    }

    /// The force scale of the absolute convergence criterion now (N): the mean interaction
    /// force at the end of the last converged relaxation; see [`BondedAggregate::relax`].
    pub fn convergence_force_scale(&self) -> f64 {
        self.force_scale_reached
    }

    /// Bonds initiated, broken by mode, damage and the largest utilisation so far.
    pub fn damage(&self) -> BondDamage {
        self.damage
    }

    /// Every bond made at the start, indexed by [`BondId`], broken ones included, with how it
    /// broke ([`RelaxOutcome::broken`] says when).
    pub fn bonds(&self) -> &[BondStatus] {
        &self.bonds
    }

    /// The implicit relaxation's work so far (analyses, factorisations, solves) and the
    /// entries of its current factor; `None` before its first call (or with `explicit`).
    pub fn implicit_work(&self) -> Option<(crate::engine::StiffnessStats, usize)> {
        self.implicit.as_ref().map(|s| s.work())
    }

    /// How the relaxations so far ended, and the held particles they met.
    pub fn relaxations(&self) -> RelaxationSummary {
        self.relaxations
    }
}
