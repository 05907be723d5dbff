//! The contact loop: forces of every particle pair, then each particle's force and torque as
//! the sum over its pairs.
//!
//! Two kernels, each a loop of independent iterations that any partition into chunks runs
//! with the same result bit for bit:
//! - [`pair_chunk`]: per pair, the geometry, the shear kinematics and the pair law, giving the
//!   force on j and the moment n x F_s ([`PairWork`]); bond failures are listed per chunk and
//!   the lists are concatenated in pair order;
//! - [`gather_chunk`]: per particle, external force then the forces of its pairs added in pair
//!   order ([`Incidence`]), which is the order the single-threaded scatter loop added them in,
//!   so the sums are the same floating-point operations for any number of threads.
//!
//! Free of I/O and logging.

use super::simulation::{BrokenBond, Interaction};
use crate::contact::Breakage;
use nalgebra::Vector3;
use run_config::ContactAfterBreak;

/// Pairs per chunk of the pair kernel: long enough for the passes to overlap the latency of
/// the square roots and divisions of many pairs, short enough to stay in the L1 cache.
pub(crate) const PAIR_CHUNK: usize = 256;
/// Particles per chunk of the gather kernel and of the integration.
pub(crate) const PARTICLE_CHUNK: usize = 512;

/// The geometry and state of one pair in one evaluation.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub(crate) struct PairWork {
    /// Unit normal from i to j (valid when `touching`).
    pub normal: Vector3<f64>,
    /// Centre distance (m).
    pub distance: f64,
    /// |shear force| after this step's increment.
    pub shear_norm: f64,
    /// The pair touches or is bonded: the law is evaluated.
    pub touching: bool,
    /// The pair carries force after the law.
    pub active: bool,
}

/// The force of one pair in one evaluation; zero when it carries none.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub(crate) struct PairForce {
    /// Force on j (N); the force on i is the opposite.
    pub force: Vector3<f64>,
    /// n x F_s: the torque on i is -r_i times this, on j -r_j times this.
    pub moment: Vector3<f64>,
}

/// When bonds may break during an evaluation of the pair law.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Breaking {
    /// As soon as their forces reach their strength (explicit time steps).
    Immediate,
    /// Never: a bond over its strength stays intact and is reported as overloaded (the
    /// iterates of the implicit solve are not equilibrium states).
    Deferred,
    /// Only the bond of this pair (index into the pair list), if it is over its strength.
    Only(usize),
}

/// Read-only inputs of the pair kernel.
pub(crate) struct PairInputs<'a> {
    pub pos: &'a [Vector3<f64>],
    pub vel: &'a [Vector3<f64>],
    pub ang_vel: &'a [Vector3<f64>],
    pub radius: &'a [f64],
    pub dt: f64,
    pub stiffness_ratio: f64,
    pub friction_tan: f64,
    /// Zero-force overlap of a pair without bond once it opens ([`crate::contact::PairState::follow_opening`]).
    pub after_break: ContactAfterBreak,
    pub step: u64,
    pub breaking: Breaking,
    /// Compute the bond utilisations of the statistics.
    pub stats: bool,
}

/// What one chunk of pairs reports besides the per-pair work.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub(crate) struct ChunkReport {
    /// Bonds that failed, with the index of their pair, in pair order.
    pub broken: Vec<(usize, BrokenBond)>,
    /// Pairs whose bond is over its strength but was not allowed to break, in pair order.
    pub overloaded: Vec<(usize, Breakage)>,
    /// max |F_n| / F_n,max over intact bonds.
    pub max_utilisation: f64,
    /// max |F_s| / F_s,max over intact bonds.
    pub max_shear_utilisation: f64,
}

impl ChunkReport {
    pub(crate) fn clear(&mut self) {
        self.broken.clear();
        self.overloaded.clear();
        self.max_utilisation = 0.0;
        self.max_shear_utilisation = 0.0;
    }
}

