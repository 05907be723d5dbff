//! The step schedule of the approximate mode: emptying times in a queue, draining pores drained
//! lazily, so a step costs what changed instead of a pass over every cluster.
//!
//! A cluster that keeps its rate E_c keeps its emptying time: its draining pore e_c holds
//! V(t) = V(t_c) - E_c (t - t_c) / rho_l after the time t_c it was last settled at, so it
//! empties at T_c = t_c + rho_l V(t_c) / E_c whatever the other clusters do. The schedule keeps
//! every T_c in an ordered set (ties: lowest pore id, the rule of the exact mode) and settles a
//! cluster's draining pore (brings its liquid and the cluster volume to the present) only when
//! its rate or its draining pore changes. The liquid removed on paper, the total rate times
//! every dt, and the liquid taken from the pores differ only by rounding; where a settled pore
//! holds less than its paper drain the difference is handed back (see [`Events::settle`]).
//!
//! The largest cluster volume (the MLC ratio) comes from an ordered set of upper bounds: cluster
//! volumes never grow, so a bound that is still exact and not below the next bound is the
//! largest volume; a stale one is lowered and the search goes on.

use super::clusters::{ClusterId, Clusters};
use super::dryer::PoreState;
use std::cmp::Reverse;
use std::collections::BTreeSet;

/// Bits of a non-negative time or volume: they order like the values.
fn bits(x: f64) -> u64 {
    debug_assert!(x >= 0.0, "{x}");
    x.max(0.0).to_bits()
}

/// Emptying times and lazily drained pores of the live clusters (module docs).
pub(super) struct Events {
    density: f64,
    /// (T_c bits, draining pore) of every cluster that drains, earliest first.
    queue: BTreeSet<(u64, u32)>,
    /// Per cluster id: its entry in `queue`.
    key: Vec<Option<(u64, u32)>>,
    /// Per cluster id: the time its draining pore and volume were last settled at.
    since: Vec<f64>,
    /// Per cluster id: the pore that drains since `since`, if the cluster drains.
    draining: Vec<Option<u32>>,
    /// (upper bound of the volume, cluster id) of every live cluster, largest first.
    volumes: BTreeSet<(Reverse<u64>, u32)>,
    /// Per cluster id: its entry in `volumes`.
    volume_key: Vec<Option<u64>>,
}

/// The dryer's liquid state the schedule reads.
pub(super) struct LiquidView<'a> {
    /// Liquid volume per pore, m3 (draining pores as of their cluster's `since`).
    pub(super) liquid: &'a [f64],
    /// The clusters (volumes as of each cluster's `since`).
    pub(super) clusters: &'a Clusters,
    /// E_c per cluster id, kg/s, the rates in use.
    pub(super) rates: &'a [f64],
}

/// The dryer's liquid state the schedule settles.
pub(super) struct LiquidState<'a> {
    /// Liquid volume per pore, m3 (draining pores as of their cluster's `since`).
    pub(super) liquid: &'a mut [f64],
    /// Pore states.
    pub(super) state: &'a mut [PoreState],
    /// The clusters (volumes as of each cluster's `since`).
    pub(super) clusters: &'a mut Clusters,
    /// E_c per cluster id, kg/s, the rates in use.
    pub(super) rates: &'a [f64],
}

impl LiquidState<'_> {
    fn view(&self) -> LiquidView<'_> {
        LiquidView {
            liquid: self.liquid,
            clusters: self.clusters,
            rates: self.rates,
        }
    }
}

impl Events {
    /// An empty schedule for liquid of density `density` (kg/m3).
    pub(super) fn new(density: f64) -> Self {
        Self {
            density,
            queue: BTreeSet::new(),
            key: Vec::new(),
            since: Vec::new(),
            draining: Vec::new(),
            volumes: BTreeSet::new(),
            volume_key: Vec::new(),
        }
    }

    fn ensure(&mut self, capacity: usize) {
        if self.key.len() < capacity {
            self.key.resize(capacity, None);
            self.since.resize(capacity, 0.0);
            self.draining.resize(capacity, None);
            self.volume_key.resize(capacity, None);
        }
    }

    /// The earliest emptying: (time, pore).
    pub(super) fn next(&self) -> Option<(f64, u32)> {
        self.queue
            .first()
            .map(|&(t, pore)| (f64::from_bits(t), pore))
    }

    /// Liquid cluster `c` drained on paper since it was settled, m3, at time `t`.
    fn paper_drain(&self, c: ClusterId, t: f64, rates: &[f64]) -> f64 {
        let i = c.index();
        match self.draining.get(i).copied().flatten() {
            Some(_) if rates[i] > 0.0 => rates[i] * (t - self.since[i]) / self.density,
            _ => 0.0,
        }
    }

