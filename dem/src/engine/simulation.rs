//! The time loop: contact forces, wall forces, Cundall local damping, explicit integration.
//!
//! The loop is free of I/O and logging; bond failures are collected into
//! [`Simulation::breakages`] for the caller to report.

use super::contact_loop::{
    gather_chunk, pair_chunk, Breaking, ChunkReport, GatherInputs, Incidence, PairForce,
    PairInputs, PairWork, PAIR_CHUNK, PARTICLE_CHUNK,
};
use super::workers::Workers;
use super::{Inertia, NeighbourList, Particles, Walls};
use crate::contact::{normal_stiffness, wall_stiffness, BondId, Breakage, PairState};
use nalgebra::Vector3;
use rayon::prelude::*;
use run_config::{ContactAfterBreak, DemConfig};

/// One chunk of the pair kernel: its index, pairs, per-pair work and report.
type PairChunk<'a> = (
    usize,
    (
        (
            (&'a mut [Interaction], &'a mut [PairWork]),
            &'a mut [PairForce],
        ),
        &'a mut ChunkReport,
    ),
);
/// One chunk of the gather kernel: its index, forces and torques.
type ParticleChunk<'a> = (usize, (&'a mut [Vector3<f64>], &'a mut [Vector3<f64>]));
/// One chunk of the integration: its index, positions, velocities and angular velocities.
type StateChunk<'a> = (
    usize,
    (
        (&'a mut [Vector3<f64>], &'a mut [Vector3<f64>]),
        &'a mut [Vector3<f64>],
    ),
);

/// Material constants of the contact law.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Material {
    /// Elastic modulus E (Pa).
    pub young_modulus: f64,
    /// k_s / k_n (-).
    pub stiffness_ratio: f64,
    /// tan(phi) of the interparticle friction angle (-). Walls are frictionless.
    pub friction_tan: f64,
}

impl Material {
    /// The `[dem]` stiffnesses with interparticle friction `friction_tan` = tan(phi).
    pub fn from_config(dem: &DemConfig, friction_tan: f64) -> Self {
        Self {
            young_modulus: dem.young_modulus,
            stiffness_ratio: dem.stiffness_ratio,
            friction_tan,
        }
    }
}

/// A pair of particles in the neighbour list, with its carried state.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Interaction {
    /// Lower particle id.
    pub i: u32,
    /// Higher particle id.
    pub j: u32,
    /// Normal stiffness k_n of the pair (N/m), from the radii (kept in step with them by
    /// [`Simulation::refresh_pairs`] and [`Simulation::scale_radii`]).
    pub kn: f64,
    /// Shear force, reference overlap and bond.
    pub state: PairState,
}

/// A bond that failed: which, where, when and how.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BrokenBond {
    /// The bond.
    pub bond: BondId,
    /// Its two particles, lower id first.
    pub particles: [u32; 2],
    /// Contact point at failure (m): on the line of centres, between the surfaces.
    pub position: Vector3<f64>,
    /// Step of the simulation in which it failed (counted from its start, 0-based).
    pub step: u64,
    /// Mode and forces at failure.
    pub failure: Breakage,
}

/// Sums evaluated during a step when asked for.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepStats {
    /// xi of thesis Eq. 6.10: mean |F_tot,i| over the particles that are not held / mean |F_ij|
    /// over interactions that carry force (particle pairs and sphere-wall contacts). 0 when
    /// nothing carries or feels a force, infinite when particles feel forces but no interaction
    /// carries any.
    pub unbalanced_force_ratio: f64,
    /// Mean |F_tot,i| over the particles that are not held (N).
    pub mean_resultant: f64,
    /// Mean |F_ij| (N).
    pub mean_contact_force: f64,
    /// Interactions that carried force (pairs + wall contacts).
    pub loaded_interactions: usize,
    /// max |F_n| / F_n,max over intact bonds (-).
    pub max_bond_utilisation: f64,
    /// max |F_s| / F_s,max over intact bonds (-).
    pub max_shear_utilisation: f64,
}

