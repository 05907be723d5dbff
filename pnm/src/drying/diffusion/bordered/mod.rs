//! The bordered strategy (`linear_solver = "bordered"`, the default): exact, and the one
//! production runs take.
//!
//! Keep the factor F of the matrix A0 of the last refactorisation (a *restart*). The pores that
//! became gas since then (set K, m of them) had identity rows in A0, so A0 = diag(A_RR, I_K) and
//! the current matrix is A_RR bordered by their rows and columns. With C = A_RK (sparse),
//! W = A_RR^-1 C (one solve with F per new pore, stored) and the Schur complement
//! S = A_KK - C^T W (m x m, Cholesky extended by one row per new pore):
//! x_K = S^-1 (b_K - C^T z), x_R = z - W x_K with z = F^-1 b0 computed at the restart.
//!
//! - F covers only the rows that are gas at the restart (liquid rows are identity and decoupled;
//!   early in drying the gas region is little more than the boundary layer).
//! - W is only ever read on the front (factor rows next to liquid at the restart: the menisci
//!   and the border columns' rows), so it is computed and kept there only, by a forward sweep
//!   over the reach of c_i's few non-zeros and a backward sweep over the front's paths (module
//!   `sparse_solve`, which reads faer's supernodal layout: see its guard test). A pore whose
//!   factor neighbours are all border pores has c_i = 0 and needs no solve; otherwise its column
//!   is usually ready, solved in a batch with the columns of the pores expected to empty next
//!   ([`VapourSolver::prefetch`]).
//! - x_R is never formed: the cluster rates are kept up to date incrementally (module `rates`).
//! - F is refreshed by the cost model of [`Field::border_full`] (counts only, no clocks); its
//!   elimination order is AMD (or, for a dryer carried over to an updated network, the kept
//!   order of the whole system restricted to the gas rows) or, on large gas regions, nested
//!   dissection of the pore positions (module `ordering`), whichever puts fewer factor
//!   entries on the front rows' paths.
//!
//! Free of I/O and logging.

mod ordering;
mod rates;
mod sparse_solve;

use super::{
    factorize_llt, llt_solve, symbolic_cholesky_with, DiffusionError, SolverOptions, SolverStats,
    VapourNetwork, VapourSolver, VapourSystem,
};
use crate::drying::clusters::{ClusterId, Clusters};
use crate::drying::ids::dense_id;
use faer::dyn_stack::MemBuffer;
use faer::sparse::linalg::cholesky::SymbolicCholesky;
use faer::sparse::linalg::SupernodalThreshold;
use faer::Par;
use ordering::nested_dissection;
use rates::MeniscusRates;
use sparse_solve::{dot, SparseRhsSolver};
use std::sync::Arc;

pub(crate) use sparse_solve::MAX_BATCH;

dense_id!(
    /// A row of the restart's factor F: a pore that was gas at the restart ("compact" index,
    /// into z and F).
    FactorRow
);

dense_id!(
    /// A front row: a factor row next to liquid at the restart, the only rows W is kept on
    /// (index into a W column).
    FrontRow
);

dense_id!(
    /// A border row: a pore emptied since the restart, in order (index into u, W, C, L_S).
    BorderRow
);

/// Cost model: a fresh factorisation (ordering, symbolic and numeric) costs about this many
/// O(m^2) border operations per entry of the factor L. Measured on the Mono 1600 network
/// (docs/drying.md); only the restart points depend on it, never the accuracy.
const REFACTOR_WORK_PER_FACTOR_ENTRY: f64 = 16.0;

/// Default of [`SolverOptions::dissection_min_rows`]: gas regions of at least this many rows
/// also get a nested-dissection order, kept when its front paths hold fewer factor entries than
/// AMD's. Below, the two fill alike (Mono 1600, 14 k rows: 1.45 M vs 1.52 M entries all gas)
/// and the second analysis would cost more than it saves (a third more restart time there,
/// perf); from 45 k rows on dissection wins by up to 1.7x (docs/drying.md). Tests that want
/// both orders compared on small networks set the option to 1.
pub(super) const DISSECTION_MIN_ROWS: usize = 20_000;

