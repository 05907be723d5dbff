//! Vapour diffusion in the gas pores, linear in psi = phi - phi* with phi = ln(p - p_v), and the
//! two ways of solving it step after step, behind one trait: [`VapourSolver`].
//!
//! The system ([`VapourSystem`]) has one row per non-ambient pore, fixed for the whole run so the
//! sparsity pattern (and a symbolic Cholesky factorisation with its fill-reducing ordering) is
//! computed once:
//! - a gas pore i has A_ii = sum_j g_ij over all its throats, A_ij = -g_ij for each gas
//!   non-ambient neighbour j, and b_i = sum over ambient neighbours of g_ij psi_inf;
//! - a liquid pore (full or partial, Dirichlet psi = 0) has an identity row and b_i = 0.
//!
//! When a pore empties its row and column change (a rank-2 update). The strategies
//! (`[drying] linear_solver`), one file each:
//! - `direct.rs`, [`LinearSolver::Direct`]: numeric refactorisation and a full solve every step.
//!   Simple and exact: the oracle the tests hold the fast path to.
//! - `bordered/`, [`LinearSolver::Bordered`] (default, production): keeps the factor of an
//!   earlier matrix, borders it with the pores emptied since (Schur complement), solves only the
//!   few rows the cluster rates read and keeps those rates up to date incrementally; bit for bit
//!   the same results whatever its restart points and column batches.
//! - `approximate/` (`[drying] mode = "approximate"`, not an exact strategy): corrects the field
//!   on a neighbourhood of each emptied pore, reports only the cluster rates that moved by more than
//!   the tolerance, and refreshes the whole field exactly when the residual it left behind grows
//!   too large (multigrid-preconditioned conjugate gradients). It never builds
//!   [`VapourSystem`].
//!
//! Free of I/O and logging.

mod approximate;
#[cfg(test)]
pub(crate) use approximate::REUSE_SHARE;
mod bordered;
mod direct;

use super::clusters::{ClusterId, Clusters};
use super::ids::dense_id;
use super::network::Adjacency;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{LltError, LltRegularization};
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{FaerError, SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use run_config::{DryingConfig, DryingMode, LinearSolver};
use std::sync::Arc;

#[cfg(test)]
pub(super) use bordered::MAX_BATCH;

dense_id!(
    /// A row of the vapour system: a non-ambient pore.
    Row
);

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
    /// Approximate mode: pores of the neighbourhoods solved around the emptied pores, summed.
    pub relaxations: u64,
    /// Approximate mode: conjugate-gradient iterations of those neighbourhood solves.
    pub local_iterations: u64,
    /// Approximate mode: solves on balls of gas pores around an emptied pore, larger than its
    /// neighbourhood, that spared a refresh or preceded one.
    pub ball_solves: u64,
    /// Approximate mode: conjugate-gradient iterations of those ball solves.
    pub ball_iterations: u64,
    /// Approximate mode: exact refreshes of the whole field (conjugate gradients).
    pub refreshes: u64,
    /// Approximate mode: conjugate-gradient iterations of all refreshes.
    pub refresh_iterations: u64,
    /// Approximate mode: multigrid hierarchies built for refreshes (the others reused the last
    /// one).
    pub hierarchy_builds: u64,
    /// Approximate mode: cluster rates handed to the dryer (a rate that moved by more than the
    /// tolerance, or a cluster whose menisci changed).
    pub rate_updates: u64,
    /// Size of the system (non-ambient pores).
    pub rows: usize,
    /// Stored entries of the (last) Cholesky factor.
    pub factor_nnz: usize,
}

