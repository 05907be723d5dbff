//! The direct strategy (`linear_solver = "direct"`): after every emptied pore, a numeric
//! Cholesky factorisation of the whole system (the symbolic analysis, AMD order, is done once)
//! and one full solve; the cluster rates by a pass over every throat.
//!
//! Nothing is carried from one step to the next but the matrix, so it is the oracle the tests
//! hold the bordered strategy to. It costs a factorisation per step: 50-100 times the bordered
//! strategy on the thesis networks (docs/drying.md).

use super::{
    factorize_llt, llt_solve, rates_by_throat_pass, symbolic_cholesky_with, DiffusionError,
    SolverStats, VapourNetwork, VapourSolver, VapourSystem,
};
use crate::drying::clusters::Clusters;
use faer::dyn_stack::MemBuffer;
use faer::sparse::linalg::cholesky::SymbolicCholesky;
use faer::sparse::linalg::SupernodalThreshold;
use faer::Par;

/// Factor-and-solve every step.
pub(super) struct Direct {
    system: VapourSystem,
    symbolic: SymbolicCholesky<usize>,
    factor: Vec<f64>,
    factor_stack: MemBuffer,
    solve_stack: MemBuffer,
    /// Last solution, per row.
    x: Vec<f64>,
    stats: SolverStats,
}

impl Direct {
    /// Analyses the pattern of `system` (AMD order) once.
    pub(super) fn new(system: VapourSystem) -> Result<Self, DiffusionError> {
        let n = system.rows();
        let symbolic = symbolic_cholesky_with(
            n,
            &system.shape.col_ptr,
            &system.shape.row_idx,
            None,
            SupernodalThreshold::AUTO,
        )?;
        let factor_stack = MemBuffer::new(
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        );
        let solve_stack = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        Ok(Self {
            factor: vec![0.0; symbolic.len_val()],
            stats: SolverStats {
                rows: n,
                factor_nnz: symbolic.len_val(),
                ..SolverStats::default()
            },
            symbolic,
            factor_stack,
            solve_stack,
            x: vec![0.0; n],
            system,
        })
    }
}

impl VapourSolver for Direct {
    fn set_gas(&mut self, pore: usize, net: &VapourNetwork) {
        self.system.set_gas(pore, net);
    }

    fn solve(&mut self, _net: &VapourNetwork) -> Result<(), DiffusionError> {
        self.stats.solves += 1;
        if self.system.rows() == 0 {
            return Ok(());
        }
        let s = &self.system;
        factorize_llt(
            &self.symbolic,
            (&s.shape.col_ptr, &s.shape.row_idx, &s.values),
            &mut self.factor,
            &mut self.factor_stack,
        )?;
        self.stats.factorizations += 1;
        self.x.copy_from_slice(&self.system.rhs);
        self.stats.factor_solves += 1;
        llt_solve(
            &self.symbolic,
            &self.factor,
            &mut self.x,
            &mut self.solve_stack,
        );
        Ok(())
    }

    #[inline]
    fn psi(&self, pore: usize) -> f64 {
        match self.system.shape.row_of[pore] {
            None => self.system.psi_ambient,
            Some(r) if self.system.gas[pore] => self.x[r.index()],
            Some(_) => 0.0,
        }
    }

    fn cluster_rates(&mut self, clusters: &Clusters, net: &VapourNetwork, rates: &mut Vec<f64>) {
        rates_by_throat_pass(|p| self.psi(p), clusters, net, rates);
    }

    fn stats(&self) -> SolverStats {
        self.stats
    }
}
