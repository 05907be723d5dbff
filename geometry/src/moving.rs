//! Keeping a regular triangulation regular while some of its points move.
//!
//! A triangulation whose cells are all positively oriented and whose every interior facet is
//! locally regular (the vertex across the facet is not in conflict with the cell's
//! orthosphere) is the regular triangulation of its vertices, and it is the regular
//! triangulation of all the points when every point that is no vertex is in conflict with no
//! cell containing it (Edelsbrunner & Shah 1996). Both tests use the builder's exact
//! predicates and its symbolic perturbation (rank = input index), so a triangulation that
//! passes them has exactly the cells [`crate::triangulate`] builds from scratch.
//!
//! [`MovingTriangulation::move_points`] therefore checks only what a move can change: the
//! orientation of the cells around the moved points, the facets of those cells, and the hidden
//! points. When every check passes the topology is unchanged. Otherwise it repairs the
//! non-regular facets with 2-3 and 3-2 flips (each flip removes a non-regular facet and lowers
//! the lifted surface, so no flip sequence cycles); when the flips cannot finish (a cell turned
//! over, a point has to disappear or reappear, a degenerate configuration that needs a 4-4
//! flip, or the flip budget is spent) it builds the triangulation from scratch. Either way the
//! result is the regular triangulation of the new points.

use crate::predicates::{orient3d, power_test_perturbed, Site};
use crate::{triangulate, Cell, CellId, Triangulation, TriangulationError as Error};
use crate::{WeightedPoint, MAX_COORDINATE};
use std::collections::HashMap;
use std::time::Instant;

/// Flips allowed per move before the repair gives up and rebuilds: this many for every moved
/// point, plus [`FLIP_BUDGET_BASE`]. A moved point far outside its old star needs a rebuild
/// anyway; the budget only bounds the work before that is recognised.
const FLIPS_PER_MOVED_POINT: usize = 64;
/// Flips allowed per move in addition to [`FLIPS_PER_MOVED_POINT`].
const FLIP_BUDGET_BASE: usize = 1000;

/// Why a move was repaired by building the triangulation from scratch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RebuildReason {
    /// A cell around a moved point is flat or turned over: the old topology is no
    /// triangulation of the new points.
    InvertedCell,
    /// A hidden point is in conflict with a cell containing it: it has a power cell now.
    HiddenPointAppears,
    /// Non-regular facets remained that no 2-3 or 3-2 flip can remove (a vertex must
    /// disappear, or a degenerate configuration needs a 4-4 flip).
    FlipsStuck,
    /// The flips used up their budget.
    FlipBudget,
}

/// The topology before a move that changed it: what the liquid state transfer needs to find
/// which old cell contains a point.
#[derive(Clone, Debug)]
pub struct PreviousTopology {
    /// The triangulation before the move.
    pub triangulation: Triangulation,
    /// Every point's centre before the move.
    pub positions: Vec<[f64; 3]>,
    /// For each cell of the new triangulation, the old cell with the same vertex set, `None`
    /// for a cell the move created.
    pub origin: Vec<Option<CellId>>,
    vertex_cell: Vec<Option<CellId>>,
}

impl PreviousTopology {
    /// The old cell containing `q` (closed; the first found on a tie), found by a visibility
    /// walk from a cell of point `near` (any point close to `q`), at the old positions.
    /// `None` when `q` lies outside the old convex hull.
    pub fn locate(&self, q: &[f64; 3], near: u32) -> Option<CellId> {
        let cells = &self.triangulation.cells;
        let pos = |v: u32| &self.positions[v as usize];
        let start = self
            .vertex_cell
            .get(near as usize)
            .copied()
            .flatten()
            .or_else(|| CellId::new(0).filter(|_| !cells.is_empty()))?;
        // The in-front relation of a regular triangulation is acyclic (the builder's locate
        // relies on it too), so a walk that always takes the first facet q is behind ends;
        // the bound is a guard, with a scan behind it.
        let mut c = start;
        for _ in 0..=cells.len() {
            let cell = &cells[c.index()];
            let p = cell.vertices.map(pos);
            let behind = (0..4).find(|&j| {
                let mut t = p;
                t[j] = q;
                orient3d(t[0], t[1], t[2], t[3]) < 0
            });
            match behind {
                None => return Some(c),
                Some(j) => match cell.neighbours[j] {
                    Some(n) => c = n,
                    None => return None,
                },
            }
        }
        cells
            .iter()
            .position(|cell| {
                let p = cell.vertices.map(pos);
                (0..4).all(|j| {
                    let mut t = p;
                    t[j] = q;
                    orient3d(t[0], t[1], t[2], t[3]) >= 0
                })
            })
            .and_then(|i| CellId::new(i as u32))
    }
}

/// What [`MovingTriangulation::move_points`] did.
#[derive(Clone, Debug, Default)]
pub struct MoveOutcome {
    /// Points whose centre changed.
    pub moved: usize,
    /// Cells around the moved points whose orientation was checked.
    pub checked_cells: usize,
    /// Facets whose local regularity was tested (before and during the flips).
    pub checked_facets: usize,
    /// Hidden points tested against the cell containing them.
    pub checked_hidden: usize,
    /// 2-3 flips done.
    pub flips_2_3: usize,
    /// 3-2 flips done.
    pub flips_3_2: usize,
    /// Why the triangulation was built from scratch, if it was.
    pub rebuild: Option<RebuildReason>,
    /// Wall-clock seconds of the checks (orientation, facets, hidden points before flips).
    pub check_seconds: f64,
    /// Wall-clock seconds of the repair: flips, or the rebuild (including the flips tried).
    pub repair_seconds: f64,
    /// Cells (of the new triangulation) that have a moved point as vertex or were created:
    /// the cells whose geometry changed. Sorted.
    pub changed_cells: Vec<CellId>,
    /// The old topology when the move changed it (flips or a rebuild); `None` when every
    /// cell kept its vertices and its id.
    pub previous: Option<PreviousTopology>,
}