/// At most this many stored entries of W (m columns of the front's size), 128 MiB.
const MAX_BORDER_ENTRIES: usize = 1 << 24;

/// The bordered strategy: the vapour field and the cluster rates kept from it.
pub(super) struct Bordered {
    field: Field,
    rates: MeniscusRates,
}

/// The vapour field as factor, border and Schur solution (see the module docs).
struct Field {
    system: VapourSystem,
    /// Power centre of each row's pore, for the nested-dissection ordering.
    row_positions: Vec<[f64; 3]>,
    /// False until the first restart.
    has_factor: bool,
    border_size: usize,
    dissection_min_rows: usize,
    stats: SolverStats,
    border: Border,
    /// Counts the restarts (fresh factor, empty border).
    generation: u64,
    /// An elimination order of all system rows ([`super::VapourPattern`]): when given, a
    /// restart orders its gas rows as this order does instead of by AMD of the gas rows.
    order: Option<Arc<[usize]>>,
}

/// State of the bordered solver since the last factorisation (see the module docs). Its
/// factor covers only the rows that were gas at the factorisation ("compact" indices).
#[derive(Default)]
struct Border {
    /// Factor row of each system row; `None` when it was liquid at the restart.
    of_row: Vec<Option<FactorRow>>,
    /// Full row of each compact index.
    gas_rows: Vec<usize>,
    /// Compact matrix (full symmetric storage).
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    values: Vec<f64>,
    symbolic: Option<SymbolicCholesky<usize>>,
    factor: Vec<f64>,
    solve_stack: Option<MemBuffer>,
    /// Solves for the sparse border columns c_i (forward sweep over their reach only).
    column_solver: Option<SparseRhsSolver>,
    /// Front row of each factor row, if it is one: the front is the rows next to a liquid pore
    /// at the restart. Only these rows of W are ever read (by the rates and the Schur rows: a
    /// border pore was liquid at the restart, so its factor neighbours are front rows), so W is
    /// computed and stored on them only.
    front_of: Vec<Option<FrontRow>>,
    /// Compact row of each front index.
    front_rows: Vec<usize>,
    /// W columns solved ahead for pores that are still liquid, with their pore: a pore's
    /// column c = A_R,k is fixed from the restart on (its factor neighbours are gas and stay
    /// so), so its W can be computed before it empties, several in one sweep.
    prefetched: Vec<(u32, Vec<f64>)>,
    /// Border row of each system row; `None` for the rows of A_RR (and liquid ones).
    index: Vec<Option<BorderRow>>,
    /// Rows that joined the border, in order.
    rows: Vec<usize>,
    /// Sparse columns c_i = A_R,k_i (compact indices).
    c: Vec<Vec<(usize, f64)>>,
    /// W columns on the front rows (front index order).
    w: Vec<Vec<f64>>,
    /// Rows of the Cholesky factor of S (row i has i + 1 entries).
    ls: Vec<Vec<f64>>,
    /// v = L_S^-1 y with y_i = b_ki - c_i . z: y_i never changes once row i has joined, so v
    /// only grows by one entry per new border row.
    v: Vec<f64>,
    /// Border work since the last restart (sum of m^2 over the steps), for the cost model.
    work: f64,
    /// z = F^-1 b0 (compact).
    z: Vec<f64>,
    /// Solution on the border rows (x_K), in border order.
    u: Vec<f64>,
    /// Pore of each border row, in border order.
    pores: Vec<u32>,
}

impl Bordered {
    /// The strategy for `system`, every pore liquid; `positions[p]` is pore p's power centre;
    /// `order` an elimination order of all system rows for the restarts (else AMD per restart).
    pub(super) fn new(
        system: VapourSystem,
        positions: &[[f64; 3]],
        options: SolverOptions,
        order: Option<Arc<[usize]>>,
    ) -> Self {
        let n = system.rows();
        let row_positions = (0..positions.len())
            .filter(|&p| system.shape.row_of[p].is_some())
            .map(|p| positions[p])
            .collect();
        Self {
            rates: MeniscusRates::new(system.psi_ambient),
            field: Field {
                row_positions,
                has_factor: false,
                border_size: options.border_size,
                dissection_min_rows: options.dissection_min_rows,
                stats: SolverStats {
                    rows: n,
                    ..SolverStats::default()
                },
                border: Border {
                    index: vec![None; n],
                    ..Border::default()
                },
                generation: 0,
                order,
                system,
            },
        }
    }
}

