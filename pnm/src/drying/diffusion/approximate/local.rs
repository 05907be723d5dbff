//! The local correction of the approximate strategy: after a pore empties, the residual is
//! solved away on a small neighbourhood of gas pores around it (the field outside held fixed),
//! by conjugate gradients with the diagonal as preconditioner on that neighbourhood's rows.
//!
//! The change of the field that one emptied pore causes decays with distance, and most of the
//! flux its menisci carried is taken up by the menisci beside it, so a neighbourhood of a few
//! throats absorbs most of it; what crosses the neighbourhood's border is left in the residual
//! (and in the refresh criterion, `super`).

use crate::drying::diffusion::VapourNetwork;

/// The neighbourhood solve stops when its residual (2-norm) is this fraction of the one it
/// starts from: far below what crosses the border, so the border term is what is left.
const LOCAL_RELATIVE_RESIDUAL: f64 = 1e-6;

/// Conjugate-gradient iterations per neighbourhood solve at most (a neighbourhood a few
/// throats wide converges in a few tens).
const LOCAL_ITERATION_CAP: usize = 200;

/// A neighbourhood of gas pores and the buffers of its solve, kept between steps.
pub(super) struct Neighbourhood {
    /// Its pores, the emptied one first, then by distance in throats (breadth-first order).
    pub(super) pores: Vec<u32>,
    /// Per pore of the network: its index in `pores`, if in the neighbourhood (reset after
    /// each solve).
    pub(super) index: Vec<Option<u32>>,
    /// The correction e per neighbourhood pore of the last solve.
    pub(super) correction: Vec<f64>,
    start: Vec<usize>,
    column: Vec<u32>,
    value: Vec<f64>,
    d: Vec<f64>,
    r: Vec<f64>,
    z: Vec<f64>,
    dir: Vec<f64>,
    ad: Vec<f64>,
}

impl Neighbourhood {
    /// Empty, for a network of `pores` pores.
    pub(super) fn new(pores: usize) -> Self {
        Self {
            pores: Vec::new(),
            index: vec![None; pores],
            correction: Vec::new(),
            start: Vec::new(),
            column: Vec::new(),
            value: Vec::new(),
            d: Vec::new(),
            r: Vec::new(),
            z: Vec::new(),
            dir: Vec::new(),
            ad: Vec::new(),
        }
    }

    /// Solves A_NN e = r_N on the neighbourhood (`pores`, `index` set), A_ii = `diagonal`,
    /// A_ij = -g_ij between neighbourhood pores, into `correction`. Returns the iterations.
    pub(super) fn solve(
        &mut self,
        net: &VapourNetwork,
        diagonal: &[f64],
        residual: &[f64],
    ) -> usize {
        let n = self.pores.len();
        self.start.clear();
        self.column.clear();
        self.value.clear();
        self.start.push(0);
        for &p in &self.pores {
            for &(t, q) in net.adjacency.neighbours(p as usize) {
                if let Some(j) = self.index[q as usize] {
                    self.column.push(j);
                    self.value.push(net.conductance[t as usize]);
                }
            }
            self.start.push(self.column.len());
        }
        self.d.clear();
        self.d
            .extend(self.pores.iter().map(|&p| diagonal[p as usize]));
        self.r.clear();
        self.r
            .extend(self.pores.iter().map(|&p| residual[p as usize]));
        self.correction.clear();
        self.correction.resize(n, 0.0);
        self.z.clear();
        self.z
            .extend(self.r.iter().zip(&self.d).map(|(r, d)| r / d));
        self.dir.clear();
        self.dir.extend_from_slice(&self.z);
        self.ad.clear();
        self.ad.resize(n, 0.0);
        let target = LOCAL_RELATIVE_RESIDUAL * dot(&self.r, &self.r).sqrt();
        let mut rz = dot(&self.r, &self.z);
        let mut iterations = 0;
        while iterations < LOCAL_ITERATION_CAP && dot(&self.r, &self.r).sqrt() > target {
            for i in 0..n {
                let mut s = self.d[i] * self.dir[i];
                for k in self.start[i]..self.start[i + 1] {
                    s -= self.value[k] * self.dir[self.column[k] as usize];
                }
                self.ad[i] = s;
            }
            let curvature = dot(&self.dir, &self.ad);
            if curvature <= 0.0 || !curvature.is_finite() {
                break;
            }
            let alpha = rz / curvature;
            for i in 0..n {
                self.correction[i] += alpha * self.dir[i];
                self.r[i] -= alpha * self.ad[i];
                self.z[i] = self.r[i] / self.d[i];
            }
            let rz_next = dot(&self.r, &self.z);
            let beta = rz_next / rz;
            rz = rz_next;
            for i in 0..n {
                self.dir[i] = self.z[i] + beta * self.dir[i];
            }
            iterations += 1;
        }
        iterations
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
