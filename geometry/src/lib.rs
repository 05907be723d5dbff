//! # geometry
//!
//! The regular (weighted Delaunay) triangulation of weighted points (spheres and the six wall
//! spheres of a box), with exact predicates. No drysim dependency: usable on its own.
//!
//! Input: centres and weights (`weight = radius^2`). Output: the finite tetrahedra (cells) of the
//! regular triangulation, positively oriented, with their neighbours, and the input points that
//! have no power cell (hidden). All decisions use exact predicates ([`orient3d`],
//! [`power_test`]) with a symbolic perturbation for exact ties (a point of larger input index
//! counts as infinitesimally heavier), so lattices full of ties triangulate consistently and the
//! result depends only on the input. The design is described in `docs/triangulation.md`.

#![deny(missing_docs)]

mod build;
mod expansion;
mod moving;
mod order;
mod predicates;
pub mod random;
#[cfg(test)]
mod tests;
mod wide;

pub use moving::{
    MoveOutcome, MovingTriangulation, PreviousTopology, RebuildReason, StructureError,
};
pub use predicates::{orient3d, power_test};

use std::num::NonZeroU32;

/// One input point: centre and weight (weight = radius^2 for spheres).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WeightedPoint {
    /// Centre (m).
    pub position: [f64; 3],
    /// Weight (m^2): the squared radius for a sphere.
    pub weight: f64,
}

/// The index of a cell in [`Triangulation::cells`].
///
/// Stored as the bitwise complement of the index in a [`NonZeroU32`], so `Option<CellId>` takes
/// four bytes like the index itself (a [`Cell`] stays 32 bytes; the network of 1e6 spheres has
/// about 6.5e6 cells) and every index below `u32::MAX` is representable.
///
/// ```
/// use geometry::CellId;
/// let id = CellId::new(7).unwrap();
/// assert_eq!(id.index(), 7);
/// assert_eq!(std::mem::size_of::<Option<CellId>>(), 4);
/// assert!(CellId::new(u32::MAX).is_none());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct CellId(NonZeroU32);

impl CellId {
    /// The id of cell `index`; `None` for `u32::MAX` (no triangulation has that many cells).
    #[inline]
    pub const fn new(index: u32) -> Option<Self> {
        match NonZeroU32::new(!index) {
            Some(bits) => Some(Self(bits)),
            None => None,
        }
    }

    /// The index into [`Triangulation::cells`].
    #[inline]
    pub const fn index(self) -> usize {
        !self.0.get() as usize
    }
}

/// A finite tetrahedron: input indices of its four vertices, positively oriented
/// (`orient3d(v0, v1, v2, v3) > 0`), and `neighbours[j]` = the cell across the facet opposite
/// `vertices[j]` (`None` for a facet on the convex hull).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Cell {
    /// Input indices of the four vertices.
    pub vertices: [u32; 4],
    /// Cell across the facet opposite each vertex; `None` on the convex hull.
    pub neighbours: [Option<CellId>; 4],
}

/// The regular triangulation of a set of weighted points.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Triangulation {
    /// The finite cells, tiling the convex hull of the centres.
    pub cells: Vec<Cell>,
    /// Sorted input indices of the points with no power cell (not a vertex of any cell).
    pub hidden: Vec<u32>,
}

/// Why a triangulation could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TriangulationError {
    /// A coordinate or weight is NaN or infinite.
    #[error("point {index}: {what} is not finite")]
    NotFinite {
        /// Input index of the point.
        index: usize,
        /// Which value ("position" or "weight").
        what: &'static str,
    },
    /// A coordinate or weight is too large for exact evaluation in `f64` (degree-5 products
    /// would overflow): `|coordinate| <= MAX_COORDINATE`, `|weight| <= MAX_COORDINATE^2`.
    #[error("point {index}: {what} exceeds the supported magnitude (|x| <= 1e60, |w| <= 1e120)")]
    OutOfRange {
        /// Input index of the point.
        index: usize,
        /// Which value ("position" or "weight").
        what: &'static str,
    },
    /// The centres do not span 3D space (fewer than 4 non-coplanar points).
    #[error("fewer than 4 non-coplanar points ({0} points given): nothing to triangulate in 3D")]
    Degenerate(usize),
    /// The incremental construction found its structure inconsistent while inserting a point
    /// (a guard that exact predicates should never trigger; please report the input).
    #[error("internal inconsistency while inserting point {0}")]
    Internal(usize),
    /// More points than vertex indices (`u32`) can name.
    #[error("{0} points exceed the supported maximum of 2^32 - 2")]
    TooManyPoints(usize),
    /// The working triangulation needs more cells than cell indices (`u32`) can name (at
    /// about 6.5 cells per point that takes some 6e8 points).
    #[error("more than {max} cells while inserting point {0}", max = build::MAX_CELLS)]
    TooManyCells(usize),
}

/// Largest accepted coordinate magnitude: the power determinant has degree 5 in the
/// coordinates, and its exact evaluation must not overflow `f64`.
pub const MAX_COORDINATE: f64 = 1e60;

/// Yade's wall radius factor: `R_w = factor x` the packing's y-extent (model.md sec. 1).
pub const DEFAULT_WALL_RADIUS_FACTOR: f64 = 5e4;