/// Settings of the solver: the `[drying]` solver keys and the rules the config does not expose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct SolverOptions {
    /// The strategy (`linear_solver`).
    pub(crate) kind: LinearSolver,
    /// Bordered: most pores on the border before a restart (`border_size`).
    pub(crate) border_size: usize,
    /// Bordered: gas regions of at least this many rows get the nested-dissection order as a
    /// second candidate at a restart (production: 20 000, see `bordered`).
    pub(crate) dissection_min_rows: usize,
    /// `Some(tolerance)`: the approximate strategy instead of `kind` (`[drying] mode`).
    pub(crate) approximate: Option<f64>,
    /// Approximate: the balls solved before a refresh (production: `Balls::PRODUCTION`; tests
    /// make them small).
    pub(crate) balls: approximate::Balls,
    /// Approximate: a refresh reuses the last hierarchy while the gas rows added since it was
    /// built are at most this share of its rows (production: `approximate::REUSE_SHARE`; 0
    /// rebuilds it at nearly every refresh, as before session 7).
    pub(crate) hierarchy_reuse: f64,
}

impl SolverOptions {
    /// The options production runs with for `cfg`.
    pub(crate) fn from_config(cfg: &DryingConfig) -> Self {
        Self {
            kind: cfg.linear_solver,
            border_size: cfg.border_size,
            dissection_min_rows: bordered::DISSECTION_MIN_ROWS,
            approximate: (cfg.mode == DryingMode::Approximate).then_some(cfg.tolerance),
            balls: approximate::Balls::PRODUCTION,
            hierarchy_reuse: approximate::REUSE_SHARE,
        }
    }
}

/// Why the diffusion system could not be solved.
#[derive(Debug, Clone, thiserror::Error)]
pub enum DiffusionError {
    /// The symbolic analysis (ordering and factor structure) failed: out of memory or an index
    /// overflow.
    #[error("vapour diffusion: symbolic Cholesky analysis of {rows} rows failed")]
    Analysis {
        /// Rows of the system analysed.
        rows: usize,
        /// faer's error.
        #[source]
        source: FaerError,
    },
    /// The numeric Cholesky factorisation failed (a non-positive pivot: the system is not
    /// positive definite, which a valid network rules out).
    #[error("vapour diffusion: Cholesky factorisation of {rows} rows failed")]
    Factorization {
        /// Rows of the system factorised.
        rows: usize,
        /// faer's error.
        #[source]
        source: LltError,
    },
}

/// What the vapour solvers read of the network, fixed for a run.
pub(crate) struct VapourNetwork {
    /// Pore -> (throat, neighbour) lists (shared with the [`VapourPattern`]).
    pub(crate) adjacency: Arc<Adjacency>,
    /// Vapour conductance g of each throat, kg/s per unit psi.
    pub(crate) conductance: Vec<f64>,
    /// The two pores of each throat.
    pub(crate) throats: Vec<[u32; 2]>,
    /// Ambient (Dirichlet psi_inf) flag of each pore.
    pub(crate) ambient: Vec<bool>,
    /// psi at the ambient pores.
    pub(crate) psi_ambient: f64,
}

/// A strategy that solves the vapour system after each emptied pore and gives the cluster
/// evaporation rates. The dryer talks to this trait only.
///
/// Call order per step: the optional [`VapourSolver::prefetch`], then
/// [`VapourSolver::pore_emptying`] and [`VapourSolver::part_moved`] around the relabel,
/// [`VapourSolver::set_gas`], [`VapourSolver::solve`], then [`VapourSolver::cluster_rates`]
/// (exact mode: every rate) or [`VapourSolver::rate_updates`] (approximate mode: the rates
/// that moved).
pub(crate) trait VapourSolver {
    /// Non-ambient pore `pore`, liquid so far, is gas from now on (its row enters the system).
    fn set_gas(&mut self, pore: usize, net: &VapourNetwork);

    /// Solves the current system.
    fn solve(&mut self, net: &VapourNetwork) -> Result<(), DiffusionError>;

    /// psi of `pore` in the last solution: psi_inf at ambient pores, 0 at liquid ones (and at a
    /// pore that was liquid at the last solve).
    fn psi(&self, pore: usize) -> f64;

    /// E_c of every live cluster into `rates`, indexed by cluster id, from the last solution.
    fn cluster_rates(&mut self, clusters: &Clusters, net: &VapourNetwork, rates: &mut Vec<f64>);