impl MoveOutcome {
    /// Flips of either kind.
    pub fn flips(&self) -> usize {
        self.flips_2_3 + self.flips_3_2
    }
}

/// A regular triangulation and its points, kept regular under [`MovingTriangulation::move_points`]
/// (see the module documentation).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct MovingTriangulation {
    points: Vec<WeightedPoint>,
    triangulation: Triangulation,
    /// One cell incident to each point; `None` for hidden points.
    vertex_cell: Vec<Option<CellId>>,
    /// Per cell, the move that last visited it (dedups stars).
    stamp: Vec<u32>,
    epoch: u32,
}

/// A facet to test during the flips: cell slot, facet index and the cell's sorted vertex set
/// when the facet was queued (a reused slot no longer matches).
type QueuedFacet = (u32, u8, [u32; 4]);

fn sorted(v: [u32; 4]) -> [u32; 4] {
    let mut s = v;
    s.sort_unstable();
    s
}

fn facet_key(v: &[u32; 4], j: usize) -> [u32; 3] {
    let mut f = [0u32; 3];
    let mut m = 0;
    for (t, &x) in v.iter().enumerate() {
        if t != j {
            f[m] = x;
            m += 1;
        }
    }
    f.sort_unstable();
    f
}

/// Why a [`MovingTriangulation`] read back from a file is not one [`MovingTriangulation::
/// move_points`] can work on (a checkpoint whose digest holds but whose cells do not).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StructureError {
    /// A per-point or per-cell table has the wrong length.
    #[error("{what}: {got} entries for {expected}")]
    Length {
        /// The table.
        what: &'static str,
        /// Its entries.
        got: usize,
        /// What the points or cells need.
        expected: usize,
    },
    /// A cell names a point that does not exist, or one point twice.
    #[error("cell {cell}: vertices {vertices:?} are not four distinct points of {points}")]
    Vertices {
        /// The cell.
        cell: usize,
        /// Its vertices.
        vertices: [u32; 4],
        /// Points stored.
        points: usize,
    },
    /// A cell's neighbour does not exist or does not name the cell back.
    #[error("cell {cell}: the neighbour across facet {facet} is not a cell that names it back")]
    Neighbour {
        /// The cell.
        cell: usize,
        /// The facet (opposite vertex `facet`).
        facet: usize,
    },
    /// A cell is flat or inverted (exact orientation).
    #[error("cell {cell}: not positively oriented")]
    Orientation {
        /// The cell.
        cell: usize,
    },
    /// A point's incident cell does not contain it, or a point is both hidden and a vertex.
    #[error("point {point}: its incident cell and the hidden list disagree")]
    Incidence {
        /// The point.
        point: usize,
    },
}

impl MovingTriangulation {
    /// Checks what [`MovingTriangulation::move_points`] relies on: every cell has four distinct
    /// existing points as vertices, positive orientation and neighbours that name it back;
    /// every point's incident cell contains it, exactly the hidden points have none; the
    /// per-cell tables match the cells. (Not regularity: a structurally sound triangulation
    /// that is not regular is repaired or rebuilt by the next move.) For a triangulation read
    /// back from a file; one this type made has it by construction.
    pub fn check_structure(&self) -> Result<(), StructureError> {
        let (points, cells) = (self.points.len(), self.triangulation.cells.len());
        let length = |what, got, expected| {
            (got != expected).then_some(StructureError::Length {
                what,
                got,
                expected,
            })
        };
        if let Some(e) = length("incident cells", self.vertex_cell.len(), points)
            .or_else(|| length("visit stamps", self.stamp.len(), cells))
        {
            return Err(e);
        }
        for (c, cell) in self.triangulation.cells.iter().enumerate() {
            let v = cell.vertices;
            let s = sorted(v);
            if s[3] as usize >= points || s.windows(2).any(|w| w[0] == w[1]) {
                return Err(StructureError::Vertices {
                    cell: c,
                    vertices: v,
                    points,
                });
            }
            for (j, n) in cell.neighbours.iter().enumerate() {
                let Some(n) = n else { continue };
                let back = self
                    .triangulation
                    .cells
                    .get(n.index())
                    .is_some_and(|other| other.neighbours.contains(&Some(cell_id(c as u32))));
                if !back {
                    return Err(StructureError::Neighbour { cell: c, facet: j });
                }
            }
            if self.orient(v) <= 0 {
                return Err(StructureError::Orientation { cell: c });
            }
        }
        for (p, incident) in self.vertex_cell.iter().enumerate() {
            let hidden = self.triangulation.hidden.binary_search(&(p as u32)).is_ok();
            let sound = match incident {
                Some(c) => {
                    !hidden
                        && self
                            .triangulation
                            .cells
                            .get(c.index())
                            .is_some_and(|cell| cell.vertices.contains(&(p as u32)))
                }
                None => hidden,
            };
            if !sound {
                return Err(StructureError::Incidence { point: p });
            }
        }
        Ok(())
    }

    /// Starts from `triangulation`, which must be the regular triangulation of `points` (as
    /// [`crate::triangulate`] returns it).
    pub fn new(points: Vec<WeightedPoint>, triangulation: Triangulation) -> Self {
        let vertex_cell = vertex_cells(points.len(), &triangulation.cells);
        let stamp = vec![0; triangulation.cells.len()];
        Self {
            points,
            triangulation,
            vertex_cell,
            stamp,
            epoch: 0,
        }
    }

    /// Triangulates `points` from scratch.
    pub fn build(points: Vec<WeightedPoint>) -> Result<Self, Error> {
        let t = triangulate(&points)?;
        Ok(Self::new(points, t))
    }

    /// The current regular triangulation.
    pub fn triangulation(&self) -> &Triangulation {
        &self.triangulation
    }

