//! Incremental construction (Bowyer-Watson for regular triangulations).
//!
//! The triangulation is closed by one infinite vertex: every convex-hull facet `abc` carries an
//! infinite cell `abc + INF`. A point is located by a stochastic visibility walk from the last
//! created cell; the cells it is in conflict with (a connected set) are removed and the boundary
//! of that region is joined to the new point. Vertices that only appeared in removed cells lose
//! their power cell and are reported hidden. If the cell containing the point is not in
//! conflict, the point itself is hidden.

use super::order::SplitMix;
use super::predicates::{orient2d, orient3d, power_test_2d_perturbed, power_test_perturbed, Site};
use super::WeightedPoint;

// Sentinels. Vertex ids and cell ids live in different arrays; each sentinel has a value of its
// own, so one mistaken for another never matches.

/// The infinite vertex (a vertex id: no point has it, input indices stay below 2^32 - 2).
const INF: u32 = u32::MAX;
/// Marks a free cell slot, in `v[0]` (a vertex id no point has).
const FREE_SLOT: u32 = u32::MAX - 1;
/// A neighbour not linked yet (a cell id no cell has: [`Builder::alloc`] stays below it).
const UNLINKED: u32 = u32::MAX - 2;
/// Most cell slots the working triangulation may hold (their ids stay below [`UNLINKED`]).
pub(crate) const MAX_CELLS: usize = UNLINKED as usize;

/// Why a point could not be inserted; both carry the point's input index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum InsertError {
    /// The structure became inconsistent (a guard: exact predicates exclude it).
    Inconsistent(usize),
    /// The insertion needs more than [`MAX_CELLS`] cell slots.
    TooManyCells(usize),
}

/// A cell of the working triangulation. Finite cells are positively oriented; an infinite cell
/// is oriented so that replacing `INF` by a point strictly outside its hull facet gives a
/// positive orientation.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TCell {
    pub v: [u32; 4],
    pub n: [u32; 4],
}

impl TCell {
    /// A live cell without the infinite vertex.
    pub fn is_finite(&self) -> bool {
        self.v[0] != FREE_SLOT && !self.v.contains(&INF)
    }
}

/// The working triangulation and the scratch buffers of insertion.
pub(crate) struct Builder<'a> {
    pts: &'a [WeightedPoint],
    /// Perturbation rank (input index) of each vertex.
    rank: &'a [u32],
    pub cells: Vec<TCell>,
    free: Vec<u32>,
    /// Per cell: `2 epoch + 1` if in conflict with the current point, `2 epoch` if tested and
    /// not in conflict (one array: one cache line per neighbour visited).
    stamp: Vec<u32>,
    vmark: Vec<u32>,
    epoch: u32,
    pub hidden: Vec<u32>,
    last: u32,
    rng: SplitMix,
    stack: Vec<u32>,
    conflict: Vec<u32>,
    boundary: Vec<(u32, u8)>,
    pending: Vec<([u32; 4], u32, u8, usize)>,
    /// Open-addressing table matching the new facets around the new point, keyed by the
    /// facet's edge opposite the point; a slot is live when its stamp is the current epoch.
    table: Vec<(u64, u32, u8)>,
    table_stamp: Vec<u32>,
    new_cells: Vec<u32>,
}

#[inline]
fn edge_key(a: u32, b: u32) -> u64 {
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    (u64::from(lo) << 32) | u64::from(hi)
}

impl<'a> Builder<'a> {
    /// Starts from the tetrahedron `seed` (four non-coplanar vertex ids); vertex `v` is
    /// `pts[v]` with perturbation rank `rank[v]`.
    pub fn new(pts: &'a [WeightedPoint], rank: &'a [u32], seed: [u32; 4]) -> Self {
        let mut b = Builder {
            pts,
            rank,
            cells: Vec::with_capacity(pts.len() * 7 + 16),
            free: Vec::new(),
            stamp: Vec::new(),
            vmark: vec![0; pts.len()],
            epoch: 0,
            hidden: Vec::new(),
            last: 0,
            rng: SplitMix::new(0x00C0_FFEE),
            stack: Vec::new(),
            conflict: Vec::new(),
            boundary: Vec::new(),
            pending: Vec::new(),
            table: Vec::new(),
            table_stamp: Vec::new(),
            new_cells: Vec::new(),
        };
        let mut v = seed;
        if b.orient(v) < 0 {
            v.swap(0, 1);
        }
        b.cells.push(TCell {
            v,
            n: [UNLINKED; 4],
        });
        for j in 0..4 {
            let mut w = v;
            w[j] = INF;
            w.swap((j + 1) % 4, (j + 2) % 4);
            b.cells.push(TCell {
                v: w,
                n: [UNLINKED; 4],
            });
        }
        // Link the five cells by matching facets (brute force).
        for c in 0..5 {
            for i in 0..4 {
                let f = facet_sorted(&b.cells[c].v, i);
                for d in 0..5 {
                    if d == c {
                        continue;
                    }
                    for k in 0..4 {
                        if facet_sorted(&b.cells[d].v, k) == f {
                            b.cells[c].n[i] = d as u32;
                        }
                    }
                }
            }
        }
        b.stamp = vec![0; b.cells.len()];
        b
    }

