//! The time loop: contact forces, wall forces, Cundall local damping, explicit integration.
//!
//! The loop is free of I/O and logging; bond failures are collected into
//! [`Simulation::breakages`] for the caller to report.

use super::{NeighbourList, Particles, Walls};
use crate::contact::{normal_stiffness, wall_stiffness, BreakMode, PairInput, PairState};
use crate::vec3::{add, add_assign, cross, dot, norm, scale, sub, sub_assign};

/// Material constants of the contact law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Elastic modulus E (Pa).
    pub young_modulus: f64,
    /// k_s / k_n (-).
    pub stiffness_ratio: f64,
    /// tan(phi) of the interparticle friction angle (-). Walls are frictionless.
    pub friction_tan: f64,
}

/// A pair of particles in the neighbour list, with its carried state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interaction {
    /// Lower particle id.
    pub i: u32,
    /// Higher particle id.
    pub j: u32,
    /// Shear force, reference overlap and bond.
    pub state: PairState,
}

/// A bond that failed during a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BreakEvent {
    /// Bond id.
    pub bond: u32,
    /// The two particles.
    pub particles: [u32; 2],
    /// Failure mode.
    pub mode: BreakMode,
    /// Contact point (m): on the line of centres, between the surfaces.
    pub position: [f64; 3],
    /// Normal force at failure (N, compression positive).
    pub normal_force: f64,
    /// Shear force magnitude at failure (N).
    pub shear_force: f64,
    /// Step at which it failed (counted from the start of the simulation).
    pub step: u64,
}

/// Sums evaluated during a step when asked for.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepStats {
    /// xi of thesis Eq. 6.10: mean |F_tot,i| over particles / mean |F_ij| over interactions that
    /// carry force (particle pairs and sphere-wall contacts). 0 when nothing carries or feels a
    /// force, infinite when particles feel forces but no interaction carries any.
    pub unbalanced_force_ratio: f64,
    /// Mean |F_tot,i| (N).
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
#[derive(Clone, Debug)]
pub struct Simulation {
    /// Particle state.
    pub particles: Particles,
    /// Walls.
    pub walls: Walls,
    /// Interactions sorted by (i, j).
    pub pairs: Vec<Interaction>,
    /// Contact constants.
    pub material: Material,
    /// Cundall local damping coefficient (-).
    pub damping: f64,
    /// Time step (s).
    pub dt: f64,
    /// Bond failures since the caller last drained this.
    pub breakages: Vec<BreakEvent>,
    /// Steps done.
    pub steps: u64,
    neighbours: NeighbourList,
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
    /// A simulation of `particles` (masses already set) inside `walls`, with Verlet skin
    /// `skin` (m) and time step `dt` (s).
    pub fn new(
        particles: Particles,
        walls: Walls,
        material: Material,
        damping: f64,
        dt: f64,
        skin: f64,
    ) -> Self {
        let mut sim = Self {
            particles,
            walls,
            pairs: Vec::new(),
            material,
            damping,
            dt,
            breakages: Vec::new(),
            steps: 0,
            neighbours: NeighbourList::new(skin),
        };
        sim.refresh_pairs();
        sim
    }

    /// Number of neighbour-list rebuilds so far.
    pub fn neighbour_rebuilds(&self) -> u64 {
        self.neighbours.rebuilds
    }

