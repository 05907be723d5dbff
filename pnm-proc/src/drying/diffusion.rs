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
//! - `Pcg`: conjugate gradients warm-started from the previous solution, preconditioned by the
//!   last numeric factor (which differs from the current matrix by a low-rank term, so few
//!   iterations are needed); the factor is refreshed when a solve needs many iterations.
//!
//! Free of I/O and logging.

use super::network::Adjacency;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, LltRef, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use protocol::config::LinearSolver;

/// Marks an ambient pore (not a row of the system).
const NO_ROW: u32 = u32::MAX;

/// Counters of the linear solver, for benchmarks and reports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SolverStats {
    /// Solves done.
    pub solves: u64,
    /// Numeric Cholesky factorisations done.
    pub factorizations: u64,
    /// Conjugate-gradient iterations done (all solves).
    pub pcg_iterations: u64,
    /// PCG solves that hit the iteration cap and fell back to a direct solve.
    pub pcg_fallbacks: u64,
}

/// Settings of the solver.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SolverOptions {
    pub(crate) kind: LinearSolver,
    pub(crate) tolerance: f64,
    pub(crate) refactor_iterations: usize,
    pub(crate) max_iterations: usize,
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
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    ap: Vec<f64>,
    options: SolverOptions,
    stats: SolverStats,
}

impl VapourSystem {
    /// Builds the pattern for all non-ambient pores, every pore liquid (identity rows).
    /// `ambient[p]` marks Dirichlet psi_inf pores; `g[t]` is the conductance of throat t.
    pub(crate) fn new(
        adj: &Adjacency,
        throats: &[[u32; 2]],
        ambient: &[bool],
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
        let pattern = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let symbolic = factorize_symbolic_cholesky(
            pattern,
            Side::Lower,
            SymmetricOrdering::Amd,
            Default::default(),
        )
        .map_err(|e| DiffusionError::Factorization(format!("{e:?}")))?;
        let factor = vec![0.0; symbolic.len_val()];
        let factor_stack = MemBuffer::new(
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        );
        let solve_stack = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        Ok(Self {
            row_of,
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
            r: vec![0.0; n],
            z: vec![0.0; n],
            p: vec![0.0; n],
            ap: vec![0.0; n],
            options,
            stats: SolverStats::default(),
        })
    }

    /// Makes non-ambient pore `k` a gas pore (unknown psi). `g[t]` are throat conductances.
    pub(crate) fn set_gas(&mut self, k: usize, adj: &Adjacency, g: &[f64]) {
        let r = self.row_of[k];
        debug_assert!(r != NO_ROW && !self.gas[k]);
        let r = r as usize;
        let mut diag = 0.0;
        let mut rhs = 0.0;
        let mut guess = 0.0;
        for &(t, q) in adj.neighbours(k) {
            let gt = g[t as usize];
            diag += gt;
            let rq = self.row_of[q as usize];
            if rq == NO_ROW {
                rhs += gt * self.psi_ambient;
                guess += gt * self.psi_ambient;
            } else if self.gas[q as usize] {
                let [s1, s2] = self.throat_slots[t as usize];
                self.values[s1] -= gt;
                self.values[s2] -= gt;
                guess += gt * self.x[rq as usize];
            }
        }
        self.values[self.diag[r]] = diag;
        self.rhs[r] = rhs;
        // Warm start of the new unknown: the conductance-weighted mean of its neighbours.
        self.x[r] = if diag > 0.0 { guess / diag } else { 0.0 };
        self.gas[k] = true;
    }

    /// psi of pore `p` in the last solution (ambient pores psi_inf, liquid pores 0).
    #[inline]
    pub(crate) fn psi(&self, p: usize) -> f64 {
        let r = self.row_of[p];
        if r == NO_ROW {
            self.psi_ambient
        } else if self.gas[p] {
            self.x[r as usize]
        } else {
            0.0
        }
    }

    /// Solver counters.
    pub(crate) fn stats(&self) -> SolverStats {
        self.stats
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

    /// Applies the inverse of the stored factor to `v` in place.
    fn apply_factor(&mut self, which: Buf) {
        let v = match which {
            Buf::X => &mut self.x,
            Buf::Z => &mut self.z,
        };
        let n = v.len();
        let rhs = MatMut::from_column_major_slice_mut(v.as_mut_slice(), n, 1);
        LltRef::new(&self.symbolic, &self.factor).solve_in_place_with_conj(
            Conj::No,
            rhs,
            Par::Seq,
            MemStack::new(&mut self.solve_stack),
        );
    }

    fn direct_solve(&mut self) -> Result<(), DiffusionError> {
        self.factorize()?;
        self.x.copy_from_slice(&self.rhs);
        self.apply_factor(Buf::X);
        Ok(())
    }

    /// y = A v (full symmetric storage).
    fn mul(col_ptr: &[usize], row_idx: &[usize], values: &[f64], v: &[f64], y: &mut [f64]) {
        y.fill(0.0);
        for c in 0..v.len() {
            let vc = v[c];
            for s in col_ptr[c]..col_ptr[c + 1] {
                y[row_idx[s]] += values[s] * vc;
            }
        }
    }

    /// Solves the current system; the solution is read with [`VapourSystem::psi`].
    pub(crate) fn solve(&mut self) -> Result<(), DiffusionError> {
        self.stats.solves += 1;
        if self.rhs.is_empty() {
            return Ok(());
        }
        if self.options.kind == LinearSolver::Direct || !self.has_factor {
            return self.direct_solve();
        }
        let bnorm = dot(&self.rhs, &self.rhs).sqrt();
        if bnorm == 0.0 {
            self.x.fill(0.0);
            return Ok(());
        }
        let target = self.options.tolerance * bnorm;
        Self::mul(
            &self.col_ptr,
            &self.row_idx,
            &self.values,
            &self.x,
            &mut self.r,
        );
        for (r, b) in self.r.iter_mut().zip(&self.rhs) {
            *r = b - *r;
        }
        if dot(&self.r, &self.r).sqrt() <= target {
            return Ok(());
        }
        self.z.copy_from_slice(&self.r);
        self.apply_factor(Buf::Z);
        self.p.copy_from_slice(&self.z);
        let mut rz = dot(&self.r, &self.z);
        let mut iterations = 0usize;
        let converged = loop {
            iterations += 1;
            Self::mul(
                &self.col_ptr,
                &self.row_idx,
                &self.values,
                &self.p,
                &mut self.ap,
            );
            let pap = dot(&self.p, &self.ap);
            if pap.is_nan() || pap <= 0.0 {
                break false;
            }
            let alpha = rz / pap;
            for i in 0..self.x.len() {
                self.x[i] += alpha * self.p[i];
                self.r[i] -= alpha * self.ap[i];
            }
            if dot(&self.r, &self.r).sqrt() <= target {
                break true;
            }
            if iterations >= self.options.max_iterations {
                break false;
            }
            self.z.copy_from_slice(&self.r);
            self.apply_factor(Buf::Z);
            let rz_new = dot(&self.r, &self.z);
            let beta = rz_new / rz;
            rz = rz_new;
            for i in 0..self.p.len() {
                self.p[i] = self.z[i] + beta * self.p[i];
            }
        };
        self.stats.pcg_iterations += iterations as u64;
        if !converged {
            self.stats.pcg_fallbacks += 1;
            return self.direct_solve();
        }
        if iterations >= self.options.refactor_iterations {
            // The preconditioner has drifted: refresh it for the next steps.
            self.factorize()?;
        }
        Ok(())
    }
}

#[derive(Clone, Copy)]
enum Buf {
    X,
    Z,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
