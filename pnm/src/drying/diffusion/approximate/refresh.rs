//! The exact refresh of the approximate strategy: the correction e of A e = r on every gas pore
//! by conjugate gradients preconditioned by one aggregation-multigrid V-cycle (`multigrid`),
//! on one compact copy of the gas rows' throats per refresh (no factor: at 1e6 pores a Cholesky
//! factor of the gas region would take gigabytes; the hierarchy is about 1.3 copies of the
//! rows).
//!
//! The hierarchy is kept from one refresh to the next (`GasSystem::extended`): pores only turn
//! gas, so the rows it was built on keep their entries among themselves; the rows added since
//! (a thin layer along the front) are relaxed by their diagonal before and after the V-cycle on
//! the old rows, which sees what the first relaxation left (a symmetric multiplicative Schwarz
//! step, new / old / new: symmetric positive definite, so conjugate gradients solve to the same
//! stopping rule; the diagonal alone beside the V-cycle doubled the iterations on Mono 1000). It
//! is rebuilt once the added rows exceed `REUSE_SHARE` of its rows. The preconditioner changes
//! the iterations, never what the solve must reach.

use super::multigrid::{Hierarchy, Matrix};
use crate::drying::diffusion::VapourNetwork;

/// Conjugate-gradient iterations allowed per refresh: this many, or one per gas row if there
/// are more (in exact arithmetic CG ends within one iteration per row).
const MIN_ITERATION_CAP: usize = 1000;

/// Production: the hierarchy is rebuilt at a refresh once the gas rows added since it was built
/// exceed this share of the rows it was built on (before: rebuilt at every refresh, 12-16 % of
/// the time on mono10000). A drying whose gas region grows from g0 to g1 rows then builds at most about
/// ln(g1 / g0) / ln(1 + REUSE_SHARE) hierarchies, however often it refreshes.
pub(crate) const REUSE_SHARE: f64 = 0.01;

/// The gas rows of one refresh: their pores, the compact copy of their throats and the
/// multigrid hierarchy built on the first `hierarchy_rows` of them.
pub(super) struct GasSystem {
    rows: Vec<usize>,
    hierarchy: Hierarchy,
    /// The system's matrix when it has rows the hierarchy was not built on (`extended`);
    /// otherwise the hierarchy's finest level is the matrix.
    extended: Option<Matrix>,
    /// rows[..hierarchy_rows] are the hierarchy's rows, in its order.
    hierarchy_rows: usize,
    /// Buffers of `precondition`: the old rows' right-hand side, the new rows' residual.
    old_rhs: Vec<f64>,
    new_residual: Vec<f64>,
}

impl GasSystem {
    /// The system on the gas pores (`gas`), A_ii = `diagonal`, A_ij = -g_ij between gas pores.
    pub(super) fn new(net: &VapourNetwork, gas: &[bool], diagonal: &[f64]) -> Self {
        let rows: Vec<usize> = (0..gas.len()).filter(|&p| gas[p]).collect();
        let mut index = vec![u32::MAX; gas.len()];
        Self::on_rows(net, rows, &mut index, diagonal)
    }

    /// The system on the gas pores `rows` only, the field outside them held fixed (Dirichlet):
    /// A_ii = `diagonal`, A_ij = -g_ij between two of `rows`. `index` is scratch per pore, all
    /// `u32::MAX` on entry and on return.
    pub(super) fn on_rows(
        net: &VapourNetwork,
        rows: Vec<usize>,
        index: &mut [u32],
        diagonal: &[f64],
    ) -> Self {
        let matrix = compact(net, &rows, index, diagonal);
        let hierarchy_rows = rows.len();
        Self {
            rows,
            hierarchy: Hierarchy::new(matrix),
            extended: None,
            hierarchy_rows,
            old_rhs: Vec::new(),
            new_residual: Vec::new(),
        }
    }

    /// Gas rows of the system.
    pub(super) fn rows(&self) -> usize {
        self.rows.len()
    }

    /// Rows the hierarchy was built on.
    pub(super) fn hierarchy_rows(&self) -> usize {
        self.hierarchy_rows
    }

    /// The same hierarchy for the system on its rows and the gas pores `added` since (module
    /// docs): the matrix is copied anew on all rows, the hierarchy kept for the old ones.
    /// `index` as in [`GasSystem::on_rows`].
    pub(super) fn extended(
        mut self,
        net: &VapourNetwork,
        added: &[usize],
        index: &mut [u32],
        diagonal: &[f64],
    ) -> Self {
        self.rows.extend_from_slice(added);
        self.extended = Some(compact(net, &self.rows, index, diagonal));
        self
    }

    fn matrix(&self) -> &Matrix {
        self.extended
            .as_ref()
            .unwrap_or_else(|| self.hierarchy.matrix())
    }