    /// Rebuilds the candidate pairs, keeping the state of pairs that stay and of every bonded
    /// pair (bonds never leave the list while intact).
    pub fn refresh_pairs(&mut self) {
        let candidates = self.neighbours.build(&self.particles);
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
                    state: PairState::contact(),
                });
            }
        }
        merged.extend(old[o..].iter().filter(|p| p.state.bond.is_some()));
        self.pairs = merged;
    }

    /// One explicit step. Returns the statistics of this step's forces when `stats` is true.
    pub fn step(&mut self, stats: bool) -> Option<StepStats> {
        if self.neighbours.needs_rebuild(&self.particles) {
            self.refresh_pairs();
        }
        let dt = self.dt;
        let mat = self.material;
        let p = &mut self.particles;
        let n = p.len();
        for i in 0..n {
            p.force[i] = p.external[i];
            p.torque[i] = [0.0; 3];
        }
        let mut contact_sum = 0.0;
        let mut loaded = 0usize;
        let mut max_util = 0.0f64;
        let mut max_shear_util = 0.0f64;
        let pos = &p.pos;
        let vel = &p.vel;
        let ang = &p.ang_vel;
        let rad = &p.radius;
        let force = &mut p.force;
        let torque = &mut p.torque;
        for pair in self.pairs.iter_mut() {
            let i = pair.i as usize;
            let j = pair.j as usize;
            let d = sub(pos[j], pos[i]);
            let dist2 = dot(d, d);
            let (ri, rj) = (rad[i], rad[j]);
            let rsum = ri + rj;
            if pair.state.bond.is_none() {
                let reach = rsum - pair.state.reference_overlap;
                if dist2 >= reach * reach {
                    pair.state.shear = [0.0; 3];
                    continue;
                }
            }
            let dist = dist2.sqrt();
            let nrm = scale(d, 1.0 / dist);
            let overlap = rsum - dist;
            // Velocity of each surface at the contact point.
            let vi = add(vel[i], cross(ang[i], scale(nrm, ri)));
            let vj = sub(vel[j], cross(ang[j], scale(nrm, rj)));
            let vrel = sub(vj, vi);
            let vt = sub(vrel, scale(nrm, dot(vrel, nrm)));
            let kn = normal_stiffness(mat.young_modulus, ri, rj);
            let input = PairInput {
                normal: nrm,
                overlap,
                shear_increment: scale(vt, dt),
            };
            let bond = pair.state.bond;
            let out = pair
                .state
                .update(&input, kn, mat.stiffness_ratio * kn, mat.friction_tan);
            if let (Some(b), Some(broken)) = (bond, out.broken) {
                self.breakages.push(BreakEvent {
                    bond: b.id,
                    particles: [pair.i, pair.j],
                    mode: broken.mode,
                    position: add(pos[i], scale(nrm, ri - 0.5 * overlap)),
                    normal_force: broken.normal_force,
                    shear_force: broken.shear_force,
                    step: self.steps,
                });
            }
            if !out.active {
                continue;
            }
            let f = add(scale(nrm, out.normal_force), out.shear_force);
            add_assign(&mut force[j], f);
            sub_assign(&mut force[i], f);
            let t = cross(nrm, out.shear_force);
            sub_assign(&mut torque[i], scale(t, ri));
            sub_assign(&mut torque[j], scale(t, rj));
            if stats {
                let magnitude = norm(f);
                if magnitude > 0.0 {
                    contact_sum += magnitude;
                    loaded += 1;
                }
                if let Some(b) = pair.state.bond {
                    max_util = max_util.max(out.normal_force.abs() / b.strength.tensile);
                    let limit = b.strength.shear_limit(out.normal_force, mat.friction_tan);
                    max_shear_util = max_shear_util.max(norm(out.shear_force) / limit);
                }
            }
        }
        // Frictionless walls.
        for w in self.walls.list.iter_mut() {
            w.force = 0.0;
            w.stiffness = 0.0;
            let k = w.axis;
            for i in 0..n {
                let r = rad[i];
                let x = pos[i][k];
                let overlap = if w.upper {
                    x + r - w.position
                } else {
                    w.position - (x - r)
                };
                if overlap > 0.0 {
                    let kw = wall_stiffness(mat.young_modulus, r);
                    let f = kw * overlap;
                    force[i][k] += if w.upper { -f } else { f };
                    w.force += f;
                    w.stiffness += kw;
                    if stats {
                        contact_sum += f;
                        loaded += 1;
                    }
                }
            }
        }
        // Integrate with local damping.
        let lambda = self.damping;
        let mut resultant_sum = 0.0;
        for i in 0..n {
            let f = force[i];
            if stats {
                resultant_sum += norm(f);
            }
            let t = torque[i];
            let (im, ii) = (p.inv_mass[i], p.inv_inertia[i]);
            for k in 0..3 {
                let v = &mut p.vel[i][k];
                *v += damped(f[k], *v, lambda) * im * dt;
                let w = &mut p.ang_vel[i][k];
                *w += damped(t[k], *w, lambda) * ii * dt;
            }
            let v = p.vel[i];
            add_assign(&mut p.pos[i], scale(v, dt));
        }
        self.steps += 1;
        if !stats {
            return None;
        }
        let mean_resultant = resultant_sum / n.max(1) as f64;
        let mean_contact_force = if loaded > 0 {
            contact_sum / loaded as f64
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
        Some(StepStats {
            unbalanced_force_ratio: xi,
            mean_resultant,
            mean_contact_force,
            loaded_interactions: loaded,
            max_bond_utilisation: max_util,
            max_shear_utilisation: max_shear_util,
        })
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
            let d = norm(sub(p.pos[j], p.pos[i]));
            let rsum = p.radius[i] + p.radius[j];
            if d <= factor * rsum {
                out.push((pair.i, pair.j, rsum - d));
            }
        }
        out
    }
}
