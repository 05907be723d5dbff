//! The time loop: contact forces, wall forces, Cundall local damping, explicit integration.
//!
//! The loop is free of I/O and logging; bond failures are collected into
//! [`Simulation::breakages`] for the caller to report.

use super::{Inertia, NeighbourList, Particles, Walls};
use crate::contact::{normal_stiffness, wall_stiffness, BondId, Breakage, PairState};
use nalgebra::Vector3;
use run_config::DemConfig;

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
    /// How masses and the time step follow from the radii.
    pub inertia: Inertia,
    /// Cundall local damping coefficient (-).
    pub damping: f64,
    /// Time step (s).
    pub dt: f64,
    /// Bond failures since the caller last drained this.
    pub breakages: Vec<BrokenBond>,
    /// Steps done.
    pub steps: u64,
    neighbours: NeighbourList,
    /// Per wall, the particles that can touch it until the next neighbour-list rebuild.
    wall_candidates: Vec<Vec<u32>>,
    /// Intact bonds per particle, maintained only when unbonded particles are held.
    bonds_of: Vec<u32>,
    /// Whether a particle is held as soon as it has no intact bond.
    hold_unbonded: bool,
    /// Particles that lost their last bond during the current step.
    newly_held: Vec<u32>,
    /// Whether an unbonded particle in contact moves (see [`Simulation::release_touching`]).
    release_touching: bool,
    /// Per-pair geometry of the current step (reused buffer); `None` for a pair that neither
    /// touches nor is bonded.
    geometry: Vec<Option<PairGeometry>>,
}