impl VapourSolver for Bordered {
    fn set_gas(&mut self, pore: usize, net: &VapourNetwork) {
        let f = &mut self.field;
        let r = f.system.set_gas(pore, net);
        if f.has_factor {
            f.border.index[r] = Some(BorderRow::new(f.border.rows.len()));
            f.border.rows.push(r);
            f.border.pores.push(pore as u32);
        }
    }

    fn solve(&mut self, _net: &VapourNetwork) -> Result<(), DiffusionError> {
        self.field.stats.solves += 1;
        if self.field.system.rows() == 0 {
            return Ok(());
        }
        self.field.bordered_solve()
    }

    fn psi(&self, pore: usize) -> f64 {
        self.field.psi(pore)
    }

    fn cluster_rates(&mut self, clusters: &Clusters, net: &VapourNetwork, rates: &mut Vec<f64>) {
        self.rates.rates(&self.field, clusters, net, rates);
    }

    fn pore_emptying(
        &mut self,
        clusters: &Clusters,
        net: &VapourNetwork,
        pore: usize,
        cluster: ClusterId,
    ) {
        self.rates
            .pore_emptying(&self.field, clusters, net, pore, cluster);
    }

    fn part_moved(
        &mut self,
        clusters: &Clusters,
        net: &VapourNetwork,
        part: &[usize],
        from: ClusterId,
        to: ClusterId,
    ) {
        self.rates
            .part_moved(&self.field, clusters, net, part, from, to);
    }

    fn lookahead(&self) -> usize {
        MAX_BATCH
    }

    fn may_prefetch_for(&self, winner: u32) -> bool {
        self.field.may_prefetch_for(winner)
    }

    fn prefetch(&mut self, likely: &[u32], net: &VapourNetwork) {
        self.field.prefetch_columns(likely, net);
    }

    fn stats(&self) -> SolverStats {
        self.field.stats
    }
}

impl Field {
    /// psi of pore `p` in the last solution (ambient pores psi_inf, liquid pores 0).
    fn psi(&self, p: usize) -> f64 {
        match self.system.shape.row_of[p] {
            None => self.system.psi_ambient,
            Some(r) if self.system.gas[p] => self.gas_psi(r.index()),
            Some(_) => 0.0,
        }
    }

    /// psi of gas row `r`, computed on demand (the solve itself only forms x on the border
    /// rows): x_K = u, x_R = z - W u. A row that became gas after the last solve reads 0, its
    /// value (liquid) in that solution.
    fn gas_psi(&self, r: usize) -> f64 {
        let b = &self.border;
        if let Some(i) = b.index[r] {
            return b.u.get(i.index()).copied().unwrap_or(0.0);
        }
        let Some(c) = b.of_row[r] else {
            return 0.0;
        };
        let Some(f) = b.front_of[c.index()] else {
            return self.interior_psi(c.index());
        };
        let mut v = b.z[c.index()];
        for (ui, w) in b.u.iter().zip(&b.w) {
            v -= ui * w[f.index()];
        }
        v
    }

    /// psi on a factor row away from the front, where W is not computed: x_R = z - F^-1 (C u)
    /// by one solve with the factor. Only for on-demand reads ([`VapourSolver::psi`]); the
    /// stepping never needs it.
    fn interior_psi(&self, c: usize) -> f64 {
        let b = &self.border;
        let Some(symbolic) = &b.symbolic else {
            return b.z[c];
        };
        let nc = b.z.len();
        let mut v = vec![0.0; nc];
        for (ui, col) in b.u.iter().zip(&b.c) {
            for &(q, cq) in col {
                v[q] += cq * ui;
            }
        }
        let mut stack = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        llt_solve(symbolic, &b.factor, &mut v, &mut stack);
        b.z[c] - v[c]
    }

    /// Number of bordered restarts so far: changes whenever z and the factor rows change.
    fn generation(&self) -> u64 {
        self.generation
    }

