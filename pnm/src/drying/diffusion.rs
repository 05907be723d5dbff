//! Vapour diffusion in the gas pores, linear in psi = phi - phi* with phi = ln(p - p_v).
//!
//! One row per non-ambient pore, fixed for the whole run so the sparsity pattern (and the
//! symbolic Cholesky factorisation, with its fill-reducing ordering) is computed once:
//! - a gas pore i has A_ii = sum_j g_ij over all its throats, A_ij = -g_ij for each gas
//!   non-ambient neighbour j, and b_i = sum over ambient neighbours of g_ij psi_inf;
//! - a liquid pore (full or partial, Dirichlet psi = 0) has an identity row and b_i = 0.
//!
//! When a pore empties its row and column change (a rank-2 update). Two solvers:
//! - `Direct`: numeric refactorisation with the stored symbolic part, then a direct solve;
//! - `Bordered` (exact, the default): keep the factor F of the matrix A0 of the last
//!   refactorisation. The pores that became gas since then (set K, m of them) had identity rows in
//!   A0, so A0 = diag(A_RR, I_K) and the current matrix is A_RR bordered by their rows and columns.
//!   With C = A_RK (sparse), W = A_RR^-1 C (one solve with F per new pore, stored) and the Schur
//!   complement S = A_KK - C^T W (m x m, Cholesky extended by one row per new pore):
//!   x_K = S^-1 (b_K - C^T z), x_R = z - W x_K with z = F^-1 b0 computed at the refactorisation.
//!   W is only ever read on the front (factor rows next to liquid at the refactorisation: the
//!   menisci and the border columns' rows), so it is computed and kept there only, by a forward
//!   sweep over the reach of c_i's few non-zeros and a backward sweep over the front's paths
//!   (module `sparse_solve`). A pore whose factor neighbours are all border pores has c_i = 0 and
//!   needs no solve; otherwise its column is usually ready, solved in a batch with the columns of
//!   the pores expected to empty next ([`VapourSystem::prefetch_columns`]). F is refreshed by
//!   the cost model of [`VapourSystem::border_full`]; its elimination order is AMD or, on large
//!   gas regions, nested dissection of the pore positions (module `ordering`), whichever puts
//!   fewer factor entries on the front rows' paths.
//!
//! Free of I/O and logging.

use super::network::Adjacency;
use super::ordering::nested_dissection;
use super::sparse_solve::{dot, SparseRhsSolver, MAX_BATCH};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use run_config::LinearSolver;

/// Marks an ambient pore (not a row of the system).
const NO_ROW: u32 = u32::MAX;

/// Bordered solver, cost model: a fresh factorisation (ordering, symbolic and numeric) costs
/// about this many O(m^2) border operations per entry of the factor L. Measured on the Mono 1600
/// network (docs/drying.md); only the restart points depend on it, never the accuracy.
const REFACTOR_WORK_PER_FACTOR_ENTRY: f64 = 16.0;

/// Bordered solver: gas regions of at least this many rows also get a nested-dissection order,
/// kept when its front paths hold fewer factor entries than AMD's. Below, the two fill alike
/// (Mono 1600, 14 k rows: 1.45 M vs 1.52 M entries all gas) and the second analysis would cost
/// more than it saves (a third more restart time there, perf); from 45 k rows on dissection
/// wins by up to 1.7x (docs/drying.md). Unit tests compare both orders on small networks.
#[cfg(not(test))]
const DISSECTION_MIN_ROWS: usize = 20_000;
#[cfg(test)]
const DISSECTION_MIN_ROWS: usize = 1;

/// Bordered solver: at most this many stored entries of W (m columns of the front's size),
/// 128 MiB.
const MAX_BORDER_ENTRIES: usize = 1 << 24;

/// Counters of the linear solver, for benchmarks and reports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SolverStats {
    /// Solves done.
    pub solves: u64,
    /// Numeric Cholesky factorisations done.
    pub factorizations: u64,
    /// Solves with the stored factor (triangular solve pairs; a batch of border columns counts
    /// once), all solvers.
    pub factor_solves: u64,
    /// Bordered solver: border columns W_i that were solved ahead, in a batch, before their pore
    /// emptied.
    pub prefetched_columns: u64,
    /// Bordered solver: border columns solved in batches, the guesses that did not come true
    /// included (the sweeps' arithmetic grows with it).
    pub batch_columns: u64,
    /// Bordered solver: restarts whose factor took the nested-dissection order (fewer entries
    /// on the front rows' paths than AMD's); the others took AMD.
    pub dissection_orderings: u64,
    /// Size of the system (non-ambient pores).
    pub rows: usize,
    /// Stored entries of the Cholesky factor (fill of the fixed pattern).
    pub factor_nnz: usize,
}