    #[inline(always)]
    fn pos(&self, v: u32) -> &'a [f64; 3] {
        &self.pts[v as usize].position
    }

    #[inline(always)]
    fn site(&self, v: u32) -> Site<'a> {
        let p = &self.pts[v as usize];
        Site {
            p: &p.position,
            w: p.weight,
            rank: self.rank[v as usize],
        }
    }

    fn orient(&self, v: [u32; 4]) -> i32 {
        orient3d(
            self.pos(v[0]),
            self.pos(v[1]),
            self.pos(v[2]),
            self.pos(v[3]),
        )
    }

    /// Whether point `q` is in conflict with cell `c` (would destroy it).
    fn in_conflict(&self, c: u32, q: u32) -> bool {
        let v = self.cells[c as usize].v;
        if let Some(j) = v.iter().position(|&x| x == INF) {
            let mut w = v;
            w[j] = q;
            let o = self.orient(w);
            if o != 0 {
                return o > 0;
            }
            let f = [v[(j + 1) & 3], v[(j + 2) & 3], v[(j + 3) & 3]];
            power_test_2d_perturbed([
                self.site(f[0]),
                self.site(f[1]),
                self.site(f[2]),
                self.site(q),
            ]) > 0
        } else {
            power_test_perturbed([
                self.site(v[0]),
                self.site(v[1]),
                self.site(v[2]),
                self.site(v[3]),
                self.site(q),
            ]) > 0
        }
    }

    /// A cell containing `q` (closed), or an infinite cell whose hull facet `q` is strictly
    /// outside of. `None` if the walk visits more steps than there are cells, which exact
    /// predicates exclude (the in-front relation of a regular triangulation is acyclic).
    fn locate(&mut self, q: u32) -> Option<u32> {
        let qp = self.pos(q);
        let mut c = self.last;
        if self.cells[c as usize].v.contains(&INF) {
            let j = self.cells[c as usize]
                .v
                .iter()
                .position(|&x| x == INF)
                .unwrap_or(0);
            c = self.cells[c as usize].n[j];
        }
        let mut prev = None;
        for _ in 0..=self.cells.len() {
            let cell = self.cells[c as usize];
            if cell.v.contains(&INF) {
                return Some(c);
            }
            let start = (self.rng.next_u64() & 3) as usize;
            let mut next = None;
            for t in 0..4 {
                let j = (start + t) & 3;
                let nb = cell.n[j];
                if Some(nb) == prev {
                    continue;
                }
                let mut p = [
                    self.pos(cell.v[0]),
                    self.pos(cell.v[1]),
                    self.pos(cell.v[2]),
                    self.pos(cell.v[3]),
                ];
                p[j] = qp;
                if orient3d(p[0], p[1], p[2], p[3]) < 0 {
                    next = Some(nb);
                    break;
                }
            }
            let Some(next) = next else {
                return Some(c);
            };
            prev = Some(c);
            c = next;
        }
        None
    }

    /// Stores `cell` in a free slot or a new one; `None` when a new slot would reach
    /// [`MAX_CELLS`].
    fn alloc(&mut self, cell: TCell) -> Option<u32> {
        if let Some(id) = self.free.pop() {
            self.cells[id as usize] = cell;
            Some(id)
        } else if self.cells.len() < MAX_CELLS {
            self.cells.push(cell);
            self.stamp.push(0);
            Some((self.cells.len() - 1) as u32)
        } else {
            None
        }
    }

    /// Inserts vertex `q`. Returns `Ok(false)` if `q` is hidden.
    pub fn insert(&mut self, q: u32) -> Result<bool, InsertError> {
        let input = self.rank[q as usize] as usize;
        let c0 = self.locate(q).ok_or(InsertError::Inconsistent(input))?;
        if !self.in_conflict(c0, q) {
            self.hidden.push(q);
            return Ok(false);
        }
        self.epoch += 1;
        let epoch = self.epoch;
        self.stack.clear();
        self.conflict.clear();
        self.boundary.clear();
        let (tested, in_conflict) = (2 * epoch, 2 * epoch + 1);
        self.stamp[c0 as usize] = in_conflict;
        self.stack.push(c0);
        self.conflict.push(c0);
        while let Some(c) = self.stack.pop() {
            for j in 0..4 {
                let nb = self.cells[c as usize].n[j];
                let st = self.stamp[nb as usize];
                if st == in_conflict {
                    continue;
                }
                if st == tested {
                    self.boundary.push((c, j as u8));
                    continue;
                }
                if self.in_conflict(nb, q) {
                    self.stamp[nb as usize] = in_conflict;
                    self.stack.push(nb);
                    self.conflict.push(nb);
                } else {
                    self.stamp[nb as usize] = tested;
                    self.boundary.push((c, j as u8));
                }
            }
        }

        // Vertices on the boundary keep a power cell; the others of removed cells are hidden.
        for &(c, j) in &self.boundary {
            let v = self.cells[c as usize].v;
            for (i, &x) in v.iter().enumerate() {
                if i != j as usize && x != INF {
                    self.vmark[x as usize] = epoch;
                }
            }
        }
        for &c in &self.conflict {
            for &x in &self.cells[c as usize].v {
                if x != INF && self.vmark[x as usize] != epoch {
                    self.vmark[x as usize] = epoch;
                    self.hidden.push(x);
                }
            }
        }

        // Record the new cells before freeing the removed slots.
        self.pending.clear();
        for &(c, j) in &self.boundary {
            let cell = self.cells[c as usize];
            let out = cell.n[j as usize];
            let k = self.cells[out as usize]
                .n
                .iter()
                .position(|&x| x == c)
                .unwrap_or(0);
            let mut v = cell.v;
            v[j as usize] = q;
            self.pending.push((v, out, j, k));
        }
        for i in 0..self.conflict.len() {
            let c = self.conflict[i];
            self.cells[c as usize].v[0] = FREE_SLOT;
            self.free.push(c);
        }
        self.new_cells.clear();
        // A table at least twice the number of facets to match (3 per new cell).
        let bits = (6 * self.pending.len())
            .next_power_of_two()
            .trailing_zeros()
            .max(4);
        let size = 1usize << bits;
        if self.table.len() < size {
            self.table.resize(size, (0, 0, 0));
            self.table_stamp.resize(size, 0);
        }
        let mask = size - 1;
        for i in 0..self.pending.len() {
            let (v, out, j, k) = self.pending[i];
            let mut n = [UNLINKED; 4];
            n[j as usize] = out;
            let id = self
                .alloc(TCell { v, n })
                .ok_or(InsertError::TooManyCells(input))?;
            self.cells[out as usize].n[k] = id;
            self.new_cells.push(id);
            for f in 0..4u8 {
                if f == j {
                    continue;
                }
                // The facet opposite v[f] contains q and the two vertices other than v[f], q.
                let mut e = [0u32; 2];
                let mut m = 0;
                for (t, &x) in v.iter().enumerate() {
                    if t != f as usize && t != j as usize {
                        e[m] = x;
                        m += 1;
                    }
                }
                let key = edge_key(e[0], e[1]);
                let mut slot = (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - bits)) as usize;
                loop {
                    if self.table_stamp[slot] != epoch {
                        self.table_stamp[slot] = epoch;
                        self.table[slot] = (key, id, f);
                        break;
                    }
                    let (k2, c2, f2) = self.table[slot];
                    if k2 == key {
                        // Second occurrence: link, and retire the slot (keys occur twice).
                        self.cells[id as usize].n[f as usize] = c2;
                        self.cells[c2 as usize].n[f2 as usize] = id;
                        self.table[slot].0 = u64::MAX;
                        break;
                    }
                    slot = (slot + 1) & mask;
                }
            }
        }
        // Every new facet must have found its twin (the boundary of the region is closed).
        if self
            .new_cells
            .iter()
            .any(|&c| self.cells[c as usize].n.contains(&UNLINKED))
        {
            return Err(InsertError::Inconsistent(input));
        }
        self.last = *self
            .new_cells
            .iter()
            .find(|&&c| !self.cells[c as usize].v.contains(&INF))
            .unwrap_or(&self.new_cells[0]);
        Ok(true)
    }
}

fn facet_sorted(v: &[u32; 4], i: usize) -> [u32; 3] {
    let mut f = [0u32; 3];
    let mut m = 0;
    for (t, &x) in v.iter().enumerate() {
        if t != i {
            f[m] = x;
            m += 1;
        }
    }
    f.sort_unstable();
    f
}

/// Whether three points are collinear (exactly).
pub(crate) fn collinear(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3]) -> bool {
    orient2d(a, b, c, 0, 1) == 0 && orient2d(a, b, c, 1, 2) == 0 && orient2d(a, b, c, 2, 0) == 0
}