/// Spheres, walls and their interactions, advanced by explicit steps.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Simulation {
    /// Particle state.
    pub particles: Particles,
    /// Walls.
    pub walls: Walls,
    /// Interactions sorted by (i, j).
    pub pairs: Vec<Interaction>,
    /// Contact constants.
    pub material: Material,
    /// Zero-force overlap of a pair without bond once it opens (`dem.contact_after_break`;
    /// [`crate::contact::PairState::follow_opening`]). [`Simulation::new`]: the default, re-formed.
    pub contact_after_break: ContactAfterBreak,
    /// How masses and the time step follow from the radii.
    pub inertia: Inertia,
    /// Cundall local damping coefficient (-).
    pub damping: f64,
    /// Time step (s).
    pub dt: f64,
    /// Bond failures since the caller last drained this.
    pub breakages: Vec<BrokenBond>,
    /// Steps (and force evaluations) done.
    pub steps: u64,
    neighbours: NeighbourList,
    /// Per wall, the particles that can touch it until the next neighbour-list rebuild.
    wall_candidates: Vec<Vec<u32>>,
    /// Intact bonds per particle, maintained only when unbonded particles are held.
    bonds_of: Vec<u32>,
    /// Whether a particle is held as soon as it has no intact bond.
    hold_unbonded: bool,
    /// Whether an unbonded particle in contact moves (see [`Simulation::release_touching`]).
    release_touching: bool,
    /// Per pair, the geometry of the last force evaluation (reused buffer).
    work: Vec<PairWork>,
    /// Per pair, the force of the last evaluation (reused buffer).
    forces: Vec<PairForce>,
    /// Per chunk of pairs, its failures and utilisations of the last evaluation.
    reports: Vec<ChunkReport>,
    /// Each particle's pairs, for the force sums.
    incidence: Incidence,
    /// Bonds over their strength that the last evaluation was not allowed to break, in pair
    /// order (pair index, forces).
    overloaded: Vec<(usize, Breakage)>,
    /// Threads for the loops over pairs and particles. Not in a checkpoint: a restored
    /// simulation runs on one thread until told otherwise, with the same results (the loops
    /// are bit-identical for any thread count).
    #[serde(skip)]
    workers: Workers,
    /// Mean interaction force of the last evaluation with statistics (N).
    last_mean_contact_force: f64,
}

/// Force statistics summed over one step's interactions (pairs, then walls).
#[derive(Clone, Copy, Debug, Default)]
struct ForceSums {
    /// Sum of |F_ij| over the interactions that carry force (N).
    contact: f64,
    /// Their number.
    loaded: usize,
    /// max |F_n| / F_n,max over intact bonds.
    max_utilisation: f64,
    /// max |F_s| / F_s,max over intact bonds.
    max_shear_utilisation: f64,
}

impl ForceSums {
    /// The step's statistics, with the sum of |resultant| over the `moving` particles.
    fn into_stats(self, resultant_sum: f64, moving: usize) -> StepStats {
        let mean_resultant = resultant_sum / moving.max(1) as f64;
        let mean_contact_force = if self.loaded > 0 {
            self.contact / self.loaded as f64
        } else {
            0.0
        };
        let xi = if mean_contact_force > 0.0 {
            mean_resultant / mean_contact_force
        } else if mean_resultant > 0.0 {
            f64::INFINITY
        } else {
            0.0
        };
        StepStats {
            unbalanced_force_ratio: xi,
            mean_resultant,
            mean_contact_force,
            loaded_interactions: self.loaded,
            max_bond_utilisation: self.max_utilisation,
            max_shear_utilisation: self.max_shear_utilisation,
        }
    }
}

/// Damps one force component against the velocity (Cundall): F - lambda |F| sign(v).
#[inline(always)]
fn damped(f: f64, v: f64, lambda: f64) -> f64 {
    if v > 0.0 {
        f - lambda * f.abs()
    } else if v < 0.0 {
        f + lambda * f.abs()
    } else {
        f
    }
}