/// Settings of the solver.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SolverOptions {
    pub(crate) kind: LinearSolver,
    pub(crate) border_size: usize,
}

/// Why the diffusion system could not be solved.
#[derive(Debug, Clone, thiserror::Error)]
pub enum DiffusionError {
    /// faer refused the symbolic or numeric factorisation.
    #[error("vapour diffusion factorisation failed: {0}")]
    Factorization(String),
}

/// The vapour diffusion system of one network.
pub(crate) struct VapourSystem {
    row_of: Vec<u32>,
    /// Power centre of each row's pore, for the bordered solver's nested-dissection ordering.
    row_positions: Vec<[f64; 3]>,
    gas: Vec<bool>,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    values: Vec<f64>,
    diag: Vec<usize>,
    /// Per throat: slots of (a, b) and (b, a), or usize::MAX when an end is ambient.
    throat_slots: Vec<[usize; 2]>,
    rhs: Vec<f64>,
    psi_ambient: f64,
    symbolic: SymbolicCholesky<usize>,
    factor: Vec<f64>,
    has_factor: bool,
    factor_stack: MemBuffer,
    solve_stack: MemBuffer,
    /// Current solution (per row).
    x: Vec<f64>,
    options: SolverOptions,
    stats: SolverStats,
    border: Border,
    /// Counts the bordered solver's restarts (fresh factor, empty border).
    generation: u64,
}

/// State of the bordered solver since the last factorisation (see the module docs). Its
/// factor covers only the rows that were gas at the factorisation ("compact" indices).
#[derive(Default)]
struct Border {
    /// Compact index of each full row, or NO_ROW (liquid at the factorisation).
    of_row: Vec<u32>,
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
    /// Front index of each compact row, or NO_ROW: the front is the rows next to a liquid pore
    /// at the restart. Only these rows of W are ever read (by the rates and the Schur rows: a
    /// border pore was liquid at the restart, so its factor neighbours are front rows), so W is
    /// computed and stored on them only.
    front_of: Vec<u32>,
    /// Compact row of each front index.
    front_rows: Vec<usize>,
    /// W columns solved ahead for pores that are still liquid, with their pore: a pore's
    /// column c = A_R,k is fixed from the restart on (its factor neighbours are gas and stay
    /// so), so its W can be computed before it empties, several in one sweep.
    prefetched: Vec<(u32, Vec<f64>)>,
    /// Border index of each row, or NO_ROW for rows of A_RR.
    index: Vec<u32>,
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

impl VapourSystem {
    /// Builds the pattern for all non-ambient pores, every pore liquid (identity rows).
    /// `ambient[p]` marks Dirichlet psi_inf pores; `g[t]` is the conductance of throat t.
    pub(crate) fn new(
        adj: &Adjacency,
        throats: &[[u32; 2]],
        ambient: &[bool],
        positions: &[[f64; 3]],
        psi_ambient: f64,
        options: SolverOptions,
    ) -> Result<Self, DiffusionError> {
        let n_pores = ambient.len();
        let mut row_of = vec![NO_ROW; n_pores];
        let mut n = 0usize;
        for p in 0..n_pores {
            if !ambient[p] {
                row_of[p] = n as u32;
                n += 1;
            }
        }
        // Column r holds the diagonal and every non-ambient neighbour (sorted, unique); the
        // matrix is symmetric, so rows and columns share the pattern.
        let mut col_ptr = Vec::with_capacity(n + 1);
        col_ptr.push(0usize);
        let mut row_idx = Vec::new();
        let mut diag = vec![0usize; n];
        let mut col = Vec::new();
        for p in 0..n_pores {
            let r = row_of[p];
            if r == NO_ROW {
                continue;
            }
            col.clear();
            col.push(r as usize);
            for &(_, q) in adj.neighbours(p) {
                let rq = row_of[q as usize];
                if rq != NO_ROW {
                    col.push(rq as usize);
                }
            }
            col.sort_unstable();
            col.dedup();
            let start = row_idx.len();
            for (k, &i) in col.iter().enumerate() {
                if i == r as usize {
                    diag[r as usize] = start + k;
                }
            }
            row_idx.extend_from_slice(&col);
            col_ptr.push(row_idx.len());
        }
        let slot = |col_ptr: &[usize], row_idx: &[usize], c: usize, r: usize| -> usize {
            let s = &row_idx[col_ptr[c]..col_ptr[c + 1]];
            col_ptr[c] + s.binary_search(&r).unwrap_or_else(|_| unreachable!())
        };
        let throat_slots = throats
            .iter()
            .map(|&[a, b]| {
                let (ra, rb) = (row_of[a as usize], row_of[b as usize]);
                if ra == NO_ROW || rb == NO_ROW {
                    [usize::MAX; 2]
                } else {
                    [
                        slot(&col_ptr, &row_idx, rb as usize, ra as usize),
                        slot(&col_ptr, &row_idx, ra as usize, rb as usize),
                    ]
                }
            })
            .collect();
        let mut values = vec![0.0; row_idx.len()];
        for &d in &diag {
            values[d] = 1.0;
        }
        let symbolic = symbolic_cholesky(n, &col_ptr, &row_idx)?;
        let factor = vec![0.0; symbolic.len_val()];
        let factor_nnz = symbolic.len_val();
        let factor_stack = MemBuffer::new(
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        );
        let solve_stack = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        let row_positions = (0..n_pores)
            .filter(|&p| row_of[p] != NO_ROW)
            .map(|p| positions[p])
            .collect();
        Ok(Self {
            row_of,
            row_positions,
            gas: vec![false; n_pores],
            col_ptr,
            row_idx,
            values,
            diag,
            throat_slots,
            rhs: vec![0.0; n],
            psi_ambient,
            symbolic,
            factor,
            has_factor: false,
            factor_stack,
            solve_stack,
            x: vec![0.0; n],
            options,
            stats: SolverStats {
                rows: n,
                factor_nnz,
                ..SolverStats::default()
            },
            border: Border {
                index: vec![NO_ROW; n],
                ..Border::default()
            },
            generation: 0,
        })
    }