    /// z = M^-1 r: the V-cycle on the hierarchy's rows; with rows added since, the new / old /
    /// new Schwarz step of the module docs (the new rows' diagonal, then the V-cycle on the old
    /// rows' residual, then the new rows' diagonal on theirs).
    fn precondition(&mut self, r: &[f64], z: &mut [f64]) {
        let m = self.hierarchy_rows;
        let Some(a) = &self.extended else {
            self.hierarchy.apply(r, z);
            return;
        };
        let n = r.len();
        for ((zi, ri), di) in z[m..].iter_mut().zip(&r[m..]).zip(&a.d[m..]) {
            *zi = ri / di;
        }
        // The old rows' residual after it: r_o - A_on z_n (A_ij = -g_ij; A symmetric, so the
        // new rows' entries give the old rows' coupling to them).
        self.old_rhs.clear();
        self.old_rhs.extend_from_slice(&r[..m]);
        for (i, &zi) in z.iter().enumerate().skip(m) {
            for k in a.start[i]..a.start[i + 1] {
                let j = a.column[k] as usize;
                if j < m {
                    self.old_rhs[j] += a.value[k] * zi;
                }
            }
        }
        self.hierarchy.apply(&self.old_rhs, &mut z[..m]);
        // The new rows' residual r_n - A_n z, then their diagonal once more.
        self.new_residual.clear();
        for i in m..n {
            let mut s = r[i] - a.d[i] * z[i];
            for k in a.start[i]..a.start[i + 1] {
                s += a.value[k] * z[a.column[k] as usize];
            }
            self.new_residual.push(s);
        }
        for (i, s) in (m..n).zip(&self.new_residual) {
            z[i] += s / a.d[i];
        }
    }

    /// Adds to `x` (per pore) the correction e with A e = `residual` (per pore, read on the
    /// rows); stops as [`GasSystem::solve`] does. Returns the iterations.
    pub(super) fn correct(
        &mut self,
        residual: &[f64],
        x: &mut [f64],
        relative: f64,
        flux_target: f64,
    ) -> usize {
        let (e, iterations) = self.solve(residual, relative, flux_target);
        for (&p, &ei) in self.rows.iter().zip(&e) {
            x[p] += ei;
        }
        iterations
    }

    /// The correction e per row with A e = `residual` (per pore, read on the rows): conjugate
    /// gradients preconditioned by the V-cycle (`precondition`), stopped when the residual of the correction is
    /// below `relative` of `residual` (2-norm), or its sum of |r| below `flux_target`, or at
    /// the iteration cap. Returns e and the iterations.
    pub(super) fn solve(
        &mut self,
        residual: &[f64],
        relative: f64,
        flux_target: f64,
    ) -> (Vec<f64>, usize) {
        let n = self.rows.len();
        if n == 0 {
            return (Vec::new(), 0);
        }
        let mut r: Vec<f64> = self.rows.iter().map(|&p| residual[p]).collect();
        let target = relative * dot(&r, &r).sqrt();
        let mut e = vec![0.0; n];
        let mut z = vec![0.0; n];
        self.precondition(&r, &mut z);
        let mut dir = z.clone();
        let mut rz = dot(&r, &z);
        let mut ad = vec![0.0; n];
        let cap = n.max(MIN_ITERATION_CAP);
        let mut iterations = 0;
        while iterations < cap
            && dot(&r, &r).sqrt() > target
            && r.iter().map(|x| x.abs()).sum::<f64>() > flux_target
        {
            self.matrix().apply(&dir, &mut ad);
            let curvature = dot(&dir, &ad);
            if curvature <= 0.0 || !curvature.is_finite() {
                break;
            }
            let alpha = rz / curvature;
            for i in 0..n {
                e[i] += alpha * dir[i];
                r[i] -= alpha * ad[i];
            }
            self.precondition(&r, &mut z);
            let rz_next = dot(&r, &z);
            let beta = rz_next / rz;
            rz = rz_next;
            for i in 0..n {
                dir[i] = z[i] + beta * dir[i];
            }
            iterations += 1;
        }
        (e, iterations)
    }
}

/// The compact matrix of the gas pores `rows` (in that order): A_ii = `diagonal`, A_ij = -g_ij
/// between two of `rows`. `index` as in [`GasSystem::on_rows`].
fn compact(net: &VapourNetwork, rows: &[usize], index: &mut [u32], diagonal: &[f64]) -> Matrix {
    for (i, &p) in rows.iter().enumerate() {
        index[p] = i as u32;
    }
    // The off-diagonal entries of the rows, row by row.
    let mut start = Vec::with_capacity(rows.len() + 1);
    let mut column: Vec<u32> = Vec::new();
    let mut value: Vec<f64> = Vec::new();
    start.push(0);
    for &p in rows {
        for &(t, q) in net.adjacency.neighbours(p) {
            let j = index[q as usize];
            if j != u32::MAX {
                column.push(j);
                value.push(net.conductance[t as usize]);
            }
        }
        start.push(column.len());
    }
    for &p in rows {
        index[p] = u32::MAX;
    }
    let d: Vec<f64> = rows.iter().map(|&p| diagonal[p]).collect();
    Matrix {
        start,
        column,
        value,
        d,
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