    /// Index into [`Field::z`] of gas pore `p` when its row belongs to the current factor (it
    /// was gas at the last restart); `None` for ambient, liquid and border pores.
    #[inline]
    fn factor_index(&self, p: usize) -> Option<FactorRow> {
        let r = self.system.shape.row_of[p]?;
        if !self.system.gas[p] {
            return None;
        }
        self.border.of_row.get(r.index()).copied().flatten()
    }

    /// Index into the [`Field::border_columns`] of factor row `c` (a [`Field::factor_index`])
    /// when it is a front row (next to liquid at the last restart; the only rows W is kept on).
    #[inline]
    fn front_index(&self, c: FactorRow) -> Option<FrontRow> {
        self.border.front_of.get(c.index()).copied().flatten()
    }

    /// z = F^-1 b0 on the factor rows (the field at the last restart).
    fn z(&self) -> &[f64] {
        &self.border.z
    }

    /// Columns of W = F^-1 C, one per border pore, on the front rows
    /// ([`Field::front_index`]).
    fn border_columns(&self) -> &[Vec<f64>] {
        &self.border.w
    }

    /// psi on the border pores (x_K), in border order.
    fn border_solution(&self) -> &[f64] {
        &self.border.u
    }

    /// Pores that emptied since the last restart (the border), in order.
    fn border_pores(&self) -> &[u32] {
        &self.border.pores
    }
}