    /// Makes non-ambient pore `k` a gas pore (unknown psi). `g[t]` are throat conductances.
    pub(crate) fn set_gas(&mut self, k: usize, adj: &Adjacency, g: &[f64]) {
        let r = self.row_of[k];
        debug_assert!(r != NO_ROW && !self.gas[k]);
        let r = r as usize;
        let mut diag = 0.0;
        let mut rhs = 0.0;
        for &(t, q) in adj.neighbours(k) {
            let gt = g[t as usize];
            diag += gt;
            let rq = self.row_of[q as usize];
            if rq == NO_ROW {
                rhs += gt * self.psi_ambient;
            } else if self.gas[q as usize] {
                let [s1, s2] = self.throat_slots[t as usize];
                self.values[s1] -= gt;
                self.values[s2] -= gt;
            }
        }
        self.values[self.diag[r]] = diag;
        self.rhs[r] = rhs;
        self.gas[k] = true;
        if self.options.kind == LinearSolver::Bordered && self.has_factor {
            self.border.index[r] = self.border.rows.len() as u32;
            self.border.rows.push(r);
            self.border.pores.push(k as u32);
        }
    }

    /// psi of pore `p` in the last solution (ambient pores psi_inf, liquid pores 0).
    #[inline]
    pub(crate) fn psi(&self, p: usize) -> f64 {
        let r = self.row_of[p];
        if r == NO_ROW {
            self.psi_ambient
        } else if !self.gas[p] {
            0.0
        } else if self.options.kind == LinearSolver::Bordered {
            self.bordered_psi(r as usize)
        } else {
            self.x[r as usize]
        }
    }

    /// psi of gas row `r` under the bordered solver, computed on demand (the solve itself only
    /// forms x on the border rows): x_K = u, x_R = z - W u.
    fn bordered_psi(&self, r: usize) -> f64 {
        let b = &self.border;
        let i = b.index[r];
        if i != NO_ROW {
            // A border row that has not been solved for yet holds its warm start.
            return b.u.get(i as usize).copied().unwrap_or(self.x[r]);
        }
        let c = b.of_row[r];
        if c == NO_ROW {
            return self.x[r];
        }
        let c = c as usize;
        let f = b.front_of[c];
        if f == NO_ROW {
            return self.interior_psi(c);
        }
        let mut v = b.z[c];
        for (ui, w) in b.u.iter().zip(&b.w) {
            v -= ui * w[f as usize];
        }
        v
    }