/// Unit normal and centre distance of a pair that touches or is bonded, in this step.
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
struct PairGeometry {
    normal: Vector3<f64>,
    distance: f64,
    /// |shear force| after this step's increment.
    shear_norm: f64,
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
    /// Verlet skin `skin` (m); sets the masses and the stable time step from `inertia`.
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
            inertia,
            damping,
            dt,
            breakages: Vec::new(),
            steps: 0,
            neighbours: NeighbourList::new(skin),
            wall_candidates: Vec::new(),
            bonds_of: Vec::new(),
            hold_unbonded: false,
            newly_held: Vec::new(),
            release_touching: false,
            geometry: Vec::new(),
        };
        sim.refresh_pairs();
        sim
    }

    /// [`Simulation::new`] with the stiffnesses, masses and damping of `[dem]` and friction
    /// `friction_tan` = tan(phi).
    pub fn from_config(
        particles: Particles,
        walls: Walls,
        dem: &DemConfig,
        friction_tan: f64,
        skin: f64,
    ) -> Self {
        let material = Material::from_config(dem, friction_tan);
        let inertia = Inertia::from_config(dem);
        Self::new(particles, walls, material, inertia, dem.local_damping, skin)
    }

    /// Number of neighbour-list rebuilds so far.
    pub fn neighbour_rebuilds(&self) -> u64 {
        self.neighbours.rebuilds
    }

    /// From now on, every particle without an intact bond is held: it keeps its position, gets
    /// no external force and is not integrated, while its contacts still push its neighbours.
    /// A particle whose last bond breaks is held from that step on. Nothing in the model can
    /// balance a force on such a particle (walls and broken bonds act in compression only,
    /// liquid bridges are not modelled), so it would accelerate away and no equilibrium would
    /// exist. Call after the bonds are made.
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
        let p = &self.particles;
        let mut touching = vec![false; p.len()];
        for (pair, g) in self.pairs.iter().zip(&self.geometry) {
            let (i, j) = (pair.i as usize, pair.j as usize);
            let reach = p.radius[i] + p.radius[j] - pair.state.reference_overlap;
            if g.as_ref().is_some_and(|g| g.distance < reach) {
                touching[i] = true;
                touching[j] = true;
            }
        }
        for (i, &touches) in touching.iter().enumerate() {
            if self.bonds_of[i] != 0 || touches != self.particles.held[i] {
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
        if self.neighbours.needs_rebuild(&self.particles, &self.walls) {
            self.refresh_pairs();
        }
        let mut sums = ForceSums::default();
        self.compute_forces(stats, &mut sums);
        let (resultant_sum, moving) = self.integrate(stats);
        self.steps += 1;
        stats.then(|| sums.into_stats(resultant_sum, moving))
    }

    /// Sets every particle's force and torque for the current state: external force (zero for
    /// held particles), pair forces, wall forces. Holds particles whose last bond breaks in
    /// this pass and records the breakages. Adds the force statistics to `sums` if `stats`.
    fn compute_forces(&mut self, stats: bool, sums: &mut ForceSums) {
        let p = &mut self.particles;
        for i in 0..p.len() {
            p.force[i] = if p.held[i] {
                Vector3::zeros()
            } else {
                p.external[i]
            };
            p.torque[i] = Vector3::zeros();
        }
        self.pair_forces(stats, sums);
        let p = &mut self.particles;
        for k in self.newly_held.drain(..) {
            let k = k as usize;
            p.held[k] = true;
            p.vel[k] = Vector3::zeros();
            p.ang_vel[k] = Vector3::zeros();
        }
        self.wall_forces(stats, sums);
        if self.release_touching && self.hold_unbonded {
            self.hold_untouched();
        }
    }

    /// Adds the pair forces and torques (contact loop; see docs/dem.md "Speed").
    fn pair_forces(&mut self, stats: bool, sums: &mut ForceSums) {
        let dt = self.dt;
        let mat = self.material;
        let p = &mut self.particles;
        let pos = &p.pos;
        let vel = &p.vel;
        let ang = &p.ang_vel;
        let rad = &p.radius;
        let force = &mut p.force;
        let torque = &mut p.torque;
        // Pass 1, geometry: a short loop of independent iterations, so the square roots and
        // divisions of many pairs overlap in the pipeline instead of stalling pass 2.
        let geometry = &mut self.geometry;
        geometry.clear();
        for pair in self.pairs.iter_mut() {
            let (i, j) = (pair.i as usize, pair.j as usize);
            let d = pos[j] - pos[i];
            let dist2 = d.norm_squared();
            if pair.state.bond.is_none() {
                let reach = rad[i] + rad[j] - pair.state.reference_overlap;
                if dist2 >= reach * reach {
                    pair.state.shear = Vector3::zeros();
                    geometry.push(None);
                    continue;
                }
            }
            let dist = dist2.sqrt();
            geometry.push(Some(PairGeometry {
                normal: d * (1.0 / dist),
                distance: dist,
                shear_norm: 0.0,
            }));
        }
        // Pass 2, shear kinematics (old shear force turned into the new tangent plane, then
        // the increment of this step): geometry and velocities only, independent per pair,
        // split in two short loops for the same reason as pass 1.
        for (pair, g) in self.pairs.iter_mut().zip(geometry.iter()) {
            if let Some(g) = g {
                pair.state.rotate_shear(g.normal);
            }
        }
        for (pair, g) in self.pairs.iter_mut().zip(geometry.iter_mut()) {
            let Some(g) = g else {
                continue;
            };
            let (i, j) = (pair.i as usize, pair.j as usize);
            let (ri, rj) = (rad[i], rad[j]);
            let nrm = g.normal;
            // Velocity of each surface at the contact point.
            let vi = vel[i] + ang[i].cross(&(nrm * ri));
            let vj = vel[j] - ang[j].cross(&(nrm * rj));
            let vrel = vj - vi;
            let vt = vrel - nrm * vrel.dot(&nrm);
            let ks = mat.stiffness_ratio * pair.kn;
            pair.state.shear -= vt * dt * ks;
            g.shear_norm = pair.state.shear.norm();
        }
        // Pass 3, the pair law and the force sums.
        for (pair, g) in self.pairs.iter_mut().zip(geometry.iter()) {
            let Some(g) = g else {
                continue;
            };
            let i = pair.i as usize;
            let j = pair.j as usize;
            let (ri, rj) = (rad[i], rad[j]);
            let rsum = ri + rj;
            let nrm = g.normal;
            let overlap = rsum - g.distance;
            let kn = pair.kn;
            let bond = pair.state.bond;
            let out = pair
                .state
                .resolve(overlap, g.shear_norm, kn, mat.friction_tan);
            if let (Some(b), Some(broken)) = (bond, out.broken) {
                if self.hold_unbonded {
                    for k in [i, j] {
                        self.bonds_of[k] -= 1;
                        if self.bonds_of[k] == 0 {
                            self.newly_held.push(k as u32);
                        }
                    }
                }
                self.breakages.push(BrokenBond {
                    bond: b.id,
                    particles: [pair.i, pair.j],
                    position: pos[i] + nrm * (ri - 0.5 * overlap),
                    step: self.steps,
                    failure: broken,
                });
            }
            if !out.active {
                continue;
            }
            let f = nrm * out.normal_force + out.shear_force;
            force[j] += f;
            force[i] -= f;
            let t = nrm.cross(&out.shear_force);
            torque[i] -= t * ri;
            torque[j] -= t * rj;
            if stats {
                let magnitude = f.norm();
                if magnitude > 0.0 {
                    sums.contact += magnitude;
                    sums.loaded += 1;
                }
                if let Some(b) = pair.state.bond {
                    sums.max_utilisation = sums
                        .max_utilisation
                        .max(out.normal_force.abs() / b.strength.tensile);
                    let limit = b.strength.shear_limit(out.normal_force, mat.friction_tan);
                    sums.max_shear_utilisation = sums
                        .max_shear_utilisation
                        .max(out.shear_force.norm() / limit);
                }
            }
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

    /// Advances velocities and positions by one step with Cundall local damping; held
    /// particles stay. Returns the sum of |resultant| over the particles that move and their
    /// number when `stats` is true (zeros otherwise).
    fn integrate(&mut self, stats: bool) -> (f64, usize) {
        let (dt, lambda) = (self.dt, self.damping);
        let p = &mut self.particles;
        let mut resultant_sum = 0.0;
        let mut moving = 0usize;
        for i in 0..p.len() {
            if p.held[i] {
                continue;
            }
            let f = p.force[i];
            if stats {
                resultant_sum += f.norm();
                moving += 1;
            }
            let t = p.torque[i];
            let (im, ii) = (p.inv_mass[i], p.inv_inertia[i]);
            for k in 0..3 {
                let v = &mut p.vel[i][k];
                *v += damped(f[k], *v, lambda) * im * dt;
                let w = &mut p.ang_vel[i][k];
                *w += damped(t[k], *w, lambda) * ii * dt;
            }
            let v = p.vel[i];
            p.pos[i] += v * dt;
        }
        (resultant_sum, moving)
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