    /// The live clusters whose rate the dryer has to take after the last solve, with that rate,
    /// into `updates` (cleared first): every live cluster for an exact strategy; for the
    /// approximate one the clusters whose menisci changed and those whose rate moved by more
    /// than its tolerance since the dryer last took it.
    fn rate_updates(
        &mut self,
        clusters: &Clusters,
        net: &VapourNetwork,
        updates: &mut Vec<(ClusterId, f64)>,
    ) {
        let mut rates = Vec::new();
        self.cluster_rates(clusters, net, &mut rates);
        updates.clear();
        updates.extend(clusters.ids().map(|c| (c, rates[c.index()])));
    }

    /// Pore `pore` of cluster `cluster` is about to empty (called before the relabel).
    fn pore_emptying(
        &mut self,
        _clusters: &Clusters,
        _net: &VapourNetwork,
        _pore: usize,
        _cluster: ClusterId,
    ) {
    }

    /// After a split: the pores `part`, now labelled `to`, left cluster `from`.
    fn part_moved(
        &mut self,
        _clusters: &Clusters,
        _net: &VapourNetwork,
        _part: &[usize],
        _from: ClusterId,
        _to: ClusterId,
    ) {
    }

    /// Most pores [`VapourSolver::prefetch`] takes; 0 when it takes none.
    fn lookahead(&self) -> usize {
        0
    }

    /// False when [`VapourSolver::prefetch`] with `winner` (the pore emptying now) first would
    /// do nothing, whatever the other pores: lets the dryer skip building its list.
    fn may_prefetch_for(&self, _winner: u32) -> bool {
        false
    }

    /// `likely` are the pores expected to empty next, the one emptying now first: the solver may
    /// prepare their work ahead. Never changes a result, only when work is done.
    fn prefetch(&mut self, _likely: &[u32], _net: &VapourNetwork) {}

    /// Counters.
    fn stats(&self) -> SolverStats;
}

/// What the vapour solvers need of a network that depends only on its topology (which pores
/// each throat joins, which pores are ambient): the adjacency, the pattern of the vapour
/// system with every pore liquid, and, for dryers carried over to an updated network (two-way
/// coupling), an elimination order of all its rows. A pure function of the topology, so a
/// dryer built with a kept pattern is bit for bit the dryer built with a new one
/// (`drying::transfer`): reusing it is only a saving.
pub(crate) struct VapourPattern {
    /// Pore -> (throat, neighbour) lists.
    pub(crate) adjacency: Arc<Adjacency>,
    /// The two pores of each throat.
    throats: Vec<[u32; 2]>,
    /// Ambient flag of each pore.
    ambient: Vec<bool>,
    /// The system with every pore liquid (identity rows): the solvers start from a copy.
    system: VapourSystem,
    /// `Some`: the AMD order of the whole system's pattern (`order[k]` = row eliminated k-th),
    /// which the bordered solver restricts to the gas rows at its restarts instead of ordering
    /// every gas region anew. `None`: AMD of each restart's gas rows (a dryer started by
    /// [`crate::drying::Dryer::new`], so one-way runs).
    order: Option<std::sync::Arc<[usize]>>,
}

impl VapourPattern {
    /// The pattern of a network with these throats (ends in range) and ambient flags, with the
    /// order of its whole system when `ordered`.
    pub(crate) fn new(
        throats: Vec<[u32; 2]>,
        ambient: Vec<bool>,
        adjacency: Adjacency,
        psi_ambient: f64,
        ordered: bool,
    ) -> Result<Self, DiffusionError> {
        let system = VapourSystem::new(&adjacency, &throats, &ambient, psi_ambient);
        let order = if ordered && system.rows() > 0 {
            let symbolic = symbolic_cholesky_with(
                system.rows(),
                &system.shape.col_ptr,
                &system.shape.row_idx,
                None,
                SupernodalThreshold::AUTO,
            )?;
            Some(match symbolic.perm() {
                Some(perm) => perm.arrays().0.into(),
                None => (0..system.rows()).collect(),
            })
        } else {
            None
        };
        Ok(Self {
            adjacency: Arc::new(adjacency),
            throats,
            ambient,
            system,
            order,
        })
    }