/// The six wall spheres of the box `[lo, hi]`: sphere `k` is tangent from outside to a face,
/// centre = face centre - `R_w` x inward normal, weight `R_w^2`, with
/// `R_w = radius_factor * (hi[1] - lo[1])` (use [`DEFAULT_WALL_RADIUS_FACTOR`]).
/// Order: x = lo, x = hi, y = lo, y = hi, z = lo, z = hi.
pub fn wall_spheres(lo: [f64; 3], hi: [f64; 3], radius_factor: f64) -> [WeightedPoint; 6] {
    let r = radius_factor * (hi[1] - lo[1]);
    let mid = [
        0.5 * (lo[0] + hi[0]),
        0.5 * (lo[1] + hi[1]),
        0.5 * (lo[2] + hi[2]),
    ];
    let wall = |axis: usize, high: bool| {
        let mut c = mid;
        c[axis] = if high { hi[axis] + r } else { lo[axis] - r };
        WeightedPoint {
            position: c,
            weight: r * r,
        }
    };
    [
        wall(0, false),
        wall(0, true),
        wall(1, false),
        wall(1, true),
        wall(2, false),
        wall(2, true),
    ]
}

/// The regular triangulation of `points` (see the module documentation).
///
/// Errors: a non-finite or out-of-range coordinate or weight (naming the index), fewer than 4
/// non-coplanar centres. Any finite weight is accepted (negative weights are valid in power geometry).
pub fn triangulate(points: &[WeightedPoint]) -> Result<Triangulation, TriangulationError> {
    let n = points.len();
    if n >= (u32::MAX - 1) as usize {
        return Err(TriangulationError::TooManyPoints(n));
    }
    for (index, p) in points.iter().enumerate() {
        if !p.position.iter().all(|x| x.is_finite()) {
            return Err(TriangulationError::NotFinite {
                index,
                what: "position",
            });
        }
        if !p.weight.is_finite() {
            return Err(TriangulationError::NotFinite {
                index,
                what: "weight",
            });
        }
        if p.position.iter().any(|x| x.abs() > MAX_COORDINATE) {
            return Err(TriangulationError::OutOfRange {
                index,
                what: "position",
            });
        }
        if p.weight.abs() > MAX_COORDINATE * MAX_COORDINATE {
            return Err(TriangulationError::OutOfRange {
                index,
                what: "weight",
            });
        }
    }
    let positions: Vec<[f64; 3]> = points.iter().map(|p| p.position).collect();
    let order = order::insertion_order(&positions);
    build_in_order(points, &order)?.ok_or(TriangulationError::Degenerate(n))
}

/// Inserts the points in the given order (a permutation of the input indices). Internally the
/// points are stored in insertion order (memory locality for the walk and the predicates) and
/// keep their input index as perturbation rank, so the result does not depend on the order.
/// `Ok(None)` if the centres do not span 3D.
fn build_in_order(
    points: &[WeightedPoint],
    order: &[u32],
) -> Result<Option<Triangulation>, TriangulationError> {
    let sorted: Vec<WeightedPoint> = order.iter().map(|&i| points[i as usize]).collect();
    let positions: Vec<[f64; 3]> = sorted.iter().map(|p| p.position).collect();
    let ids: Vec<u32> = (0..sorted.len() as u32).collect();
    let Some(seed) = seed_tetrahedron(&positions, &ids) else {
        return Ok(None);
    };
    let mut b = build::Builder::new(&sorted, order, seed);
    for q in ids {
        if !seed.contains(&q) {
            b.insert(q).map_err(|e| match e {
                build::InsertError::Inconsistent(input) => TriangulationError::Internal(input),
                build::InsertError::TooManyCells(input) => TriangulationError::TooManyCells(input),
            })?;
        }
    }
    Ok(Some(finish(b, order)))
}

/// The first four non-coplanar points in insertion order.
fn seed_tetrahedron(pos: &[[f64; 3]], order: &[u32]) -> Option<[u32; 4]> {
    let a = *order.first()?;
    let pa = &pos[a as usize];
    let b = *order.iter().find(|&&i| pos[i as usize] != *pa)?;
    let pb = &pos[b as usize];
    let c = *order
        .iter()
        .find(|&&i| !build::collinear(pa, pb, &pos[i as usize]))?;
    let pc = &pos[c as usize];
    let d = *order
        .iter()
        .find(|&&i| orient3d(pa, pb, pc, &pos[i as usize]) != 0)?;
    Some([a, b, c, d])
}

/// Compacts the finite cells into the public form, with input indices (`input[v]`): a working
/// cell's id is its rank among the finite cells, in slot order; infinite and free slots get none.
fn finish(b: build::Builder, input: &[u32]) -> Triangulation {
    let mut id: Vec<Option<CellId>> = Vec::with_capacity(b.cells.len());
    let mut count = 0u32;
    for c in &b.cells {
        if c.is_finite() {
            // Fewer finite cells than working slots, and those stay below MAX_CELLS.
            id.push(CellId::new(count));
            count += 1;
        } else {
            id.push(None);
        }
    }
    let mut cells = Vec::with_capacity(count as usize);
    for (c, own) in b.cells.iter().zip(&id) {
        if own.is_some() {
            cells.push(Cell {
                vertices: c.v.map(|v| input[v as usize]),
                neighbours: c.n.map(|x| id[x as usize]),
            });
        }
    }
    let mut hidden: Vec<u32> = b.hidden.iter().map(|&v| input[v as usize]).collect();
    hidden.sort_unstable();
    Triangulation { cells, hidden }
}