    /// The points, at their current centres.
    pub fn points(&self) -> &[WeightedPoint] {
        &self.points
    }

    /// Moves point `i` to `centre` for every `(i, centre)` of `moves` (weights stay) and
    /// makes the triangulation the regular triangulation of the new points again (see the
    /// module documentation). Points not named keep their centres.
    ///
    /// Errors: an index out of range or a centre that is not finite or out of the supported
    /// magnitude, before anything changes; a from-scratch rebuild that fails.
    pub fn move_points(&mut self, moves: &[(u32, [f64; 3])]) -> Result<MoveOutcome, Error> {
        for &(i, c) in moves {
            let index = i as usize;
            if index >= self.points.len() {
                return Err(Error::Internal(index));
            }
            if !c.iter().all(|x| x.is_finite()) {
                return Err(Error::NotFinite {
                    index,
                    what: "position",
                });
            }
            if c.iter().any(|x| x.abs() > MAX_COORDINATE) {
                return Err(Error::OutOfRange {
                    index,
                    what: "position",
                });
            }
        }
        let start = Instant::now();
        let before: Vec<[f64; 3]> = self.points.iter().map(|p| p.position).collect();
        let mut moved: Vec<u32> = Vec::with_capacity(moves.len());
        for &(i, c) in moves {
            if self.points[i as usize].position != c {
                self.points[i as usize].position = c;
                moved.push(i);
            }
        }
        moved.sort_unstable();
        moved.dedup();
        let mut out = MoveOutcome {
            moved: moved.len(),
            ..MoveOutcome::default()
        };
        if moved.is_empty() {
            return Ok(out);
        }

        // The cells around the moved points.
        let affected = self.stars(&moved);
        out.checked_cells = affected.len();
        let inverted = affected.iter().any(|&c| {
            let v = self.triangulation.cells[c as usize].vertices;
            self.orient(v) <= 0
        });
        if inverted {
            out.check_seconds = start.elapsed().as_secs_f64();
            return self.rebuild(before, out, RebuildReason::InvertedCell);
        }
        // Their facets; a facet between two affected cells is tested once.
        let mut irregular: Vec<QueuedFacet> = Vec::new();
        let epoch = self.epoch;
        for &c in &affected {
            let cell = self.triangulation.cells[c as usize];
            for j in 0..4 {
                let Some(n) = cell.neighbours[j] else {
                    continue;
                };
                if self.stamp[n.index()] == epoch && (n.index() as u32) < c {
                    continue;
                }
                out.checked_facets += 1;
                if !self.facet_is_regular(c, j) {
                    irregular.push((c, j as u8, sorted(cell.vertices)));
                }
            }
        }
        if irregular.is_empty() {
            let appears = self.hidden_point_appears(&mut out);
            out.check_seconds = start.elapsed().as_secs_f64();
            if appears {
                return self.rebuild(before, out, RebuildReason::HiddenPointAppears);
            }
            out.changed_cells = affected.iter().map(|&c| cell_id(c)).collect();
            out.changed_cells.sort_unstable_by_key(|c| c.index());
            return Ok(out);
        }

        // Flips, on the working copy; the old topology is kept for the caller.
        out.check_seconds = start.elapsed().as_secs_f64();
        let repair = Instant::now();
        let previous_cells = self.triangulation.clone();
        let previous_vertex_cell = self.vertex_cell.clone();
        let budget = FLIP_BUDGET_BASE + FLIPS_PER_MOVED_POINT * moved.len();
        let mut flips = Flips::new(&mut self.triangulation.cells, &self.points);
        let result = flips.run(irregular, budget, &mut out);
        let created = std::mem::take(&mut flips.created);
        let dead = std::mem::take(&mut flips.dead);
        drop(flips);
        if let Err(reason) = result {
            self.triangulation = previous_cells;
            self.vertex_cell = previous_vertex_cell;
            let outcome = self.rebuild(before, out, reason);
            return outcome.map(|mut o| {
                o.repair_seconds = repair.elapsed().as_secs_f64();
                o
            });
        }
        // Compact: live slots keep their order.
        let n_slots = self.triangulation.cells.len();
        let mut new_id: Vec<Option<CellId>> = vec![None; n_slots];
        let mut count = 0u32;
        for (slot, id) in new_id.iter_mut().enumerate() {
            if !dead.get(slot).copied().unwrap_or(false) {
                *id = CellId::new(count);
                count += 1;
            }
        }
        let old_count = previous_cells.cells.len();
        let mut cells = Vec::with_capacity(count as usize);
        let mut origin = Vec::with_capacity(count as usize);
        let mut changed = Vec::new();
        // Old cells killed by the flips, by vertex set: a created cell with the vertices of one
        // of them is that cell again.
        let mut killed: HashMap<[u32; 4], CellId> = HashMap::new();
        for slot in 0..old_count {
            if dead.get(slot).copied().unwrap_or(false)
                || created.get(slot).copied().unwrap_or(false)
            {
                let v = previous_cells.cells[slot].vertices;
                killed.insert(sorted(v), cell_id(slot as u32));
            }
        }
        let moved_mark = {
            let mut m = vec![false; self.points.len()];
            for &v in &moved {
                m[v as usize] = true;
            }
            m
        };
        for slot in 0..n_slots {
            let Some(id) = new_id[slot] else {
                continue;
            };
            let mut cell = self.triangulation.cells[slot];
            cell.neighbours = cell.neighbours.map(|n| n.and_then(|n| new_id[n.index()]));
            let is_created = created.get(slot).copied().unwrap_or(false);
            let o = if is_created {
                killed.get(&sorted(cell.vertices)).copied()
            } else {
                Some(cell_id(slot as u32))
            };
            if is_created || cell.vertices.iter().any(|&v| moved_mark[v as usize]) {
                changed.push(id);
            }
            origin.push(o);
            cells.push(cell);
        }
        self.triangulation.cells = cells;
        self.vertex_cell = vertex_cells(self.points.len(), &self.triangulation.cells);
        self.stamp = vec![0; self.triangulation.cells.len()];
        self.epoch = 0;
        if self.hidden_point_appears(&mut out) {
            let (tri, vc) = (previous_cells, previous_vertex_cell);
            self.triangulation = tri;
            self.vertex_cell = vc;
            self.stamp = vec![0; self.triangulation.cells.len()];
            let outcome = self.rebuild(before, out, RebuildReason::HiddenPointAppears);
            return outcome.map(|mut o| {
                o.repair_seconds = repair.elapsed().as_secs_f64();
                o
            });
        }
        out.changed_cells = changed;
        out.repair_seconds = repair.elapsed().as_secs_f64();
        out.previous = Some(PreviousTopology {
            triangulation: previous_cells,
            positions: before,
            origin,
            vertex_cell: previous_vertex_cell,
        });
        Ok(out)
    }