    /// psi on a factor row away from the front, where W is not computed: x_R = z - F^-1 (C u)
    /// by one solve with the factor. Only for on-demand reads ([`VapourSystem::psi`]); the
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

    /// Solver counters.
    pub(crate) fn stats(&self) -> SolverStats {
        self.stats
    }

    /// True for the bordered solver, whose solution is kept as z, W and u (see the module docs)
    /// and read through [`VapourSystem::factor_index`] and the `border_*` accessors.
    pub(crate) fn is_bordered(&self) -> bool {
        self.options.kind == LinearSolver::Bordered
    }

    /// Number of bordered restarts so far: changes whenever z and the factor rows change.
    pub(crate) fn generation(&self) -> u64 {
        self.generation
    }

    /// Index into [`VapourSystem::z`] of gas pore `p` when its row belongs to the current
    /// factor (it was gas at the last restart); `None` for ambient, liquid and border pores.
    #[inline]
    pub(crate) fn factor_index(&self, p: usize) -> Option<usize> {
        let r = self.row_of[p];
        if r == NO_ROW || !self.gas[p] {
            return None;
        }
        match self.border.of_row.get(r as usize) {
            Some(&c) if c != NO_ROW => Some(c as usize),
            _ => None,
        }
    }

    /// Index into the [`VapourSystem::border_columns`] of factor row `c` (a
    /// [`VapourSystem::factor_index`]) when it is a front row (next to liquid at the last
    /// restart; the only rows W is kept on).
    #[inline]
    pub(crate) fn front_index(&self, c: usize) -> Option<usize> {
        match self.border.front_of.get(c) {
            Some(&f) if f != NO_ROW => Some(f as usize),
            _ => None,
        }
    }

    /// z = F^-1 b0 on the factor rows (the field at the last restart).
    pub(crate) fn z(&self) -> &[f64] {
        &self.border.z
    }

    /// Columns of W = F^-1 C, one per border pore, on the front rows
    /// ([`VapourSystem::front_index`]).
    pub(crate) fn border_columns(&self) -> &[Vec<f64>] {
        &self.border.w
    }

    /// psi on the border pores (x_K), in border order.
    pub(crate) fn border_solution(&self) -> &[f64] {
        &self.border.u
    }

    /// Pores that emptied since the last restart (the border), in order.
    pub(crate) fn border_pores(&self) -> &[u32] {
        &self.border.pores
    }

    fn factorize(&mut self) -> Result<(), DiffusionError> {
        let n = self.rhs.len();
        let pattern =
            SymbolicSparseColMatRef::new_checked(n, n, &self.col_ptr, None, &self.row_idx);
        let mat = SparseColMatRef::new(pattern, &self.values);
        self.symbolic
            .factorize_numeric_llt(
                &mut self.factor,
                mat,
                Side::Lower,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut self.factor_stack),
                Default::default(),
            )
            .map_err(|e| DiffusionError::Factorization(format!("{e:?}")))?;
        self.has_factor = true;
        self.stats.factorizations += 1;
        Ok(())
    }

    fn direct_solve(&mut self) -> Result<(), DiffusionError> {
        self.factorize()?;
        self.x.copy_from_slice(&self.rhs);
        self.stats.factor_solves += 1;
        llt_solve(
            &self.symbolic,
            &self.factor,
            &mut self.x,
            &mut self.solve_stack,
        );
        Ok(())
    }

    /// Solves the current system; the solution is read with [`VapourSystem::psi`].
    pub(crate) fn solve(&mut self) -> Result<(), DiffusionError> {
        self.stats.solves += 1;
        if self.rhs.is_empty() {
            return Ok(());
        }
        match self.options.kind {
            LinearSolver::Direct => self.direct_solve(),
            LinearSolver::Bordered => self.bordered_solve(),
        }
    }
}

