//! How far two relaxations of the same aggregate under the same loads agree, by a measure
//! blind to the mechanisms of the bond model (docs/dem.md, "Agreement of the two
//! relaxations").
//!
//! The bonds of model.md 7 (thesis 6.1, Yade's JCFpm) carry a normal and a shear force and no
//! moment: a bond pins the two spheres together at its contact point, like a ball joint. A
//! sphere held by one bond can roll about it (and spin), one held by two can turn about the
//! axis through their two contact points, and a cluster hanging by one or two bonds moves the
//! same way. Those motions do not stretch any bond to first order: the only stiffness along
//! them is the geometric one of the bond forces (|F_n| / d, a pendulum), some 1e-6 of k_n for
//! capillary forces, so a relaxation stopped at a force criterion leaves them anywhere within
//! a band ~ tolerance x d / (that ratio) wide, and the spins not at all. Positions there are
//! not a result of the model at that tolerance.
//!
//! What the measure compares instead:
//! - positions on the **determined part**: the core of the bond network in which every
//!   member has bonds to three or more other members at contact points that are not
//!   collinear. A rigid motion of a sphere relative to its neighbours that keeps three
//!   non-collinear contact points in place is zero, so no member can roll or spin relative
//!   to the members it is bonded to; a sphere on one or two bonds, and a chain or tree of
//!   them, is peeled off. The core can still contain a cluster that hangs from the rest by
//!   one or two bonds (each of its members braced inside it): the measure then compares its
//!   positions too, which makes the comparison stricter, never blind to a difference that is
//!   not a mechanism.
//! - the **bond forces** (normal and shear, global frame) of every bond intact in both: a
//!   mechanism changes where a sphere sits, not what its bonds carry (a sphere on one bond
//!   carries exactly its external force in it, in any position along the mechanism).

use super::BondedAggregate;
use nalgebra::Vector3;

/// Distance from the line through the others, relative to their spread, below which contact
/// points count as collinear (degenerate geometry).
const DEGENERATE: f64 = 1e-9;

/// The result of [`compare`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Agreement {
    /// Particles in the determined part (of the bonds intact in both).
    pub determined: usize,
    /// Particles that are not held and not in the determined part.
    pub mechanism: usize,
    /// Largest |x_a - x_b| over the determined part (m).
    pub determined_position_gap: f64,
    /// Largest displacement of a determined particle in `a` from the start (m): the scale of
    /// `determined_position_gap`.
    pub displacement_scale: f64,
    /// Largest |x_a - x_b| over the other moving particles (m), for the record.
    pub mechanism_position_gap: f64,
    /// Largest |F_a - F_b| over the bonds intact in both (N).
    pub bond_force_gap: f64,
    /// Largest |F| of those bonds in `a` (N): the scale of `bond_force_gap`.
    pub bond_force_scale: f64,
    /// True when both have the same bonds intact.
    pub same_bonds: bool,
}

/// Compares two aggregates made from the same packing (same particles, same bonds), whose
/// particles started at `start`.
pub fn compare(a: &BondedAggregate, b: &BondedAggregate, start: &[Vector3<f64>]) -> Agreement {
    let intact: Vec<[u32; 2]> = a
        .bonds()
        .iter()
        .zip(b.bonds())
        .filter(|(x, y)| x.broken.is_none() && y.broken.is_none())
        .map(|(x, _)| x.particles)
        .collect();
    let same_bonds = a
        .bonds()
        .iter()
        .zip(b.bonds())
        .all(|(x, y)| x.broken.is_none() == y.broken.is_none());
    let determined = determined_particles(a.positions(), a.radii(), &intact);
    let (mut det_gap, mut mech_gap, mut det, mut mech) = (0.0f64, 0.0f64, 0, 0);
    let mut scale = 0.0f64;
    for (i, ((xa, xb), x0)) in a
        .positions()
        .iter()
        .zip(b.positions())
        .zip(start)
        .enumerate()
    {
        let gap = (xa - xb).norm();
        if determined[i] {
            det += 1;
            det_gap = det_gap.max(gap);
            scale = scale.max((xa - x0).norm());
        } else if !a.held()[i] || !b.held()[i] {
            mech += 1;
            mech_gap = mech_gap.max(gap);
        }
    }
    let (fa, fb) = (a.bond_forces(), b.bond_forces());
    let (mut force_gap, mut force_scale) = (0.0f64, 0.0f64);
    for (ba, bb) in fa.iter().zip(&fb) {
        if let (Some(x), Some(y)) = (ba, bb) {
            force_gap = force_gap.max((x - y).norm());
            force_scale = force_scale.max(x.norm());
        }
    }
    Agreement {
        determined: det,
        mechanism: mech,
        determined_position_gap: det_gap,
        displacement_scale: scale,
        mechanism_position_gap: mech_gap,
        bond_force_gap: force_gap,
        bond_force_scale: force_scale,
        same_bonds,
    }
}

/// The determined part of a bonded packing (see the module documentation): per particle,
/// whether it stays in the core of `bonds` in which every member has bonds to three or more
/// other members at contact points that are not collinear. Peeled deterministically: sweeps
/// in id order drop every particle that fails the test against the members left, until a
/// sweep drops none.
pub fn determined_particles(pos: &[Vector3<f64>], radius: &[f64], bonds: &[[u32; 2]]) -> Vec<bool> {
    let n = pos.len();
    let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); n];
    for &[i, j] in bonds {
        neighbours[i as usize].push(j as usize);
        neighbours[j as usize].push(i as usize);
    }
    // Contact point of the bond between i and j: on the line of centres, at i's surface less
    // half the overlap.
    let contact = |i: usize, j: usize| -> Vector3<f64> {
        let d = pos[j] - pos[i];
        let dist = d.norm();
        let overlap = radius[i] + radius[j] - dist;
        pos[i] + d * ((radius[i] - 0.5 * overlap) / dist)
    };
    let mut member = vec![true; n];
    loop {
        let mut dropped = false;
        for p in 0..n {
            if !member[p] {
                continue;
            }
            let points: Vec<Vector3<f64>> = neighbours[p]
                .iter()
                .filter(|&&q| member[q])
                .map(|&q| contact(p, q))
                .collect();
            if points.len() < 3 || collinear(&points) {
                member[p] = false;
                dropped = true;
            }
        }
        if !dropped {
            break;
        }
    }
    member
}

/// Whether the points lie on one line (within [`DEGENERATE`] of their spread squared).
fn collinear(points: &[Vector3<f64>]) -> bool {
    let p0 = points[0];
    let far = points
        .iter()
        .map(|p| p - p0)
        .fold(Vector3::zeros(), |best: Vector3<f64>, d| {
            if d.norm_squared() > best.norm_squared() {
                d
            } else {
                best
            }
        });
    let spread2 = far.norm_squared();
    if spread2 == 0.0 {
        return true;
    }
    points
        .iter()
        .all(|p| (p - p0).cross(&far).norm() <= DEGENERATE * spread2)
}