    /// Builds the triangulation of the current points from scratch; every cell counts as
    /// changed, and cells keep the identity of the old cell with the same vertex set.
    fn rebuild(
        &mut self,
        before: Vec<[f64; 3]>,
        mut out: MoveOutcome,
        reason: RebuildReason,
    ) -> Result<MoveOutcome, Error> {
        let start = Instant::now();
        let fresh = triangulate(&self.points)?;
        let old = std::mem::replace(&mut self.triangulation, fresh);
        let by_vertices: HashMap<[u32; 4], CellId> = old
            .cells
            .iter()
            .enumerate()
            .map(|(i, c)| (sorted(c.vertices), cell_id(i as u32)))
            .collect();
        let origin = self
            .triangulation
            .cells
            .iter()
            .map(|c| by_vertices.get(&sorted(c.vertices)).copied())
            .collect();
        let old_vertex_cell = std::mem::replace(
            &mut self.vertex_cell,
            vertex_cells(self.points.len(), &self.triangulation.cells),
        );
        self.stamp = vec![0; self.triangulation.cells.len()];
        self.epoch = 0;
        out.rebuild = Some(reason);
        out.repair_seconds = start.elapsed().as_secs_f64();
        out.changed_cells = (0..self.triangulation.cells.len() as u32)
            .map(cell_id)
            .collect();
        out.previous = Some(PreviousTopology {
            triangulation: old,
            positions: before,
            origin,
            vertex_cell: old_vertex_cell,
        });
        Ok(out)
    }

    fn site(&self, v: u32) -> Site<'_> {
        let p = &self.points[v as usize];
        Site {
            p: &p.position,
            w: p.weight,
            rank: v,
        }
    }

    fn orient(&self, v: [u32; 4]) -> i32 {
        let p = |i: usize| &self.points[v[i] as usize].position;
        orient3d(p(0), p(1), p(2), p(3))
    }

    /// Whether the vertex across facet `j` of cell `c` is not in conflict with `c`.
    fn facet_is_regular(&self, c: u32, j: usize) -> bool {
        facet_is_regular(&self.triangulation.cells, &self.points, c, j)
    }

    /// The cells having a point of `moved` as vertex (each once, in discovery order); marks
    /// them with a new epoch in `stamp`.
    fn stars(&mut self, moved: &[u32]) -> Vec<u32> {
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            self.stamp.fill(0);
            self.epoch = 1;
        }
        let epoch = self.epoch;
        let cells = &self.triangulation.cells;
        let mut out = Vec::new();
        let mut stack = Vec::new();
        // Per cell, 1 + the position in `moved` of the last star that reached it: an O(1)
        // "seen in this star" test (a linear search of the star was most of the checks).
        let mut in_star = vec![0u32; cells.len()];
        let mut seen_here: Vec<u32> = Vec::new();
        for (tag, &v) in (1u32..).zip(moved) {
            let Some(start) = self.vertex_cell[v as usize] else {
                continue;
            };
            // Cells around v, through the facets that contain v.
            seen_here.clear();
            stack.clear();
            stack.push(start.index() as u32);
            seen_here.push(start.index() as u32);
            in_star[start.index()] = tag;
            while let Some(c) = stack.pop() {
                let cell = &cells[c as usize];
                let Some(i) = cell.vertices.iter().position(|&x| x == v) else {
                    continue;
                };
                for j in 0..4 {
                    if j == i {
                        continue;
                    }
                    if let Some(n) = cell.neighbours[j] {
                        if in_star[n.index()] != tag {
                            in_star[n.index()] = tag;
                            seen_here.push(n.index() as u32);
                            stack.push(n.index() as u32);
                        }
                    }
                }
            }
            for &c in &seen_here {
                if self.stamp[c as usize] != epoch {
                    self.stamp[c as usize] = epoch;
                    out.push(c);
                }
            }
        }
        out
    }

    /// Whether some hidden point is in conflict with a cell containing its centre.
    fn hidden_point_appears(&self, out: &mut MoveOutcome) -> bool {
        let cells = &self.triangulation.cells;
        for &h in &self.triangulation.hidden {
            out.checked_hidden += 1;
            let q = &self.points[h as usize].position;
            let containing = self.containing_cells(q);
            let conflict = containing.iter().any(|&c| {
                let v = cells[c as usize].vertices;
                power_test_perturbed([
                    self.site(v[0]),
                    self.site(v[1]),
                    self.site(v[2]),
                    self.site(v[3]),
                    self.site(h),
                ]) > 0
            });
            if conflict {
                return true;
            }
        }
        false
    }

    /// The cell containing `q` and, when `q` lies on its boundary, the neighbours across the
    /// facets `q` lies on (the builder's choice of one of them is then not known here, so
    /// both are tested). Empty outside the hull.
    fn containing_cells(&self, q: &[f64; 3]) -> Vec<u32> {
        let cells = &self.triangulation.cells;
        if cells.is_empty() {
            return Vec::new();
        }
        let pos = |v: u32| &self.points[v as usize].position;
        let mut c = 0usize;
        for _ in 0..=cells.len() {
            let cell = &cells[c];
            let p = cell.vertices.map(pos);
            let mut behind = None;
            let mut on = Vec::new();
            for j in 0..4 {
                let mut t = p;
                t[j] = q;
                let o = orient3d(t[0], t[1], t[2], t[3]);
                if o < 0 {
                    behind = Some(j);
                    break;
                }
                if o == 0 {
                    on.push(j);
                }
            }
            match behind {
                Some(j) => match cell.neighbours[j] {
                    Some(n) => c = n.index(),
                    None => return Vec::new(),
                },
                None => {
                    let mut out = vec![c as u32];
                    out.extend(
                        on.iter()
                            .filter_map(|&j| cell.neighbours[j])
                            .map(|n| n.index() as u32),
                    );
                    return out;
                }
            }
        }
        Vec::new()
    }
}