impl Field {
    /// Factorises the current system restricted to the gas rows (liquid rows are identity and
    /// decoupled, so they are left out: early in drying the gas region is little more than the
    /// boundary layer), stores z = F^-1 b and empties the border.
    fn restart_border(&mut self) -> Result<(), DiffusionError> {
        self.generation += 1;
        let b = &mut self.border;
        for &r in &b.rows {
            b.index[r] = None;
        }
        b.rows.clear();
        b.pores.clear();
        b.u.clear();
        b.c.clear();
        b.w.clear();
        b.ls.clear();
        b.v.clear();
        b.prefetched.clear();
        b.work = 0.0;
        // Compact pattern over the gas rows (ascending, so row indices stay sorted).
        b.of_row.clear();
        b.of_row.resize(self.system.rows(), None);
        b.gas_rows.clear();
        let s = &self.system;
        b.gas_rows.extend(
            s.shape
                .row_of
                .iter()
                .zip(&s.gas)
                .filter_map(|(r, &gas)| r.filter(|_| gas).map(|r| r.index())),
        );
        b.gas_rows.sort_unstable();
        for (i, &r) in b.gas_rows.iter().enumerate() {
            b.of_row[r] = Some(FactorRow::new(i));
        }
        let nc = b.gas_rows.len();
        b.front_of.clear();
        b.front_rows.clear();
        for (i, &r) in b.gas_rows.iter().enumerate() {
            let s = &self.system;
            let next_to_liquid = s.shape.row_idx[s.shape.col_ptr[r]..s.shape.col_ptr[r + 1]]
                .iter()
                .any(|&q| b.of_row[q].is_none());
            if next_to_liquid {
                b.front_of.push(Some(FrontRow::new(b.front_rows.len())));
                b.front_rows.push(i);
            } else {
                b.front_of.push(None);
            }
        }
        b.col_ptr.clear();
        b.row_idx.clear();
        b.values.clear();
        b.col_ptr.push(0);
        for &r in &b.gas_rows {
            let s = &self.system;
            for slot in s.shape.col_ptr[r]..s.shape.col_ptr[r + 1] {
                if let Some(q) = b.of_row[s.shape.row_idx[slot]] {
                    b.row_idx.push(q.index());
                    b.values.push(s.values[slot]);
                }
            }
            b.col_ptr.push(b.row_idx.len());
        }
        b.z.clear();
        if nc == 0 {
            b.symbolic = None;
            self.has_factor = true;
            return Ok(());
        }
        // The border columns are sweeps over this factor along the front rows' paths to the
        // root: keep the ordering, AMD (or the kept order below) or nested dissection, whose
        // paths hold fewer entries (AMD wins on the irregular gas regions of mid-drying,
        // nested dissection late in drying, when the gas region is the whole 3D body;
        // docs/drying.md). Supernodal even when small, so the border columns always take the
        // sparse solve.
        let storage = SupernodalThreshold::FORCE_SUPERNODAL;
        // With a kept order of the whole system (carried-over dryers of two-way coupling) the
        // gas rows are eliminated in that order: a pure function of the topology and the gas
        // set, without an AMD pass per restart. Its fill is at most that of the whole
        // system's factor restricted to the gas rows (a fill path within the gas rows is one
        // in the whole graph).
        let compact_order: Option<Vec<usize>> = self.order.as_ref().map(|order| {
            order
                .iter()
                .filter_map(|&r| b.of_row[r].map(FactorRow::index))
                .collect()
        });
        let first = symbolic_cholesky_with(
            nc,
            &b.col_ptr,
            &b.row_idx,
            compact_order.as_deref(),
            storage,
        )?;
        let first_solver = SparseRhsSolver::new(&first, b.front_rows.clone());
        let (symbolic, solver) = if nc >= self.dissection_min_rows {
            let positions: Vec<[f64; 3]> =
                b.gas_rows.iter().map(|&r| self.row_positions[r]).collect();
            let order = nested_dissection(&positions, &b.col_ptr, &b.row_idx);
            let dissected =
                symbolic_cholesky_with(nc, &b.col_ptr, &b.row_idx, Some(&order), storage)?;
            let dissected_solver = SparseRhsSolver::new(&dissected, b.front_rows.clone());
            let cost = |solver: &Option<SparseRhsSolver>, symbolic| {
                solver.as_ref().map(|s| s.backward_entries(symbolic))
            };
            match (
                cost(&first_solver, &first),
                cost(&dissected_solver, &dissected),
            ) {
                (Some(a), Some(d)) if d < a => {
                    self.stats.dissection_orderings += 1;
                    (dissected, dissected_solver)
                }
                _ => (first, first_solver),
            }
        } else {
            (first, first_solver)
        };
        // The numeric factorisation sets every value (it zeroes them first): only the length
        // matters, so a first factor takes zeroed pages from the allocator instead of
        // writing zeros twice (no result depends on it).
        let len = symbolic.len_val();
        if b.factor.capacity() < len {
            b.factor = vec![0.0; len];
        } else {
            b.factor.resize(len, 0.0);
        }
        let mut stack = MemBuffer::new(
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        );
        factorize_llt(
            &symbolic,
            (&b.col_ptr, &b.row_idx, &b.values),
            &mut b.factor,
            &mut stack,
        )?;
        b.solve_stack = Some(MemBuffer::new(
            symbolic.solve_in_place_scratch::<f64>(1, Par::Seq),
        ));
        self.stats.factorizations += 1;
        self.stats.factor_nnz = symbolic.len_val();
        b.column_solver = solver;
        b.symbolic = Some(symbolic);
        self.has_factor = true;
        b.z = b.gas_rows.iter().map(|&r| self.system.rhs[r]).collect();
        let mut z = std::mem::take(&mut b.z);
        self.compact_solve(&mut z);
        self.border.z = z;
        Ok(())
    }

    /// Applies the compact factor's inverse to `v` in place.
    fn compact_solve(&mut self, v: &mut [f64]) {
        let b = &mut self.border;
        let (Some(symbolic), Some(stack)) = (&b.symbolic, &mut b.solve_stack) else {
            return;
        };
        self.stats.factor_solves += 1;
        llt_solve(symbolic, &b.factor, v, stack);
    }