impl VapourSystem {
    /// Factorises the current system restricted to the gas rows (liquid rows are identity and
    /// decoupled, so they are left out: early in drying the gas region is little more than the
    /// boundary layer), stores z = F^-1 b and empties the border.
    fn restart_border(&mut self) -> Result<(), DiffusionError> {
        self.generation += 1;
        let b = &mut self.border;
        for &r in &b.rows {
            b.index[r] = NO_ROW;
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
        b.of_row.resize(self.rhs.len(), NO_ROW);
        b.gas_rows.clear();
        for (p, &r) in self.row_of.iter().enumerate() {
            if r != NO_ROW && self.gas[p] {
                b.gas_rows.push(r as usize);
            }
        }
        b.gas_rows.sort_unstable();
        for (i, &r) in b.gas_rows.iter().enumerate() {
            b.of_row[r] = i as u32;
        }
        let nc = b.gas_rows.len();
        b.front_of.clear();
        b.front_rows.clear();
        for (i, &r) in b.gas_rows.iter().enumerate() {
            let next_to_liquid = self.row_idx[self.col_ptr[r]..self.col_ptr[r + 1]]
                .iter()
                .any(|&q| b.of_row[q] == NO_ROW);
            if next_to_liquid {
                b.front_of.push(b.front_rows.len() as u32);
                b.front_rows.push(i);
            } else {
                b.front_of.push(NO_ROW);
            }
        }
        b.col_ptr.clear();
        b.row_idx.clear();
        b.values.clear();
        b.col_ptr.push(0);
        for &r in &b.gas_rows {
            for slot in self.col_ptr[r]..self.col_ptr[r + 1] {
                let q = b.of_row[self.row_idx[slot]];
                if q != NO_ROW {
                    b.row_idx.push(q as usize);
                    b.values.push(self.values[slot]);
                }
            }
            b.col_ptr.push(b.row_idx.len());
        }
        self.x.fill(0.0);
        b.z.clear();
        if nc == 0 {
            b.symbolic = None;
            self.has_factor = true;
            return Ok(());
        }
        // The border columns are sweeps over this factor along the front rows' paths to the
        // root: keep the ordering, AMD or nested dissection, whose paths hold fewer entries
        // (AMD wins on the irregular gas regions of mid-drying, nested dissection late in
        // drying, when the gas region is the whole 3D body; docs/drying.md). Supernodal even
        // when small, so the border columns always take the sparse solve.
        let storage = SupernodalThreshold::FORCE_SUPERNODAL;
        let amd = symbolic_cholesky_with(nc, &b.col_ptr, &b.row_idx, None, storage)?;
        let amd_solver = SparseRhsSolver::new(&amd, b.front_rows.clone());
        let (symbolic, solver) = if nc >= DISSECTION_MIN_ROWS {
            let positions: Vec<[f64; 3]> =
                b.gas_rows.iter().map(|&r| self.row_positions[r]).collect();
            let order = nested_dissection(&positions, &b.col_ptr, &b.row_idx);
            let dissected =
                symbolic_cholesky_with(nc, &b.col_ptr, &b.row_idx, Some(&order), storage)?;
            let dissected_solver = SparseRhsSolver::new(&dissected, b.front_rows.clone());
            let cost = |solver: &Option<SparseRhsSolver>, symbolic| {
                solver.as_ref().map(|s| s.backward_entries(symbolic))
            };
            match (cost(&amd_solver, &amd), cost(&dissected_solver, &dissected)) {
                (Some(a), Some(d)) if d < a => {
                    self.stats.dissection_orderings += 1;
                    (dissected, dissected_solver)
                }
                _ => (amd, amd_solver),
            }
        } else {
            (amd, amd_solver)
        };
        let pattern = SymbolicSparseColMatRef::new_checked(nc, nc, &b.col_ptr, None, &b.row_idx);
        b.factor.clear();
        b.factor.resize(symbolic.len_val(), 0.0);
        let mut stack = MemBuffer::new(
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        );
        symbolic
            .factorize_numeric_llt(
                &mut b.factor,
                SparseColMatRef::new(pattern, &b.values),
                Side::Lower,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut stack),
                Default::default(),
            )
            .map_err(|e| DiffusionError::Factorization(format!("{e:?}")))?;
        b.solve_stack = Some(MemBuffer::new(
            symbolic.solve_in_place_scratch::<f64>(1, Par::Seq),
        ));
        self.stats.factorizations += 1;
        self.stats.factor_nnz = symbolic.len_val();
        b.column_solver = solver;
        b.symbolic = Some(symbolic);
        self.has_factor = true;
        b.z = b.gas_rows.iter().map(|&r| self.rhs[r]).collect();
        let mut z = std::mem::take(&mut b.z);
        self.compact_solve(&mut z);
        for (&r, &v) in self.border.gas_rows.iter().zip(&z) {
            self.x[r] = v;
        }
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

    /// Bordered solver: `pores` are the pores expected to empty next, most likely first. When
    /// the first has no W column yet, solves the columns of the first [`MAX_BATCH`] of them
    /// that have none in one sweep over the factor (bit-identical to solving each alone when
    /// it empties). Does nothing for the other solvers or when the next solve restarts.
    pub(crate) fn prefetch_columns(&mut self, pores: &[u32], adj: &Adjacency, g: &[f64]) {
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
            if self.row_of[pu] == NO_ROW || self.gas[pu] || cached(&self.border, p) {
                continue;
            }
            // c = A_R,p as set_gas will make it: -g to every neighbour that is a factor row,
            // in adjacency order (repeated throats add up in the same order).
            let mut c: Vec<(usize, f64)> = Vec::new();
            for &(t, q) in adj.neighbours(pu) {
                let rq = self.row_of[q as usize];
                if rq == NO_ROW {
                    continue;
                }
                let qc = self.border.of_row[rq as usize];
                if qc != NO_ROW && g[t as usize] != 0.0 {
                    c.push((qc as usize, -g[t as usize]));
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

    /// False when [`VapourSystem::prefetch_columns`] with `winner` (the pore emptying now) first
    /// would do nothing whatever the other pores: not the bordered solver, no factor, the next
    /// solve restarts, or the column of `winner` is already solved. Lets the caller skip
    /// building its list of likely pores on most steps.
    pub(crate) fn may_prefetch_for(&self, winner: u32) -> bool {
        self.is_bordered()
            && self.has_factor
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
        m > self.options.border_size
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
            for slot in self.col_ptr[r]..self.col_ptr[r + 1] {
                let q = self.row_idx[slot];
                let v = self.values[slot];
                let j = self.border.index[q];
                if j != NO_ROW {
                    akk[j as usize] += v;
                } else {
                    let qc = self.border.of_row[q];
                    if qc != NO_ROW && v != 0.0 {
                        c.push((qc as usize, v));
                    }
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
            let cf: Vec<(usize, f64)> = c
                .iter()
                .map(|&(q, v)| (self.border.front_of[q] as usize, v))
                .collect();
            debug_assert!(cf.iter().all(|&(f, _)| f != NO_ROW as usize));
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
            let yi = self.rhs[r] - cz;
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

/// v = F^-1 v for the numeric Cholesky factor `factor` of `symbolic` (one right-hand side;
/// `stack` sized by `solve_in_place_scratch(1, ..)`).
fn llt_solve(
    symbolic: &SymbolicCholesky<usize>,
    factor: &[f64],
    v: &mut [f64],
    stack: &mut MemBuffer,
) {
    let n = v.len();
    LltRef::new(symbolic, factor).solve_in_place_with_conj(
        Conj::No,
        MatMut::from_column_major_slice_mut(v, n, 1),
        Par::Seq,
        MemStack::new(stack),
    );
}

/// Symbolic Cholesky (AMD ordering, lower triangle) of the n x n pattern given column-wise:
/// the one analysis both the gas-pore system and the bordered system reuse.
fn symbolic_cholesky(
    n: usize,
    col_ptr: &[usize],
    row_idx: &[usize],
) -> Result<SymbolicCholesky<usize>, DiffusionError> {
    symbolic_cholesky_with(n, col_ptr, row_idx, None, SupernodalThreshold::AUTO)
}

/// [`symbolic_cholesky`] with a given elimination order (`order[k]` = row eliminated k-th;
/// `None` for AMD) and the choice between simplicial and supernodal storage.
pub(super) fn symbolic_cholesky_with(
    n: usize,
    col_ptr: &[usize],
    row_idx: &[usize],
    order: Option<&[usize]>,
    storage: SupernodalThreshold,
) -> Result<SymbolicCholesky<usize>, DiffusionError> {
    let pattern = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
    let mut inverse = Vec::new();
    let ordering = match order {
        Some(order) => {
            inverse.resize(n, 0);
            for (k, &r) in order.iter().enumerate() {
                inverse[r] = k;
            }
            SymmetricOrdering::Custom(PermRef::new_checked(order, &inverse, n))
        }
        None => SymmetricOrdering::Amd,
    };
    factorize_symbolic_cholesky(
        pattern,
        Side::Lower,
        ordering,
        CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: storage,
            ..Default::default()
        },
    )
    .map_err(|e| DiffusionError::Factorization(format!("{e:?}")))
}