impl Simulation {
    /// A simulation of `particles` inside `walls`, with Cundall damping `damping` (-) and
    /// Verlet skin `skin` (m); sets the masses and the stable time step from `inertia`. The
    /// loops run on one thread until [`Simulation::set_threads`].
    pub fn new(
        mut particles: Particles,
        walls: Walls,
        material: Material,
        inertia: Inertia,
        damping: f64,
        skin: f64,
    ) -> Self {
        let dt = particles.set_masses(&inertia, material.young_modulus);
        let mut sim = Self {
            particles,
            walls,
            pairs: Vec::new(),
            material,
            contact_after_break: ContactAfterBreak::default(),
            inertia,
            damping,
            dt,
            breakages: Vec::new(),
            steps: 0,
            neighbours: NeighbourList::new(skin),
            wall_candidates: Vec::new(),
            bonds_of: Vec::new(),
            hold_unbonded: false,
            release_touching: false,
            work: Vec::new(),
            forces: Vec::new(),
            reports: Vec::new(),
            incidence: Incidence::default(),
            overloaded: Vec::new(),
            workers: Workers::single(),
            last_mean_contact_force: 0.0,
        };
        sim.refresh_pairs();
        sim
    }

    /// [`Simulation::new`] with the stiffnesses, masses and damping of `[dem]`, friction
    /// `friction_tan` = tan(phi), and the threads of `dem.threads` (used from
    /// `dem.parallel_min_particles` particles on).
    pub fn from_config(
        particles: Particles,
        walls: Walls,
        dem: &DemConfig,
        friction_tan: f64,
        skin: f64,
    ) -> Self {
        let material = Material::from_config(dem, friction_tan);
        let inertia = Inertia::from_config(dem);
        let mut sim = Self::new(particles, walls, material, inertia, dem.local_damping, skin);
        sim.contact_after_break = dem.contact_after_break;
        sim.set_threads(dem.threads, dem.parallel_min_particles);
        sim
    }

    /// Runs the loops over pairs and particles on `threads` threads when there are at least
    /// `min_particles` particles (one thread below). Results are bit-identical for any thread
    /// count: every pair and every particle is computed alone and the sums over a particle's
    /// pairs are taken in pair order.
    pub fn set_threads(&mut self, threads: usize, min_particles: usize) {
        self.workers = Workers::new(threads, min_particles);
    }

    /// Threads the loops run on for this aggregate (1 below the size threshold).
    pub fn threads(&self) -> usize {
        self.workers.threads_for(self.particles.len())
    }

    /// Per wall (in the order of [`Walls::list`]), the particles that can touch it until the
    /// next neighbour-list rebuild.
    pub fn wall_candidates(&self) -> &[Vec<u32>] {
        &self.wall_candidates
    }

    /// Number of neighbour-list rebuilds so far.
    pub fn neighbour_rebuilds(&self) -> u64 {
        self.neighbours.rebuilds
    }

    /// From now on, every particle without an intact bond is held: it keeps its position, gets
    /// no external force and is not integrated, while its contacts still push its neighbours.
    /// A particle whose last bond breaks is held from that step on (`update_held`, after the
    /// failures of each force pass).
    /// Nothing in the model can balance a force on such a particle (walls and broken bonds act
    /// in compression only, liquid bridges are not modelled), so it would accelerate away and
    /// no equilibrium would exist. Call after the bonds are made.
    pub fn hold_unbonded(&mut self) {
        let n = self.particles.len();
        self.bonds_of = vec![0; n];
        for pair in &self.pairs {
            if pair.state.bond.is_some() {
                self.bonds_of[pair.i as usize] += 1;
                self.bonds_of[pair.j as usize] += 1;
            }
        }
        self.hold_unbonded = true;
        for i in 0..n {
            if self.bonds_of[i] == 0 {
                self.hold(i);
            }
        }
    }