    /// `pores` are the pores expected to empty next, most likely first. When the first has no
    /// W column yet, solves the columns of the first [`MAX_BATCH`] of them that have none in
    /// one sweep over the factor (bit-identical to solving each alone when it empties). Does
    /// nothing when the next solve restarts.
    fn prefetch_columns(&mut self, pores: &[u32], net: &VapourNetwork) {
        let g = &net.conductance;
        match pores.first() {
            Some(&p) if self.may_prefetch_for(p) => {}
            _ => return,
        }
        let cached = |b: &Border, p: u32| b.prefetched.iter().any(|e| e.0 == p);
        let mut batch: Vec<(u32, Vec<(usize, f64)>)> = Vec::with_capacity(MAX_BATCH);
        for &p in pores {
            if batch.len() == MAX_BATCH {
                break;
            }
            let pu = p as usize;
            if self.system.shape.row_of[pu].is_none()
                || self.system.gas[pu]
                || cached(&self.border, p)
            {
                continue;
            }
            // c = A_R,p as set_gas will make it: -g to every neighbour that is a factor row,
            // in adjacency order (repeated throats add up in the same order).
            let mut c: Vec<(usize, f64)> = Vec::new();
            for &(t, q) in net.adjacency.neighbours(pu) {
                let Some(rq) = self.system.shape.row_of[q as usize] else {
                    continue;
                };
                if let Some(qc) = self.border.of_row[rq.index()] {
                    if g[t as usize] != 0.0 {
                        c.push((qc.index(), -g[t as usize]));
                    }
                }
            }
            if !c.is_empty() {
                batch.push((p, c));
            } else if batch.is_empty() {
                // The pore emptying now needs no column: nothing to solve this step.
                return;
            }
        }
        let b = &mut self.border;
        let (Some(symbolic), Some(solver)) = (&b.symbolic, &mut b.column_solver) else {
            return;
        };
        let columns: Vec<&[(usize, f64)]> = batch.iter().map(|e| e.1.as_slice()).collect();
        let mut out = vec![vec![0.0; b.front_rows.len()]; batch.len()];
        let mut views: Vec<&mut [f64]> = out.iter_mut().map(|o| o.as_mut_slice()).collect();
        solver.solve_batch(symbolic, &b.factor, &columns, &mut views);
        self.stats.factor_solves += 1;
        self.stats.batch_columns += batch.len() as u64;
        // Keep the newest few batches; a guess that did not come true ages out.
        if b.prefetched.len() >= 4 * MAX_BATCH {
            b.prefetched.drain(..MAX_BATCH);
        }
        b.prefetched.extend(batch.iter().map(|e| e.0).zip(out));
    }

    /// False when [`Field::prefetch_columns`] with `winner` (the pore emptying now) first would
    /// do nothing whatever the other pores: no factor, the next solve restarts, or the column
    /// of `winner` is already solved. Lets the caller skip building its list of likely pores on
    /// most steps.
    fn may_prefetch_for(&self, winner: u32) -> bool {
        self.has_factor
            && !self.border_full()
            && !self.border.prefetched.iter().any(|e| e.0 == winner)
    }

    /// F^-1 c on the front rows for a sparse border column c (compact indices): the sparse-rhs
    /// solver when the factor is supernodal, else the general solve.
    fn column_solve(&mut self, c: &[(usize, f64)]) -> Vec<f64> {
        let b = &mut self.border;
        let mut w = vec![0.0; b.front_rows.len()];
        if let (Some(symbolic), Some(solver)) = (&b.symbolic, &mut b.column_solver) {
            self.stats.factor_solves += 1;
            solver.solve(symbolic, &b.factor, c, &mut w);
            return w;
        }
        let mut full = vec![0.0; b.gas_rows.len()];
        for &(q, v) in c {
            full[q] += v;
        }
        self.compact_solve(&mut full);
        for (wf, &r) in w.iter_mut().zip(&self.border.front_rows) {
            *wf = full[r];
        }
        w
    }

    /// Restart rule of the bordered solver: the border has reached `border_size` pores, or W
    /// would outgrow [`MAX_BORDER_ENTRIES`], or (cost model) the border work since the restart,
    /// sum over steps of m^2 (the Schur solve and the new Schur row are O(m^2) each), exceeds
    /// [`REFACTOR_WORK_PER_FACTOR_ENTRY`] x nnz(L) (the cost of a fresh factor). All counts, no
    /// clocks: the restart steps, hence the results, are the same on every run.
    fn border_full(&self) -> bool {
        let b = &self.border;
        let m = b.rows.len();
        m > self.border_size
            || m.saturating_mul(b.front_rows.len().max(1)) > MAX_BORDER_ENTRIES
            || b.work > REFACTOR_WORK_PER_FACTOR_ENTRY * self.stats.factor_nnz as f64
    }