fn cell_id(i: u32) -> CellId {
    // Cell counts stay below the builder's MAX_CELLS < u32::MAX.
    CellId::new(i).unwrap_or_else(|| unreachable!("cell index {i} out of range"))
}

/// One incident cell per point (the first in cell order); `None` for points of no cell.
fn vertex_cells(n: usize, cells: &[Cell]) -> Vec<Option<CellId>> {
    let mut out = vec![None; n];
    for (c, cell) in cells.iter().enumerate() {
        for &v in &cell.vertices {
            if let Some(slot) = out.get_mut(v as usize) {
                if slot.is_none() {
                    *slot = CellId::new(c as u32);
                }
            }
        }
    }
    out
}

/// The index, in cell `n`, of the facet shared with cell `c`.
fn back_index(cells: &[Cell], n: usize, c: u32) -> Option<usize> {
    cells[n]
        .neighbours
        .iter()
        .position(|x| x.map(|x| x.index() as u32) == Some(c))
}

/// Whether the vertex across facet `j` of cell `c` is not in conflict with `c` (the builder's
/// perturbed power test, rank = point index).
fn facet_is_regular(cells: &[Cell], points: &[WeightedPoint], c: u32, j: usize) -> bool {
    let cell = cells[c as usize];
    let Some(n) = cell.neighbours[j] else {
        return true;
    };
    let Some(k) = back_index(cells, n.index(), c) else {
        return false;
    };
    let e = cells[n.index()].vertices[k];
    let site = |v: u32| {
        let p = &points[v as usize];
        Site {
            p: &p.position,
            w: p.weight,
            rank: v,
        }
    };
    let v = cell.vertices;
    power_test_perturbed([site(v[0]), site(v[1]), site(v[2]), site(v[3]), site(e)]) <= 0
}

/// The flip repair on the cell array: slots of removed cells are reused, the last ones may
/// stay dead (`dead`), `created` marks slots holding a cell made by a flip.
struct Flips<'a> {
    cells: &'a mut Vec<Cell>,
    points: &'a [WeightedPoint],
    dead: Vec<bool>,
    created: Vec<bool>,
    free: Vec<u32>,
}

/// A facet on the boundary of a region being replaced (sorted vertices) and the cell outside
/// it with the index of the facet there (`None` on the hull).
type BoundaryFacet = ([u32; 3], Option<(u32, usize)>);

/// What a non-regular facet allows.
enum Flip {
    /// Remove the two cells, add three around the segment between the opposite vertices.
    TwoThree([u32; 2], [[u32; 4]; 3]),
    /// Remove the three cells around an edge, add two.
    ThreeTwo([u32; 3], [[u32; 4]; 2]),
}

impl<'a> Flips<'a> {
    fn new(cells: &'a mut Vec<Cell>, points: &'a [WeightedPoint]) -> Self {
        let n = cells.len();
        Self {
            cells,
            points,
            dead: vec![false; n],
            created: vec![false; n],
            free: Vec::new(),
        }
    }

    fn pos(&self, v: u32) -> &[f64; 3] {
        &self.points[v as usize].position
    }

    fn orient(&self, a: u32, b: u32, c: u32, d: u32) -> i32 {
        orient3d(self.pos(a), self.pos(b), self.pos(c), self.pos(d))
    }

    /// Flips until no queued facet is non-regular; `Err` when stuck or over budget.
    fn run(
        &mut self,
        mut stack: Vec<QueuedFacet>,
        budget: usize,
        out: &mut MoveOutcome,
    ) -> Result<(), RebuildReason> {
        let mut postponed: Vec<QueuedFacet> = Vec::new();
        let mut flipped_since = false;
        loop {
            while let Some((c, j, key)) = stack.pop() {
                let slot = c as usize;
                if self.dead[slot] || sorted(self.cells[slot].vertices) != key {
                    continue;
                }
                out.checked_facets += 1;
                if facet_is_regular(self.cells, self.points, c, j as usize) {
                    continue;
                }
                match self.plan(c, j as usize) {
                    Some(flip) => {
                        if out.flips() >= budget {
                            return Err(RebuildReason::FlipBudget);
                        }
                        let new = match flip {
                            Flip::TwoThree(removed, added) => {
                                out.flips_2_3 += 1;
                                self.replace(&removed, &added)
                            }
                            Flip::ThreeTwo(removed, added) => {
                                out.flips_3_2 += 1;
                                self.replace(&removed, &added)
                            }
                        }
                        .ok_or(RebuildReason::FlipsStuck)?;
                        flipped_since = true;
                        for s in new {
                            let key = sorted(self.cells[s as usize].vertices);
                            for f in 0..4u8 {
                                stack.push((s, f, key));
                            }
                        }
                    }
                    None => postponed.push((c, j, key)),
                }
            }
            if postponed.is_empty() {
                return Ok(());
            }
            if !flipped_since {
                return Err(RebuildReason::FlipsStuck);
            }
            flipped_since = false;
            // Oldest first again (the stack pops from the end).
            postponed.reverse();
            stack.append(&mut postponed);
        }
    }