/// The pair kernel on `pairs` (pair indices `first..`), writing `work` and `forces` (same
/// length).
pub(crate) fn pair_chunk(
    input: &PairInputs<'_>,
    first: usize,
    pairs: &mut [Interaction],
    work: &mut [PairWork],
    forces: &mut [PairForce],
    report: &mut ChunkReport,
) {
    let PairInputs {
        pos,
        vel,
        ang_vel: ang,
        radius: rad,
        dt,
        ..
    } = *input;
    // Pass 1, geometry: a short loop of independent iterations, so the square roots and
    // divisions of many pairs overlap in the pipeline instead of stalling the law.
    for (pair, w) in pairs.iter_mut().zip(work.iter_mut()) {
        let (i, j) = (pair.i as usize, pair.j as usize);
        let d = pos[j] - pos[i];
        let dist2 = d.norm_squared();
        w.active = false;
        if pair.state.bond.is_none() {
            let reach = rad[i] + rad[j] - pair.state.reference_overlap;
            if dist2 >= reach * reach {
                pair.state.shear = Vector3::zeros();
                // A zero reference is kept by the rule: only others need the overlap.
                if pair.state.reference_overlap != 0.0 {
                    let overlap = rad[i] + rad[j] - dist2.sqrt();
                    pair.state.follow_opening(overlap, input.after_break);
                }
                w.touching = false;
                continue;
            }
        }
        let dist = dist2.sqrt();
        w.touching = true;
        w.normal = d * (1.0 / dist);
        w.distance = dist;
    }
    // Pass 2, shear kinematics (old shear force turned into the new tangent plane, then the
    // increment of this step): geometry and velocities only, independent per pair, split in
    // two short loops for the same reason as pass 1.
    for (pair, w) in pairs.iter_mut().zip(work.iter()) {
        if w.touching {
            pair.state.rotate_shear(w.normal);
        }
    }
    for (pair, w) in pairs.iter_mut().zip(work.iter_mut()) {
        if !w.touching {
            continue;
        }
        let (i, j) = (pair.i as usize, pair.j as usize);
        let (ri, rj) = (rad[i], rad[j]);
        let nrm = w.normal;
        // Velocity of each surface at the contact point.
        let vi = vel[i] + ang[i].cross(&(nrm * ri));
        let vj = vel[j] - ang[j].cross(&(nrm * rj));
        let vrel = vj - vi;
        let vt = vrel - nrm * vrel.dot(&nrm);
        let ks = input.stiffness_ratio * pair.kn;
        pair.state.shear -= vt * dt * ks;
        w.shear_norm = pair.state.shear.norm();
    }
    // Pass 3, the pair law.
    for (k, ((pair, w), out_force)) in pairs
        .iter_mut()
        .zip(work.iter_mut())
        .zip(forces.iter_mut())
        .enumerate()
    {
        *out_force = PairForce::default();
        if !w.touching {
            continue;
        }
        let index = first + k;
        let i = pair.i as usize;
        let (ri, rj) = (rad[i], rad[pair.j as usize]);
        let nrm = w.normal;
        let overlap = (ri + rj) - w.distance;
        let bond = pair.state.bond;
        let may_break = match input.breaking {
            Breaking::Immediate => true,
            Breaking::Deferred => false,
            Breaking::Only(p) => p == index,
        };
        let out = pair.state.resolve(
            overlap,
            w.shear_norm,
            pair.kn,
            input.friction_tan,
            may_break,
            input.after_break,
        );
        if let (Some(b), Some(failure)) = (bond, out.broken) {
            report.broken.push((
                index,
                BrokenBond {
                    bond: b.id,
                    particles: [pair.i, pair.j],
                    position: pos[i] + nrm * (ri - 0.5 * overlap),
                    step: input.step,
                    failure,
                },
            ));
        }
        if let Some(o) = out.overloaded {
            report.overloaded.push((index, o));
        }
        if !out.active {
            continue;
        }
        w.active = true;
        *out_force = PairForce {
            force: nrm * out.normal_force + out.shear_force,
            moment: nrm.cross(&out.shear_force),
        };
        if input.stats && out.overloaded.is_none() {
            if let Some(b) = pair.state.bond {
                report.max_utilisation = report
                    .max_utilisation
                    .max(out.normal_force.abs() / b.strength.tensile);
                let limit = b.strength.shear_limit(out.normal_force, input.friction_tan);
                report.max_shear_utilisation = report
                    .max_shear_utilisation
                    .max(out.shear_force.norm() / limit);
            }
        }
    }
}

/// For every particle, its pairs in pair order: entry `2 p + 1` when it is j of pair p,
/// `2 p` when it is i. Rebuilt with the pair list.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub(crate) struct Incidence {
    start: Vec<u32>,
    entries: Vec<u32>,
}

impl Incidence {
    /// The incidence of `pairs` among `n` particles.
    pub(crate) fn build(&mut self, n: usize, pairs: &[Interaction]) {
        self.start.clear();
        self.start.resize(n + 1, 0);
        for p in pairs {
            self.start[p.i as usize + 1] += 1;
            self.start[p.j as usize + 1] += 1;
        }
        for k in 0..n {
            self.start[k + 1] += self.start[k];
        }
        let mut fill: Vec<u32> = self.start[..n].to_vec();
        self.entries.clear();
        self.entries.resize(2 * pairs.len(), 0);
        // Pairs in index order, so each particle's entries come out sorted by pair.
        for (k, p) in pairs.iter().enumerate() {
            for (particle, side) in [(p.i, 0u32), (p.j, 1u32)] {
                let slot = &mut fill[particle as usize];
                self.entries[*slot as usize] = 2 * k as u32 + side;
                *slot += 1;
            }
        }
    }

    /// The pairs of `particle`, in pair order, each as `2 * pair + side` (side 1: the
    /// particle is the pair's j).
    pub(crate) fn of(&self, particle: usize) -> &[u32] {
        &self.entries[self.start[particle] as usize..self.start[particle + 1] as usize]
    }
}

/// Read-only inputs of the gather kernel.
pub(crate) struct GatherInputs<'a> {
    pub external: &'a [Vector3<f64>],
    pub held: &'a [bool],
    pub radius: &'a [f64],
    pub forces: &'a [PairForce],
    pub incidence: &'a Incidence,
}

/// Force and torque of particles `first..` (`force`, `torque` of the chunk's length): the
/// external force (none on a held particle), then + the force of every pair in which the
/// particle is j and - the force of every pair in which it is i, in pair order; the torque
/// -r times the moment of each of its pairs. (Adding -F is the same operation as subtracting
/// F, and a pair without force adds zeros, which leaves every non-zero sum unchanged.)
pub(crate) fn gather_chunk(
    input: &GatherInputs<'_>,
    first: usize,
    force: &mut [Vector3<f64>],
    torque: &mut [Vector3<f64>],
) {
    for (k, (f_out, t_out)) in force.iter_mut().zip(torque.iter_mut()).enumerate() {
        let particle = first + k;
        let mut f = if input.held[particle] {
            Vector3::zeros()
        } else {
            input.external[particle]
        };
        let mut t = Vector3::zeros();
        let r = input.radius[particle];
        for &e in input.incidence.of(particle) {
            let pf = &input.forces[(e >> 1) as usize];
            let sign = if e & 1 == 1 { 1.0 } else { -1.0 };
            f += pf.force * sign;
            t -= pf.moment * r;
        }
        *f_out = f;
        *t_out = t;
    }
}
