//! The exact refresh of the approximate strategy: the correction e of A e = r on every gas pore
//! by conjugate gradients preconditioned by one aggregation-multigrid V-cycle (`multigrid`),
//! on one compact copy of the gas rows' throats per refresh and the hierarchy built from it
//! (no factor: at 1e6 pores a Cholesky factor of the gas region would take gigabytes; the
//! hierarchy is about 1.3 copies of the rows).

use super::multigrid::{Hierarchy, Matrix};
use crate::drying::diffusion::VapourNetwork;

/// Conjugate-gradient iterations allowed per refresh: this many, or one per gas row if there
/// are more (in exact arithmetic CG ends within one iteration per row).
const MIN_ITERATION_CAP: usize = 1000;

/// The gas rows of one refresh: their pores, the compact copy of their throats and the
/// multigrid hierarchy built on it.
pub(super) struct GasSystem {
    rows: Vec<usize>,
    hierarchy: Hierarchy,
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
        for (i, &p) in rows.iter().enumerate() {
            index[p] = i as u32;
        }
        // The off-diagonal entries of the rows, row by row.
        let mut start = Vec::with_capacity(rows.len() + 1);
        let mut column: Vec<u32> = Vec::new();
        let mut value: Vec<f64> = Vec::new();
        start.push(0);
        for &p in &rows {
            for &(t, q) in net.adjacency.neighbours(p) {
                let j = index[q as usize];
                if j != u32::MAX {
                    column.push(j);
                    value.push(net.conductance[t as usize]);
                }
            }
            start.push(column.len());
        }
        for &p in &rows {
            index[p] = u32::MAX;
        }
        let d: Vec<f64> = rows.iter().map(|&p| diagonal[p]).collect();
        let hierarchy = Hierarchy::new(Matrix {
            start,
            column,
            value,
            d,
        });
        Self { rows, hierarchy }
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
    /// gradients preconditioned by the V-cycle, stopped when the residual of the correction is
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
        self.hierarchy.apply(&r, &mut z);
        let mut dir = z.clone();
        let mut rz = dot(&r, &z);
        let mut ad = vec![0.0; n];
        let cap = n.max(MIN_ITERATION_CAP);
        let mut iterations = 0;
        while iterations < cap
            && dot(&r, &r).sqrt() > target
            && r.iter().map(|x| x.abs()).sum::<f64>() > flux_target
        {
            self.hierarchy.matrix().apply(&dir, &mut ad);
            let curvature = dot(&dir, &ad);
            if curvature <= 0.0 || !curvature.is_finite() {
                break;
            }
            let alpha = rz / curvature;
            for i in 0..n {
                e[i] += alpha * dir[i];
                r[i] -= alpha * ad[i];
            }
            self.hierarchy.apply(&r, &mut z);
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

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