    /// With [`Simulation::hold_unbonded`]: a particle without an intact bond is held only while
    /// it touches no other particle; in contact it moves under its contacts and its external
    /// force (two-way coupling, model.md section 9: the contacts can balance it). Walls do not
    /// count: they are frictionless and flat, so a particle pulled along one would slide
    /// without end (out through the open top); a particle sliding off a sphere loses the
    /// contact and is held. Re-decided after every force pass.
    pub fn release_touching(&mut self) {
        self.release_touching = true;
    }

    /// After a force pass with [`Simulation::release_touching`]: holds the unbonded particles
    /// without contact and frees those in contact (adding the external force they were not
    /// given this pass).
    fn hold_untouched(&mut self) {
        // Only unbonded particles are decided here, so only their own pairs are looked at
        // (through the incidence), not every pair of the aggregate: this runs after every
        // force pass.
        for i in 0..self.particles.len() {
            if self.bonds_of[i] != 0 {
                continue;
            }
            let p = &self.particles;
            let touches = self.incidence.of(i).iter().any(|&e| {
                let k = (e >> 1) as usize;
                // The work entry first: most pairs of a rattler do not touch, and their
                // (larger) interaction is then not loaded.
                let w = &self.work[k];
                w.touching && {
                    let pair = &self.pairs[k];
                    let reach = p.radius[pair.i as usize] + p.radius[pair.j as usize]
                        - pair.state.reference_overlap;
                    w.distance < reach
                }
            });
            if touches != p.held[i] {
                continue;
            }
            if touches {
                let p = &mut self.particles;
                p.held[i] = false;
                p.force[i] += p.external[i];
            } else {
                self.hold(i);
            }
        }
    }

    /// The held-particle rule after bond failures, the one place that applies it: for the
    /// failures recorded from `breakages[first..]` (in pair order), each particle whose last
    /// intact bond is gone is held from now on.
    fn update_held(&mut self, first: usize) {
        if !self.hold_unbonded {
            return;
        }
        for b in first..self.breakages.len() {
            for k in self.breakages[b].particles {
                let k = k as usize;
                self.bonds_of[k] -= 1;
                if self.bonds_of[k] == 0 {
                    self.hold(k);
                }
            }
        }
    }

    fn hold(&mut self, i: usize) {
        let p = &mut self.particles;
        p.held[i] = true;
        p.vel[i] = Vector3::zeros();
        p.ang_vel[i] = Vector3::zeros();
    }

    /// Number of held particles.
    pub fn held_count(&self) -> usize {
        self.particles.held.iter().filter(|&&h| h).count()
    }

    /// Rebuilds the candidate pairs, keeping the state of pairs that stay and of every bonded
    /// pair (bonds never leave the list while intact), and the wall candidates.
    pub fn refresh_pairs(&mut self) {
        let candidates = self.neighbours.build(&self.particles, &self.walls);
        self.neighbours.build_wall_candidates(
            &self.particles,
            &self.walls,
            &mut self.wall_candidates,
        );
        let old = std::mem::take(&mut self.pairs);
        let mut merged = Vec::with_capacity(candidates.len());
        let mut o = 0;
        for &(i, j) in &candidates {
            while o < old.len() && (old[o].i, old[o].j) < (i, j) {
                if old[o].state.bond.is_some() {
                    merged.push(old[o]);
                }
                o += 1;
            }
            if o < old.len() && (old[o].i, old[o].j) == (i, j) {
                merged.push(old[o]);
                o += 1;
            } else {
                merged.push(Interaction {
                    i,
                    j,
                    kn: 0.0,
                    state: PairState::contact(),
                });
            }
        }
        merged.extend(old[o..].iter().filter(|p| p.state.bond.is_some()));
        self.pairs = merged;
        self.update_stiffnesses();
        self.incidence.build(self.particles.len(), &self.pairs);
        self.work.resize(self.pairs.len(), PairWork::default());
        self.forces.resize(self.pairs.len(), PairForce::default());
        self.reports
            .resize_with(self.pairs.len().div_ceil(PAIR_CHUNK), ChunkReport::default);
    }