    /// True when this is the pattern of a network with these throats and ambient flags,
    /// psi_inf and ordering choice: then it equals what [`VapourPattern::new`] would build.
    pub(crate) fn fits(
        &self,
        throats: &[[u32; 2]],
        ambient: &[bool],
        psi_ambient: f64,
        ordered: bool,
    ) -> bool {
        self.order.is_some() == (ordered && self.system.rows() > 0)
            && self.system.psi_ambient.to_bits() == psi_ambient.to_bits()
            && self.throats == throats
            && self.ambient == ambient
    }

    /// The two pores of each throat.
    pub(crate) fn throats(&self) -> &[[u32; 2]] {
        &self.throats
    }

    /// Ambient flag of each pore.
    pub(crate) fn ambient(&self) -> &[bool] {
        &self.ambient
    }
}

/// The strategy `options.kind` for `net` (of topology `pattern`), every pore liquid (identity
/// rows).
pub(crate) fn new_solver(
    net: &VapourNetwork,
    pattern: &VapourPattern,
    positions: &[[f64; 3]],
    options: SolverOptions,
) -> Result<Box<dyn VapourSolver>, DiffusionError> {
    if let Some(tolerance) = options.approximate {
        return Ok(Box::new(approximate::Approximate::new(
            net,
            tolerance,
            options.balls,
            options.hierarchy_reuse,
        )));
    }
    let system = pattern.system.clone();
    Ok(match options.kind {
        LinearSolver::Direct => Box::new(direct::Direct::new(system)?),
        LinearSolver::Bordered => Box::new(bordered::Bordered::new(
            system,
            positions,
            options,
            pattern.order.clone(),
        )),
    })
}

/// E_c of every live cluster by one pass over all throats, with psi read from `psi`: the plain
/// definition (sum over throats from a liquid pore of c to a gas pore j of g psi_j).
pub(crate) fn rates_by_throat_pass(
    psi: impl Fn(usize) -> f64,
    clusters: &Clusters,
    net: &VapourNetwork,
    rates: &mut Vec<f64>,
) {
    rates.clear();
    rates.resize(clusters.capacity(), 0.0);
    let g = &net.conductance;
    for (t, &[a, b]) in net.throats.iter().enumerate() {
        match (clusters.label(a as usize), clusters.label(b as usize)) {
            (Some(c), None) => rates[c.index()] += g[t] * psi(b as usize),
            (None, Some(c)) => rates[c.index()] += g[t] * psi(a as usize),
            _ => {}
        }
    }
}

/// The matrix and right-hand side of the vapour system, updated as pores empty.
#[derive(Clone)]
pub(crate) struct VapourSystem {
    /// The pattern (shared by the systems of one [`VapourPattern`]).
    shape: Arc<SystemShape>,
    gas: Vec<bool>,
    /// Values in the pattern's full symmetric storage.
    values: Vec<f64>,
    rhs: Vec<f64>,
    psi_ambient: f64,
}

/// The pattern of a [`VapourSystem`]: a pure function of the topology.
pub(crate) struct SystemShape {
    /// Row of each pore; `None` for ambient pores (Dirichlet psi_inf, not unknowns).
    row_of: Vec<Option<Row>>,
    /// Full symmetric storage, sorted columns.
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Slot of each row's diagonal entry.
    diag: Vec<usize>,
    /// Per throat: slots of (a, b) and (b, a); `None` when an end is ambient.
    throat_slots: Vec<Option<[usize; 2]>>,
}