    /// The flip that removes the non-regular facet `j` of cell `c`, if one applies now.
    fn plan(&self, c: u32, j: usize) -> Option<Flip> {
        let a = self.cells[c as usize];
        let b_id = a.neighbours[j]?;
        let b_slot = b_id.index();
        let k = back_index(self.cells, b_slot, c)?;
        let b = self.cells[b_slot];
        let d = a.vertices[j];
        let e = b.vertices[k];
        let f: Vec<u32> = (0..4).filter(|&t| t != j).map(|t| a.vertices[t]).collect();
        let (x, y, z) = (f[0], f[1], f[2]);
        // Where the line d-e passes each edge of the facet.
        let s = [
            self.orient(d, e, x, y),
            self.orient(d, e, y, z),
            self.orient(d, e, z, x),
        ];
        if s.contains(&0) {
            return None;
        }
        if s[0] == s[1] && s[1] == s[2] {
            // The segment d-e pierces the facet: the union of the two cells is convex.
            return Some(Flip::TwoThree(
                [c, b_slot as u32],
                [[x, y, d, e], [y, z, d, e], [z, x, d, e]],
            ));
        }
        // Exactly one edge has the other sign: the line passes outside it. A 3-2 flip on that
        // edge applies when exactly three cells surround it.
        let odd = if s[1] == s[2] {
            0
        } else if s[0] == s[2] {
            1
        } else {
            2
        };
        let (p, q, r) = [(x, y, z), (y, z, x), (z, x, y)][odd];
        // The third cell: A's neighbour across (p, q, d) = opposite r in A.
        let ra = a.vertices.iter().position(|&v| v == r)?;
        let rb = b.vertices.iter().position(|&v| v == r)?;
        let third = a.neighbours[ra]?;
        if b.neighbours[rb]? != third {
            return None;
        }
        let t = self.cells[third.index()];
        if sorted(t.vertices) != sorted([p, q, d, e]) {
            return None;
        }
        // The edge p-q must pierce the triangle r-d-e for the two new cells to fill the union.
        let u = [
            self.orient(p, q, r, d),
            self.orient(p, q, d, e),
            self.orient(p, q, e, r),
        ];
        if u.contains(&0) || !(u[0] == u[1] && u[1] == u[2]) {
            return None;
        }
        Some(Flip::ThreeTwo(
            [c, b_slot as u32, third.index() as u32],
            [[r, d, e, p], [r, d, e, q]],
        ))
    }