    /// Multiplies every radius by `factor` (packing growth) and updates the pair stiffnesses,
    /// the masses and the time step. Radii must only change through here: the contact loop
    /// reads the cached k_n.
    pub fn scale_radii(&mut self, factor: f64) {
        for r in self.particles.radius.iter_mut() {
            *r *= factor;
        }
        self.update_stiffnesses();
        self.dt = self
            .particles
            .set_masses(&self.inertia, self.material.young_modulus);
    }

    fn update_stiffnesses(&mut self) {
        let (e, rad) = (self.material.young_modulus, &self.particles.radius);
        for pair in self.pairs.iter_mut() {
            pair.kn = normal_stiffness(e, rad[pair.i as usize], rad[pair.j as usize]);
        }
    }

    /// One explicit step: forces of the current positions and velocities, then one damped
    /// integration. Returns the statistics of this step's forces when `stats` is true.
    pub fn step(&mut self, stats: bool) -> Option<StepStats> {
        let stats = self.forces_and_stats(stats, Breaking::Immediate);
        self.integrate();
        self.steps += 1;
        stats
    }

    /// One evaluation of the forces at the current positions without moving anything (the
    /// residual of the implicit solve). The velocities are read as the displacement of the
    /// last move divided by `dt`: the shear increment of this evaluation is the relative
    /// tangential displacement of the contact points during that move. `breaking` says which
    /// bonds may break; [`Simulation::overloaded`] lists those kept intact over their strength.
    pub fn evaluate(&mut self, breaking: Breaking) -> StepStats {
        let stats = self.forces_and_stats(true, breaking);
        self.steps += 1;
        stats.unwrap_or_default()
    }

    /// Bonds that the last evaluation found over their strength but was not allowed to break
    /// (pair index, forces), in pair order.
    pub fn overloaded(&self) -> &[(usize, Breakage)] {
        &self.overloaded
    }

    /// Mean |F_ij| over the interactions that carried force in the last evaluation with
    /// statistics (N), 0 before.
    pub fn last_mean_contact_force(&self) -> f64 {
        self.last_mean_contact_force
    }

    /// Whether pair `k` carried force in the last evaluation.
    pub fn pair_active(&self, k: usize) -> bool {
        self.work.get(k).is_some_and(|w| w.active)
    }

    fn forces_and_stats(&mut self, stats: bool, breaking: Breaking) -> Option<StepStats> {
        if self.neighbours.needs_rebuild(&self.particles, &self.walls) {
            self.refresh_pairs();
        }
        let mut sums = ForceSums::default();
        self.compute_forces(stats, breaking, &mut sums);
        stats.then(|| {
            let (resultant_sum, moving) = self.resultant_sum();
            let stats = sums.into_stats(resultant_sum, moving);
            self.last_mean_contact_force = stats.mean_contact_force;
            stats
        })
    }

    /// Sets every particle's force and torque for the current state: external force (zero for
    /// held particles), pair forces, wall forces. Holds particles whose last bond breaks in
    /// this pass and records the breakages. Adds the force statistics to `sums` if `stats`.
    fn compute_forces(&mut self, stats: bool, breaking: Breaking, sums: &mut ForceSums) {
        self.pair_forces(stats, breaking, sums);
        self.wall_forces(stats, sums);
        if self.release_touching && self.hold_unbonded {
            self.hold_untouched();
        }
    }