    // Dense triangular algebra on the small Schur factor reads clearest with index loops.
    #[allow(clippy::needless_range_loop)]
    fn bordered_solve(&mut self) -> Result<(), DiffusionError> {
        if !self.has_factor || self.border_full() {
            return self.restart_border();
        }
        // Extend W, C and the Cholesky factor of S by the members added since the last solve.
        while self.border.c.len() < self.border.rows.len() {
            let i = self.border.c.len();
            let r = self.border.rows[i];
            let mut c = Vec::new();
            let mut akk = vec![0.0; i + 1];
            let s = &self.system;
            for slot in s.shape.col_ptr[r]..s.shape.col_ptr[r + 1] {
                let q = s.shape.row_idx[slot];
                let v = s.values[slot];
                match (self.border.index[q], self.border.of_row[q]) {
                    (Some(j), _) => akk[j.index()] += v,
                    (None, Some(qc)) if v != 0.0 => c.push((qc.index(), v)),
                    _ => {}
                }
            }
            // c_i sits on front rows only; keep its front indices for the dot products with W.
            let pore = self.border.pores[i];
            let w = if c.is_empty() {
                vec![0.0; self.border.front_rows.len()]
            } else if let Some(at) = self.border.prefetched.iter().position(|e| e.0 == pore) {
                let w = self.border.prefetched.swap_remove(at).1;
                self.stats.prefetched_columns += 1;
                // Tests check every prefetched column bit for bit against its own solve (not
                // counted in the stats).
                #[cfg(test)]
                {
                    let solves = self.stats.factor_solves;
                    let own = self.column_solve(&c);
                    self.stats.factor_solves = solves;
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&w), bits(&own), "prefetched W column of pore {pore}");
                }
                w
            } else {
                self.column_solve(&c)
            };
            // A border pore was liquid at the restart, so its factor neighbours are front rows.
            let cf: Vec<(usize, f64)> = c
                .iter()
                .map(|&(q, v)| {
                    let f = self.border.front_of[q].expect("a border column sits on the front");
                    (f.index(), v)
                })
                .collect();
            // Row i of S: S_ij = A_kikj - c_i . w_j (j <= i).
            let mut srow = Vec::with_capacity(i + 1);
            for j in 0..i {
                let cw: f64 = cf.iter().map(|&(f, v)| v * self.border.w[j][f]).sum();
                srow.push(akk[j] - cw);
            }
            let cw: f64 = cf.iter().map(|&(f, v)| v * w[f]).sum();
            let sii = akk[i] - cw;
            // Forward substitution for the new factor row.
            let mut l = Vec::with_capacity(i + 1);
            for j in 0..i {
                let lj = &self.border.ls[j];
                let acc = srow[j] - dot(&l[..j], &lj[..j]);
                l.push(acc / lj[j]);
            }
            let d2 = sii - dot(&l, &l);
            if d2.is_nan() || d2 <= 0.0 {
                // Lost positive definiteness to rounding: start over from a fresh factor.
                return self.restart_border();
            }
            l.push(d2.sqrt());
            // The new entry of v = L_S^-1 y.
            let cz: f64 = c.iter().map(|&(q, v)| v * self.border.z[q]).sum();
            let yi = self.system.rhs[r] - cz;
            let vi = (yi - dot(&l[..i], &self.border.v)) / l[i];
            self.border.v.push(vi);
            self.border.ls.push(l);
            self.border.c.push(c);
            self.border.w.push(w);
        }
        let m = self.border.rows.len();
        // u = L_S^-T v, sweeping the stored rows of L_S (row i holds L_S[i][0..=i]).
        let mut u = std::mem::take(&mut self.border.u);
        u.clear();
        u.extend_from_slice(&self.border.v);
        for i in (0..m).rev() {
            let li = &self.border.ls[i];
            u[i] /= li[i];
            let ui = u[i];
            for (uk, l) in u[..i].iter_mut().zip(&li[..i]) {
                *uk -= l * ui;
            }
        }
        self.border.work += (m * m) as f64;
        self.border.u = u;
        Ok(())
    }
}