    /// Replaces the cells `removed` (a connected region) by cells with the vertex sets
    /// `added` (which must fill the same region), linking them with each other and with the
    /// region's outside. Returns the new slots; `None` if a new cell would be flat or the
    /// facets do not match (the region was not filled).
    fn replace(&mut self, removed: &[u32], added: &[[u32; 4]]) -> Option<Vec<u32>> {
        // Orient the new cells first: nothing changes if one is flat.
        let mut oriented = Vec::with_capacity(added.len());
        for &v in added {
            let o = self.orient(v[0], v[1], v[2], v[3]);
            if o == 0 {
                return None;
            }
            oriented.push(if o > 0 { v } else { [v[1], v[0], v[2], v[3]] });
        }
        // The region's boundary facets and the cells outside them.
        let mut boundary: Vec<BoundaryFacet> = Vec::new();
        for &r in removed {
            let cell = self.cells[r as usize];
            for j in 0..4 {
                let n = cell.neighbours[j];
                if let Some(n) = n {
                    if removed.contains(&(n.index() as u32)) {
                        continue;
                    }
                }
                let outside = match n {
                    Some(n) => Some((n.index() as u32, back_index(self.cells, n.index(), r)?)),
                    None => None,
                };
                boundary.push((facet_key(&cell.vertices, j), outside));
            }
        }
        // Check the new facets match: each boundary facet once, inner facets twice.
        let mut keys: Vec<[u32; 3]> = Vec::new();
        for v in &oriented {
            for j in 0..4 {
                keys.push(facet_key(v, j));
            }
        }
        for (key, _) in &boundary {
            if keys.iter().filter(|k| *k == key).count() != 1 {
                return None;
            }
        }
        for k in &keys {
            let count = keys.iter().filter(|x| *x == k).count();
            let on_boundary = boundary.iter().any(|(b, _)| b == k);
            if !(on_boundary && count == 1 || !on_boundary && count == 2) {
                return None;
            }
        }
        // Commit: free the removed slots, take slots for the new cells.
        for &r in removed {
            self.dead[r as usize] = true;
            self.free.push(r);
        }
        // Reuse the lowest freed slots first (deterministic).
        self.free.sort_unstable_by(|a, b| b.cmp(a));
        let mut slots = Vec::with_capacity(oriented.len());
        for v in &oriented {
            let slot = match self.free.pop() {
                Some(s) => s,
                None => {
                    self.cells.push(Cell {
                        vertices: *v,
                        neighbours: [None; 4],
                    });
                    self.dead.push(false);
                    self.created.push(false);
                    (self.cells.len() - 1) as u32
                }
            };
            self.cells[slot as usize] = Cell {
                vertices: *v,
                neighbours: [None; 4],
            };
            self.dead[slot as usize] = false;
            self.created[slot as usize] = true;
            slots.push(slot);
        }
        for (a, &sa) in slots.iter().enumerate() {
            for j in 0..4 {
                let key = facet_key(&oriented[a], j);
                if let Some((_, outside)) = boundary.iter().find(|(b, _)| *b == key) {
                    if let Some((n, k)) = *outside {
                        self.cells[sa as usize].neighbours[j] = Some(cell_id(n));
                        self.cells[n as usize].neighbours[k] = Some(cell_id(sa));
                    }
                    continue;
                }
                for (b, &sb) in slots.iter().enumerate() {
                    if b == a {
                        continue;
                    }
                    if let Some(i) = (0..4).find(|&i| facet_key(&oriented[b], i) == key) {
                        self.cells[sa as usize].neighbours[j] = Some(cell_id(sb));
                        self.cells[sb as usize].neighbours[i] = Some(cell_id(sa));
                    }
                }
            }
        }
        Some(slots)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::SplitMix64;
    use crate::wall_spheres;
    use std::collections::BTreeSet;

    fn cell_sets(t: &Triangulation) -> BTreeSet<[u32; 4]> {
        t.cells.iter().map(|c| sorted(c.vertices)).collect()
    }

    /// The triangulation is the from-scratch one: same cells as vertex sets, same hidden
    /// points, positively oriented, neighbours symmetric.
    fn assert_is_scratch(m: &MovingTriangulation) {
        let scratch = triangulate(m.points()).unwrap();
        let t = m.triangulation();
        assert_eq!(cell_sets(t), cell_sets(&scratch));
        assert_eq!(t.cells.len(), scratch.cells.len());
        assert_eq!(t.hidden, scratch.hidden);
        for (c, cell) in t.cells.iter().enumerate() {
            let p = cell.vertices.map(|v| &m.points()[v as usize].position);
            assert!(orient3d(p[0], p[1], p[2], p[3]) > 0);
            for (j, n) in cell.neighbours.iter().enumerate() {
                if let Some(n) = n {
                    let back = back_index(&t.cells, n.index(), c as u32);
                    assert!(back.is_some(), "cell {c} facet {j}");
                    let k = back.unwrap();
                    assert_eq!(
                        facet_key(&cell.vertices, j),
                        facet_key(&t.cells[n.index()].vertices, k)
                    );
                }
            }
        }
    }

    /// Spheres of radius ~r in a unit box with its six wall spheres (the layout of a network).
    fn packing(n: usize, seed: u64) -> Vec<WeightedPoint> {
        let mut rng = SplitMix64::new(seed);
        let mut pts: Vec<WeightedPoint> = (0..n)
            .map(|_| {
                let r = rng.uniform(0.04, 0.08);
                WeightedPoint {
                    position: [rng.next_f64(), rng.next_f64(), rng.next_f64()],
                    weight: r * r,
                }
            })
            .collect();
        pts.extend(wall_spheres([-0.1; 3], [1.1; 3], 5e4));
        pts
    }

    #[test]
    fn small_random_moves_flip_and_equal_the_scratch_build() {
        let mut m = MovingTriangulation::build(packing(300, 7)).unwrap();
        let mut rng = SplitMix64::new(11);
        let (mut flips, mut rebuilds, mut unchanged) = (0, 0, 0);
        for round in 0..40 {
            let amplitude = [1e-6, 2e-3, 1e-2][round / 14];
            let mut moves: Vec<(u32, [f64; 3])> = Vec::new();
            for i in 0..300u32 {
                if rng.next_f64() < 0.3 {
                    let p = m.points()[i as usize].position;
                    moves.push((i, p.map(|x| x + rng.uniform(-amplitude, amplitude))));
                }
            }
            let before = m.triangulation().clone();
            let out = m.move_points(&moves).unwrap();
            assert_is_scratch(&m);
            flips += out.flips();
            match (&out.previous, out.rebuild) {
                (None, _) => {
                    unchanged += 1;
                    assert_eq!(cell_sets(m.triangulation()), cell_sets(&before));
                }
                (Some(_), Some(_)) => rebuilds += 1,
                (Some(prev), None) => {
                    assert!(out.flips() > 0);
                    // Cells that kept their vertex set name their old cell.
                    for (c, o) in m.triangulation().cells.iter().zip(&prev.origin) {
                        if let Some(o) = o {
                            assert_eq!(
                                sorted(c.vertices),
                                sorted(prev.triangulation.cells[o.index()].vertices)
                            );
                        }
                    }
                }
            }
        }
        eprintln!("{flips} flips, {rebuilds} rebuilds, {unchanged} unchanged");
        assert!(flips > 20, "{flips} flips");
        assert!(unchanged > 0, "some moves keep the topology");
        assert!(
            rebuilds < 20,
            "{rebuilds} rebuilds: the flips should repair most moves"
        );
    }

    /// A sound triangulation passes the structure check, before and after moves with flips;
    /// each kind of damage a corrupted file could bring is named.
    #[test]
    fn the_structure_check_passes_sound_triangulations_and_names_each_fault() {
        let mut m = MovingTriangulation::build(packing(200, 5)).unwrap();
        assert_eq!(m.check_structure(), Ok(()));
        let mut rng = SplitMix64::new(3);
        for _ in 0..5 {
            let moves: Vec<(u32, [f64; 3])> = (0..200u32)
                .map(|i| {
                    let p = m.points()[i as usize].position;
                    (i, p.map(|x| x + rng.uniform(-5e-3, 5e-3)))
                })
                .collect();
            m.move_points(&moves).unwrap();
            assert_eq!(m.check_structure(), Ok(()));
        }
        let n = m.points().len() as u32;
        let broken = |f: &dyn Fn(&mut MovingTriangulation)| {
            let mut copy = m.clone();
            f(&mut copy);
            copy.check_structure().unwrap_err()
        };
        assert!(matches!(
            broken(&|t| t.triangulation.cells[3].vertices[1] = n),
            StructureError::Vertices { cell: 3, .. }
        ));
        assert!(matches!(
            broken(&|t| {
                let v = t.triangulation.cells[3].vertices;
                t.triangulation.cells[3].vertices = [v[0], v[0], v[2], v[3]];
            }),
            StructureError::Vertices { cell: 3, .. }
        ));
        assert!(matches!(
            broken(&|t| t.triangulation.cells[3].vertices.swap(0, 1)),
            StructureError::Orientation { cell: 3 }
        ));
        let far = cell_id(m.triangulation().cells.len() as u32 + 7);
        assert!(matches!(
            broken(&|t| {
                let j = (0..4)
                    .find(|&j| t.triangulation.cells[3].neighbours[j].is_some())
                    .unwrap();
                t.triangulation.cells[3].neighbours[j] = Some(far);
            }),
            StructureError::Neighbour { cell: 3, .. }
        ));
        assert!(matches!(
            broken(&|t| t.vertex_cell[0] = None),
            StructureError::Incidence { point: 0 }
        ));
        assert!(matches!(
            broken(&|t| {
                t.stamp.pop();
            }),
            StructureError::Length { .. }
        ));
    }

    #[test]
    fn large_moves_rebuild_and_equal_the_scratch_build() {
        let mut m = MovingTriangulation::build(packing(200, 3)).unwrap();
        let mut rng = SplitMix64::new(5);
        for _ in 0..5 {
            // Swap far-apart points: cells turn over.
            let moves: Vec<(u32, [f64; 3])> = (0..200u32)
                .map(|i| (i, [rng.next_f64(), rng.next_f64(), rng.next_f64()]))
                .collect();
            let out = m.move_points(&moves).unwrap();
            assert!(out.rebuild.is_some());
            assert_is_scratch(&m);
        }
    }

    #[test]
    fn lattice_ties_are_repaired_with_the_builders_perturbation() {
        // Equal spheres on a cubic grid: about a third of the power tests are exact ties.
        let mut pts: Vec<WeightedPoint> = Vec::new();
        for i in 0..6 {
            for j in 0..6 {
                for k in 0..6 {
                    pts.push(WeightedPoint {
                        position: [f64::from(i), f64::from(j), f64::from(k)],
                        weight: 0.25,
                    });
                }
            }
        }
        pts.extend(wall_spheres([-0.5; 3], [5.5; 3], 5e4));
        let mut m = MovingTriangulation::build(pts).unwrap();
        // Dyadic moves keep many ties exact.
        for (step, &i) in [43u32, 44, 79, 80, 115, 150].iter().enumerate() {
            let mut p = m.points()[i as usize].position;
            p[step % 3] += 0.125;
            m.move_points(&[(i, p)]).unwrap();
            assert_is_scratch(&m);
            p[(step + 1) % 3] -= 0.0625;
            m.move_points(&[(i, p)]).unwrap();
            assert_is_scratch(&m);
        }
    }

    #[test]
    fn a_point_moved_into_a_big_sphere_hides_and_reappears_when_moved_out() {
        let mut pts = packing(100, 9);
        // A big sphere and a small one beside it.
        pts[0] = WeightedPoint {
            position: [0.5, 0.5, 0.5],
            weight: 0.3 * 0.3,
        };
        pts[1] = WeightedPoint {
            position: [0.95, 0.95, 0.95],
            weight: 0.01 * 0.01,
        };
        let mut m = MovingTriangulation::build(pts).unwrap();
        let inside = m.move_points(&[(1, [0.52, 0.5, 0.49])]).unwrap();
        assert_is_scratch(&m);
        assert!(m.triangulation().hidden.contains(&1));
        assert!(inside.previous.is_some());
        let out = m.move_points(&[(1, [0.95, 0.9, 0.95])]).unwrap();
        assert_is_scratch(&m);
        assert!(!m.triangulation().hidden.contains(&1));
        assert_eq!(out.rebuild, Some(RebuildReason::HiddenPointAppears));
    }

    #[test]
    fn located_points_lie_in_the_previous_cell() {
        let mut m = MovingTriangulation::build(packing(150, 21)).unwrap();
        let mut rng = SplitMix64::new(2);
        let mut located = 0;
        for _ in 0..10 {
            let moves: Vec<(u32, [f64; 3])> = (0..150u32)
                .map(|i| {
                    let p = m.points()[i as usize].position;
                    (i, p.map(|x| x + rng.uniform(-5e-3, 5e-3)))
                })
                .collect();
            let out = m.move_points(&moves).unwrap();
            let Some(prev) = &out.previous else {
                continue;
            };
            for (c, o) in m.triangulation().cells.iter().zip(&prev.origin) {
                if o.is_some() || c.vertices.iter().any(|&v| v >= 150) {
                    continue;
                }
                let p = c.vertices.map(|v| m.points()[v as usize].position);
                let q = [0, 1, 2].map(|k| p.iter().map(|x| x[k]).sum::<f64>() / 4.0);
                let found = prev.locate(&q, c.vertices[0]).expect("inside the hull");
                let old = prev.triangulation.cells[found.index()].vertices;
                let op = old.map(|v| &prev.positions[v as usize]);
                for j in 0..4 {
                    let mut t = op;
                    t[j] = &q;
                    assert!(orient3d(t[0], t[1], t[2], t[3]) >= 0);
                }
                located += 1;
            }
        }
        assert!(located > 0);
    }

    #[test]
    fn unmoved_points_and_bad_indices() {
        let mut m = MovingTriangulation::build(packing(50, 1)).unwrap();
        let p = m.points()[3].position;
        let out = m.move_points(&[(3, p)]).unwrap();
        assert_eq!((out.moved, out.previous.is_none()), (0, true));
        assert!(m.move_points(&[(10_000, p)]).is_err());
        assert!(matches!(
            m.move_points(&[(3, [f64::NAN, 0.0, 0.0])]),
            Err(Error::NotFinite { index: 3, .. })
        ));
        assert_eq!(m.points()[3].position, p, "nothing changed on error");
    }
}