impl VapourSystem {
    /// The pattern for all non-ambient pores, every pore liquid (identity rows).
    fn new(adj: &Adjacency, throats: &[[u32; 2]], ambient: &[bool], psi_ambient: f64) -> Self {
        let n_pores = ambient.len();
        let mut row_of = vec![None; n_pores];
        let mut n = 0usize;
        for (row, &ambient) in row_of.iter_mut().zip(ambient) {
            if !ambient {
                *row = Some(Row::new(n));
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
        for (p, r) in row_of.iter().enumerate() {
            let Some(r) = r.map(Row::index) else {
                continue;
            };
            col.clear();
            col.push(r);
            col.extend(
                adj.neighbours(p)
                    .iter()
                    .filter_map(|&(_, q)| row_of[q as usize].map(Row::index)),
            );
            col.sort_unstable();
            col.dedup();
            let start = row_idx.len();
            for (k, &i) in col.iter().enumerate() {
                if i == r {
                    diag[r] = start + k;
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
            .map(|&[a, b]| match (row_of[a as usize], row_of[b as usize]) {
                (Some(ra), Some(rb)) => Some([
                    slot(&col_ptr, &row_idx, rb.index(), ra.index()),
                    slot(&col_ptr, &row_idx, ra.index(), rb.index()),
                ]),
                _ => None,
            })
            .collect();
        let mut values = vec![0.0; row_idx.len()];
        for &d in &diag {
            values[d] = 1.0;
        }
        Self {
            shape: Arc::new(SystemShape {
                row_of,
                col_ptr,
                row_idx,
                diag,
                throat_slots,
            }),
            gas: vec![false; n_pores],
            values,
            rhs: vec![0.0; n],
            psi_ambient,
        }
    }

    /// Number of rows (non-ambient pores).
    fn rows(&self) -> usize {
        self.rhs.len()
    }

    /// Makes non-ambient pore `k` a gas pore (unknown psi); returns its row.
    fn set_gas(&mut self, k: usize, net: &VapourNetwork) -> usize {
        debug_assert!(!self.gas[k]);
        let shape = Arc::clone(&self.shape);
        let r = shape.row_of[k].expect("an ambient pore has no row").index();
        let g = &net.conductance;
        let mut diag = 0.0;
        let mut rhs = 0.0;
        for &(t, q) in net.adjacency.neighbours(k) {
            let gt = g[t as usize];
            diag += gt;
            // k has a row, so the throat has slots exactly when q has one too.
            match shape.throat_slots[t as usize] {
                None => rhs += gt * self.psi_ambient,
                Some([s1, s2]) if self.gas[q as usize] => {
                    self.values[s1] -= gt;
                    self.values[s2] -= gt;
                }
                Some(_) => {}
            }
        }
        self.values[shape.diag[r]] = diag;
        self.rhs[r] = rhs;
        self.gas[k] = true;
        r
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

/// Numeric Cholesky factorisation of the n x n matrix (`col_ptr`, `row_idx`, `values`: full
/// symmetric storage, lower triangle read) into `factor`, with the analysis `symbolic`.
fn factorize_llt(
    symbolic: &SymbolicCholesky<usize>,
    (col_ptr, row_idx, values): (&[usize], &[usize], &[f64]),
    factor: &mut [f64],
    stack: &mut MemBuffer,
) -> Result<(), DiffusionError> {
    let n = col_ptr.len() - 1;
    let pattern = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
    symbolic
        .factorize_numeric_llt(
            factor,
            SparseColMatRef::new(pattern, values),
            Side::Lower,
            LltRegularization::default(),
            Par::Seq,
            MemStack::new(stack),
            Default::default(),
        )
        .map_err(|source| DiffusionError::Factorization { rows: n, source })?;
    Ok(())
}

/// Symbolic Cholesky (lower triangle) of the n x n pattern given column-wise, with a given
/// elimination order (`order[k]` = row eliminated k-th; `None` for AMD) and the choice between
/// simplicial and supernodal storage.
fn symbolic_cholesky_with(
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
    .map_err(|source| DiffusionError::Analysis { rows: n, source })
}
