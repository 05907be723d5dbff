//! Cluster evaporation rates E_c under the bordered strategy, kept up to date per step in time
//! proportional to what changed instead of a pass over every throat and every pore.
//!
//! E_c = sum over the menisci of c (throat from a liquid pore of c to a gas pore j) of g psi_j.
//! Between two restarts of the bordered solver (see `diffusion`) every gas pore is either a
//! factor row (gas at the restart: psi_j = z_j - sum_i u_i W_i\[j\]), a border pore (emptied since:
//! psi = u_i) or ambient (psi_inf). Liquid never returns, so a meniscus whose gas side is a factor
//! row or ambient already existed at the restart; such menisci only disappear (their liquid pore
//! empties) or move to another cluster (a split). Per cluster this module therefore keeps
//! - a_c = sum of g z_j (g psi_inf for an ambient side) over those menisci,
//! - h_c\[i\] = sum of g W_i\[j\] over those menisci, one entry per border column,
//!
//! and E_c = a_c - h_c . u + sum over the border pores' throats into c of g u_i.
//!
//! Cost per step: one pass over the menisci of the last restart for the new border column,
//! O(clusters x border) for the dot products, the emptied pore's throats, and the pores of the
//! part that leaves a cluster at a split. The plain pass over every throat
//! (`diffusion::rates_by_throat_pass`, the direct strategy's) is the reference this is tested
//! against.

use super::sparse_solve::dot;
use super::{FactorRow, Field, FrontRow};
use crate::drying::clusters::{ClusterId, Clusters};
use crate::drying::diffusion::VapourNetwork;

/// Gas side of a tracked meniscus.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum GasSide {
    /// An ambient pore: psi_inf.
    Ambient,
    /// A factor row (gas at the restart), which is also a front row: the gas side of a meniscus
    /// is next to liquid, and was so at the restart (liquid never returns).
    Factor {
        /// Index into z.
        row: FactorRow,
        /// Index into the W columns.
        front: FrontRow,
    },
}

#[derive(Clone, Copy, Debug)]
struct Meniscus {
    liquid: u32,
    gas: GasSide,
    g: f64,
}

/// Incrementally maintained per-cluster rate parts (see the module docs).
#[derive(Debug, Default)]
pub(super) struct MeniscusRates {
    /// Restart of the bordered solver the sums refer to (`None` before the first).
    generation: Option<u64>,
    menisci: Vec<Meniscus>,
    a: Vec<f64>,
    h: Vec<Vec<f64>>,
    /// Border columns already folded into `h`.
    columns: usize,
    psi_ambient: f64,
}

impl MeniscusRates {
    /// Empty tracker; `psi_ambient` is psi at the ambient pores.
    pub(super) fn new(psi_ambient: f64) -> Self {
        Self {
            psi_ambient,
            ..Self::default()
        }
    }

    fn ensure(&mut self, capacity: usize) {
        if self.a.len() < capacity {
            self.a.resize(capacity, 0.0);
            self.h.resize(capacity, Vec::new());
        }
    }

    /// Value of the restart-time field at a meniscus' gas side.
    #[inline]
    fn base(&self, field: &Field, gas: GasSide) -> f64 {
        match gas {
            GasSide::Ambient => self.psi_ambient,
            GasSide::Factor { row, .. } => field.z()[row.index()],
        }
    }

    /// Gas side of pore `q`, the gas end of a meniscus, if it is tracked here (factor row or
    /// ambient), else `None` (a border pore).
    #[inline]
    fn gas_side(field: &Field, q: usize, ambient: &[bool]) -> Option<GasSide> {
        if ambient[q] {
            return Some(GasSide::Ambient);
        }
        let row = field.factor_index(q)?;
        let front = field
            .front_index(row)
            .expect("the gas side of a meniscus is a front row");
        Some(GasSide::Factor { row, front })
    }

    /// Rebuilds every sum from scratch (after a restart of the bordered solver).
    fn rebuild(&mut self, field: &Field, clusters: &Clusters, net: &VapourNetwork) {
        let (g, ambient) = (&net.conductance, &net.ambient);
        self.generation = Some(field.generation());
        self.columns = 0;
        self.menisci.clear();
        self.a.clear();
        self.h.clear();
        self.ensure(clusters.capacity());
        for (t, &[p, q]) in net.throats.iter().enumerate() {
            for (l, j) in [(p as usize, q as usize), (q as usize, p as usize)] {
                let (Some(c), None) = (clusters.label(l), clusters.label(j)) else {
                    continue;
                };
                if let Some(gas) = Self::gas_side(field, j, ambient) {
                    self.menisci.push(Meniscus {
                        liquid: l as u32,
                        gas,
                        g: g[t],
                    });
                    self.a[c.index()] += g[t] * self.base(field, gas);
                }
            }
        }
    }