    /// The drain of cluster `c` at time `t` taken from its draining pore: at most what it holds.
    fn drain(&self, c: ClusterId, t: f64, s: &LiquidView) -> f64 {
        match self.draining.get(c.index()).copied().flatten() {
            Some(e) => self.paper_drain(c, t, s.rates).min(s.liquid[e as usize]),
            None => 0.0,
        }
    }

    /// A new cluster `c` (a part of a split) starts at time `t`, its pores as they are.
    pub(super) fn start(&mut self, c: ClusterId, t: f64) {
        self.ensure(c.index() + 1);
        self.forget(c);
        self.since[c.index()] = t;
        self.draining[c.index()] = None;
    }

    /// Brings cluster `c`'s draining pore and volume to time `t` at its current rate. Returns
    /// the paper drain its pore could not give (rounding: it had emptied a hair earlier), m3.
    pub(super) fn settle(&mut self, c: ClusterId, t: f64, s: &mut LiquidState) -> f64 {
        self.ensure(c.index() + 1);
        let paper = self.paper_drain(c, t, s.rates);
        let taken = self.drain(c, t, &s.view());
        if let Some(e) = self.draining[c.index()] {
            s.liquid[e as usize] -= taken;
            s.clusters.remove_volume(c, taken);
        }
        self.since[c.index()] = t;
        paper - taken
    }

    /// Schedules live cluster `c`, settled at time `t`, with its current draining pore and rate.
    pub(super) fn schedule(&mut self, c: ClusterId, t: f64, s: &mut LiquidState) {
        self.ensure(c.index() + 1);
        let i = c.index();
        if let Some(k) = self.key[i].take() {
            self.queue.remove(&k);
        }
        self.since[i] = t;
        self.draining[i] = None;
        if let Some((e, _)) = s.clusters.draining(c) {
            let rate = s.rates[i];
            if rate > 0.0 {
                let at = t + self.density * s.liquid[e as usize] / rate;
                let k = (bits(at), e);
                self.queue.insert(k);
                self.key[i] = Some(k);
                self.draining[i] = Some(e);
                s.state[e as usize] = PoreState::Partial;
            }
        }
        self.set_volume_bound(c, s.clusters.volume(c));
    }

    fn set_volume_bound(&mut self, c: ClusterId, volume: f64) {
        let i = c.index();
        if let Some(v) = self.volume_key[i].take() {
            self.volumes.remove(&(Reverse(v), i as u32));
        }
        let v = bits(volume.max(0.0));
        self.volumes.insert((Reverse(v), i as u32));
        self.volume_key[i] = Some(v);
    }

    /// Cluster `c` is gone (or its label is about to be reused): drops its entries.
    pub(super) fn forget(&mut self, c: ClusterId) {
        let i = c.index();
        if let Some(k) = self.key.get_mut(i).and_then(Option::take) {
            self.queue.remove(&k);
        }
        if let Some(v) = self.volume_key.get_mut(i).and_then(Option::take) {
            self.volumes.remove(&(Reverse(v), i as u32));
        }
        if let Some(d) = self.draining.get_mut(i) {
            *d = None;
        }
    }

    /// Liquid volume of live cluster `c` at time `t`, m3.
    pub(super) fn volume(&self, c: ClusterId, t: f64, s: &LiquidView) -> f64 {
        s.clusters.volume(c) - self.drain(c, t, s)
    }

    /// The largest cluster volume at time `t`, m3 (0 without clusters).
    pub(super) fn largest_volume(&mut self, t: f64, s: &LiquidView) -> f64 {
        while let Some(&(Reverse(bound), i)) = self.volumes.first() {
            let c = ClusterId::new(i as usize);
            let now = bits(self.volume(c, t, s).max(0.0));
            if now == bound {
                return f64::from_bits(now);
            }
            // A stale bound: lower it to the volume and look at the largest bound again.
            self.set_volume_bound(c, f64::from_bits(now));
        }
        0.0
    }

    /// The liquid volume of every pore at time `t`, m3 (the draining pores brought to `t`).
    pub(super) fn liquid_at(&self, t: f64, s: &LiquidView) -> Vec<f64> {
        let mut liquid = s.liquid.to_vec();
        for (i, d) in self.draining.iter().enumerate() {
            if let Some(e) = d {
                let c = ClusterId::new(i);
                if s.clusters.is_live(c) {
                    liquid[*e as usize] -= self.drain(c, t, s);
                }
            }
        }
        liquid
    }
}