    /// The contact loop (module `contact_loop`): the pair kernel over chunks of pairs, the
    /// failures in pair order, the held rule, then each particle's force and torque.
    fn pair_forces(&mut self, stats: bool, breaking: Breaking, sums: &mut ForceSums) {
        let threads = self.workers.threads_for(self.particles.len());
        let p = &self.particles;
        let input = PairInputs {
            pos: &p.pos,
            vel: &p.vel,
            ang_vel: &p.ang_vel,
            radius: &p.radius,
            dt: self.dt,
            stiffness_ratio: self.material.stiffness_ratio,
            friction_tan: self.material.friction_tan,
            after_break: self.contact_after_break,
            step: self.steps,
            breaking,
            stats,
        };
        let run = |(c, (((pairs, work), forces), report)): PairChunk<'_>| {
            report.clear();
            pair_chunk(&input, c * PAIR_CHUNK, pairs, work, forces, report);
        };
        if threads > 1 {
            self.workers.run(|| {
                self.pairs
                    .par_chunks_mut(PAIR_CHUNK)
                    .zip(self.work.par_chunks_mut(PAIR_CHUNK))
                    .zip(self.forces.par_chunks_mut(PAIR_CHUNK))
                    .zip(self.reports.par_iter_mut())
                    .enumerate()
                    .for_each(run)
            });
        } else {
            self.pairs
                .chunks_mut(PAIR_CHUNK)
                .zip(self.work.chunks_mut(PAIR_CHUNK))
                .zip(self.forces.chunks_mut(PAIR_CHUNK))
                .zip(self.reports.iter_mut())
                .enumerate()
                .for_each(run);
        }
        // Failures and overloads in pair order, then the statistics summed in pair order.
        let first_new = self.breakages.len();
        self.overloaded.clear();
        for report in &self.reports {
            self.breakages.extend(report.broken.iter().map(|&(_, b)| b));
            self.overloaded.extend_from_slice(&report.overloaded);
            sums.max_utilisation = sums.max_utilisation.max(report.max_utilisation);
            sums.max_shear_utilisation =
                sums.max_shear_utilisation.max(report.max_shear_utilisation);
        }
        if stats {
            for pf in &self.forces {
                let magnitude = pf.force.norm();
                if magnitude > 0.0 {
                    sums.contact += magnitude;
                    sums.loaded += 1;
                }
            }
        }
        self.update_held(first_new);
        let p = &mut self.particles;
        let input = GatherInputs {
            external: &p.external,
            held: &p.held,
            radius: &p.radius,
            forces: &self.forces,
            incidence: &self.incidence,
        };
        let run = |(c, (force, torque)): ParticleChunk<'_>| {
            gather_chunk(&input, c * PARTICLE_CHUNK, force, torque);
        };
        if threads > 1 {
            self.workers.run(|| {
                p.force
                    .par_chunks_mut(PARTICLE_CHUNK)
                    .zip(p.torque.par_chunks_mut(PARTICLE_CHUNK))
                    .enumerate()
                    .for_each(run)
            });
        } else {
            p.force
                .chunks_mut(PARTICLE_CHUNK)
                .zip(p.torque.chunks_mut(PARTICLE_CHUNK))
                .enumerate()
                .for_each(run);
        }
    }

    /// Adds the forces of the frictionless walls; only particles near a wall can touch it.
    fn wall_forces(&mut self, stats: bool, sums: &mut ForceSums) {
        let young = self.material.young_modulus;
        let p = &mut self.particles;
        for (w, candidates) in self.walls.list.iter_mut().zip(&self.wall_candidates) {
            w.force = 0.0;
            w.stiffness = 0.0;
            let k = w.axis;
            for &i in candidates {
                let i = i as usize;
                let r = p.radius[i];
                let x = p.pos[i][k];
                let overlap = if w.upper {
                    x + r - w.position
                } else {
                    w.position - (x - r)
                };
                if overlap > 0.0 {
                    let kw = wall_stiffness(young, r);
                    let f = kw * overlap;
                    p.force[i][k] += if w.upper { -f } else { f };
                    w.force += f;
                    w.stiffness += kw;
                    if stats {
                        sums.contact += f;
                        sums.loaded += 1;
                    }
                }
            }
        }
    }

    /// Sum of |resultant force| over the particles that are not held, and their number.
    fn resultant_sum(&self) -> (f64, usize) {
        let p = &self.particles;
        let mut sum = 0.0;
        let mut moving = 0usize;
        for (f, &held) in p.force.iter().zip(&p.held) {
            if !held {
                sum += f.norm();
                moving += 1;
            }
        }
        (sum, moving)
    }

    /// Advances velocities and positions by one step with Cundall local damping; held
    /// particles stay.
    fn integrate(&mut self) {
        let (dt, lambda) = (self.dt, self.damping);
        let threads = self.workers.threads_for(self.particles.len());
        let p = &mut self.particles;
        let (force, torque) = (&p.force, &p.torque);
        let (inv_mass, inv_inertia, held) = (&p.inv_mass, &p.inv_inertia, &p.held);
        let run = |(c, ((pos, vel), ang)): StateChunk<'_>| {
            let first = c * PARTICLE_CHUNK;
            for (k, ((x, v), w)) in pos
                .iter_mut()
                .zip(vel.iter_mut())
                .zip(ang.iter_mut())
                .enumerate()
            {
                let i = first + k;
                if held[i] {
                    continue;
                }
                let (f, t) = (force[i], torque[i]);
                let (im, ii) = (inv_mass[i], inv_inertia[i]);
                for a in 0..3 {
                    v[a] += damped(f[a], v[a], lambda) * im * dt;
                    w[a] += damped(t[a], w[a], lambda) * ii * dt;
                }
                *x += *v * dt;
            }
        };
        if threads > 1 {
            self.workers.run(|| {
                p.pos
                    .par_chunks_mut(PARTICLE_CHUNK)
                    .zip(p.vel.par_chunks_mut(PARTICLE_CHUNK))
                    .zip(p.ang_vel.par_chunks_mut(PARTICLE_CHUNK))
                    .enumerate()
                    .for_each(run)
            });
        } else {
            p.pos
                .chunks_mut(PARTICLE_CHUNK)
                .zip(p.vel.chunks_mut(PARTICLE_CHUNK))
                .zip(p.ang_vel.chunks_mut(PARTICLE_CHUNK))
                .enumerate()
                .for_each(run);
        }
    }

    /// The intact bonds whose forces in the current state reach their strength (pair index,
    /// forces): normal force from the current centre distance, shear force as carried. Empty
    /// in any state the relaxations accept: such a bond breaks there (model.md 7).
    pub fn bonds_over_strength(&self) -> Vec<(usize, Breakage)> {
        let p = &self.particles;
        let friction_tan = self.material.friction_tan;
        self.pairs
            .iter()
            .enumerate()
            .filter_map(|(k, pair)| {
                let bond = pair.state.bond?;
                let (i, j) = (pair.i as usize, pair.j as usize);
                let overlap = p.radius[i] + p.radius[j] - (p.pos[j] - p.pos[i]).norm();
                let normal_force = pair.kn * (overlap - pair.state.reference_overlap);
                bond.failure(normal_force, pair.state.shear.norm(), friction_tan)
                    .map(|b| (k, b))
            })
            .collect()
    }

    /// Number of intact bonds.
    pub fn intact_bonds(&self) -> usize {
        self.pairs.iter().filter(|p| p.state.bond.is_some()).count()
    }

    /// Particle pairs with centre distance <= `factor` * (R_i + R_j), as (i, j, overlap).
    /// Complete only while (factor - 1) (R_i + R_j) is below the Verlet skin, since it reads the
    /// neighbour list.
    pub fn touching_pairs(&self, factor: f64) -> Vec<(u32, u32, f64)> {
        let p = &self.particles;
        let mut out = Vec::new();
        for pair in &self.pairs {
            let (i, j) = (pair.i as usize, pair.j as usize);
            let d = (p.pos[j] - p.pos[i]).norm();
            let rsum = p.radius[i] + p.radius[j];
            if d <= factor * rsum {
                out.push((pair.i, pair.j, rsum - d));
            }
        }
        out
    }
}