    /// Subtracts the tracked menisci of `pores` (liquid, currently labelled `from`) from cluster
    /// `from`; with `to`, adds them to cluster `to` (a part leaving in a split).
    fn move_menisci(
        &mut self,
        field: &Field,
        labels: &Clusters,
        net: &VapourNetwork,
        pores: &[usize],
        from: ClusterId,
        to: Option<ClusterId>,
    ) {
        if self.generation != Some(field.generation()) {
            return;
        }
        let (g, ambient) = (&net.conductance, &net.ambient);
        let w = field.border_columns();
        let cols = self.columns;
        let mut da = 0.0;
        let mut dh = vec![0.0; cols];
        for &p in pores {
            for &(t, q) in net.adjacency.neighbours(p) {
                let q = q as usize;
                if labels.label(q).is_some() {
                    continue;
                }
                let Some(gas) = Self::gas_side(field, q, ambient) else {
                    continue;
                };
                let gt = g[t as usize];
                da += gt * self.base(field, gas);
                if let GasSide::Factor { front, .. } = gas {
                    let f = front.index();
                    for (d, wi) in dh.iter_mut().zip(w) {
                        *d += gt * wi[f];
                    }
                }
            }
        }
        let f = from.index();
        self.a[f] -= da;
        for (h, d) in self.h[f].iter_mut().zip(&dh) {
            *h -= d;
        }
        if let Some(to) = to {
            self.ensure(to.index() + 1);
            self.a[to.index()] = da;
            self.h[to.index()] = dh;
        }
    }

    /// Pore `k` of cluster `c` is about to empty (called before the clusters are relabelled):
    /// its tracked menisci disappear.
    pub(super) fn pore_emptying(
        &mut self,
        field: &Field,
        clusters: &Clusters,
        net: &VapourNetwork,
        k: usize,
        c: ClusterId,
    ) {
        self.move_menisci(field, clusters, net, &[k], c, None);
    }

    /// After a split: `part` (now labelled `to`) left cluster `from`.
    pub(super) fn part_moved(
        &mut self,
        field: &Field,
        clusters: &Clusters,
        net: &VapourNetwork,
        part: &[usize],
        from: ClusterId,
        to: ClusterId,
    ) {
        self.move_menisci(field, clusters, net, part, from, Some(to));
    }

    /// E_c of every cluster into `rates` (indexed by cluster id) after a solve.
    pub(super) fn rates(
        &mut self,
        field: &Field,
        clusters: &Clusters,
        net: &VapourNetwork,
        rates: &mut Vec<f64>,
    ) {
        if self.generation != Some(field.generation()) {
            self.rebuild(field, clusters, net);
        }
        self.ensure(clusters.capacity());
        // Fold the new border columns into h: one pass over the restart's menisci.
        let w = field.border_columns();
        let m = w.len();
        if self.columns < m {
            for c in clusters.ids() {
                self.h[c.index()].resize(m, 0.0);
            }
            for mn in &self.menisci {
                let (Some(c), GasSide::Factor { front, .. }) =
                    (clusters.label(mn.liquid as usize), mn.gas)
                else {
                    continue;
                };
                let h = &mut self.h[c.index()];
                let f = front.index();
                for i in self.columns..m {
                    h[i] += mn.g * w[i][f];
                }
            }
            self.columns = m;
        }
        rates.clear();
        rates.resize(clusters.capacity(), 0.0);
        let u = field.border_solution();
        for c in clusters.ids() {
            let c = c.index();
            let hu = dot(&self.h[c], u);
            rates[c] = self.a[c] - hu;
        }
        let g = &net.conductance;
        for (&k, &uk) in field.border_pores().iter().zip(u) {
            for &(t, q) in net.adjacency.neighbours(k as usize) {
                if let Some(c) = clusters.label(q as usize) {
                    rates[c.index()] += g[t as usize] * uk;
                }
            }
        }
    }
}
