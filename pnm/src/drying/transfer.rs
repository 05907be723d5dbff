//! Carrying the liquid over to an updated network (two-way coupling, model.md section 9).
//!
//! [`Dryer::carry_over`] makes the dryer of a new network (the same pores with new geometry,
//! or new pores after a topology change) from the state of the old one:
//!
//! 1. every main pore takes the state of its source pore ([`PoreSource`]: the old pore of the
//!    same vertex set, or for a new pore the old pore containing its centroid) as a liquid
//!    fraction f = V_liquid / V_void: full stays full, empty stays empty, a partial pore keeps
//!    its fraction of the new void volume; boundary-layer pores are gas;
//! 2. per old cluster, the liquid it had minus what its pores now hold goes to its draining
//!    pore (the old one if it survived, else the cluster's pore with the largest representative
//!    entry radius in the new network, lowest id on a tie), clamped to [0, V_void]; what the
//!    clamp removes (or adds), and the liquid of a cluster no new pore inherited, is booked in
//!    the ledger [`Dryer::liquid_adjustment_mass`], so that initial = remaining + evaporated +
//!    adjustment holds;
//! 3. the clusters keep their labels when the topology and every fill state stayed, and are
//!    labelled afresh otherwise; entry radii, conductances and the vapour system are those of
//!    the new network (a fresh vapour solve).
//!
//! Time, step count and the evaporated mass carry on.
//!
//! **In place when the topology stays.** [`Dryer::carry_over`] keeps what depends only on the
//! topology (which pores each throat joins, which are ambient): the adjacency, the connectivity
//! check, the vapour system's pattern and the elimination order of the whole system that the
//! bordered solver restricts to the gas rows at a restart (`diffusion::VapourPattern`). It
//! keeps no running state: conductances, volumes, representative radii, cluster books, the
//! factor and the field are made anew. So the dryer it gives is bit for bit the dryer
//! [`Dryer::carry_over_rebuilt`] builds with nothing kept (same state, rates, field and every
//! later step), which is what a two-way checkpoint may rebuild from the network and the
//! [`super::DryerState`] (tested). Every carried-over dryer orders its restarts so, also the
//! first one after a topology change; a dryer from [`Dryer::new`] (one-way runs) takes AMD of
//! each gas region, as before.

use super::clusters::ClusterId;
use super::diffusion::SolverOptions;
use super::dryer::{PatternChoice, PoreState, StartState};
use super::network::Region;
use super::{Dryer, DryingError, DryingNetwork};
use run_config::DryingConfig;

/// Where a pore of the new network takes its liquid state from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoreSource {
    /// The old pore with the same vertex set (its old id).
    Kept(u32),
    /// A new pore: the old pore containing its centroid (its old id).
    Contained(u32),
}

impl PoreSource {
    /// The old pore.
    pub fn old_pore(self) -> u32 {
        match self {
            Self::Kept(p) | Self::Contained(p) => p,
        }
    }
}

/// What a transfer did to the liquid.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Transfer {
    /// Liquid mass this transfer booked in the ledger, kg (signed: positive when the clamp
    /// removed liquid).
    pub adjustment_mass: f64,
    /// Clusters whose draining pore was clamped.
    pub clamped_clusters: usize,
    /// Old clusters no new pore inherited (their liquid is booked).
    pub vanished_clusters: usize,
    /// Main liquid volume before and after, m3.
    pub liquid_before: f64,
    /// Main liquid volume after, m3.
    pub liquid_after: f64,
    /// True when the clusters were labelled afresh.
    pub relabelled: bool,
}

impl Dryer {
    /// The dryer of `network` with this dryer's liquid carried over (see the module docs).
    /// `sources[p]` says where pore `p` of `network` takes its state from; `None` when
    /// `network` has the same pores as this dryer's network (geometry changed, topology not).
    /// `cfg` must be the config this dryer runs with. Keeps this dryer's topology-only part
    /// when `network` has the same topology (module docs): the same result as
    /// [`Dryer::carry_over_rebuilt`], faster.
    pub fn carry_over(
        &self,
        network: DryingNetwork,
        sources: Option<&[PoreSource]>,
        cfg: &DryingConfig,
    ) -> Result<(Dryer, Transfer), DryingError> {
        let reuse = sources
            .is_none()
            .then(|| std::sync::Arc::clone(self.pattern()));
        self.carry_over_with(network, sources, cfg, reuse)
    }

    /// [`Dryer::carry_over`] with nothing of this dryer's network kept: the reference the
    /// in-place transfer equals bit for bit.
    pub fn carry_over_rebuilt(
        &self,
        network: DryingNetwork,
        sources: Option<&[PoreSource]>,
        cfg: &DryingConfig,
    ) -> Result<(Dryer, Transfer), DryingError> {
        self.carry_over_with(network, sources, cfg, None)
    }

    fn carry_over_with(
        &self,
        network: DryingNetwork,
        sources: Option<&[PoreSource]>,
        cfg: &DryingConfig,
        reuse: Option<std::sync::Arc<super::diffusion::VapourPattern>>,
    ) -> Result<(Dryer, Transfer), DryingError> {
        let n = network.pores.len();
        let old_n = self.network().pores.len();
        let source = |p: usize| -> usize {
            match sources {
                Some(s) => s[p].old_pore() as usize,
                None => p,
            }
        };
        if let Some(s) = sources {
            assert_eq!(s.len(), n, "one source per pore of the new network");
        } else {
            assert_eq!(n, old_n, "the same pores without sources");
        }
        let old_state = self.pore_states();
        let old_liquid = self.liquid_volumes();
        let old_volume = |o: usize| self.network().pores[o].volume;
        let old_labels = self.cluster_labels();

        // 1. Fractions.
        let mut state = vec![PoreState::Empty; n];
        let mut liquid = vec![0.0; n];
        let mut group: Vec<Option<ClusterId>> = vec![None; n];
        for p in 0..n {
            if network.pores[p].region != Region::Main {
                continue;
            }
            let o = source(p);
            let s = old_state[o];
            if s == PoreState::Empty {
                continue;
            }
            let v = network.pores[p].volume;
            liquid[p] = match s {
                PoreState::Full => v,
                // The same void volume: the same liquid, bit for bit.
                _ if v == old_volume(o) => old_liquid[o],
                _ => {
                    let vo = old_volume(o);
                    if vo > 0.0 {
                        (old_liquid[o] / vo * v).min(v)
                    } else {
                        0.0
                    }
                }
            };
            state[p] = s;
            group[p] = old_labels[o];
        }
        let fill_changed = (0..n)
            .any(|p| (state[p] == PoreState::Empty) != (old_state[source(p)] == PoreState::Empty));

        // 2. Per old cluster: before, after, the pore that takes the difference.
        let capacity = old_labels
            .iter()
            .flatten()
            .map(|c| c.index() + 1)
            .max()
            .unwrap_or(0);
        let mut before = vec![0.0; capacity];
        for o in 0..old_n {
            if let Some(c) = old_labels[o] {
                before[c.index()] += old_liquid[o];
            }
        }
        // After, summed in the order of the old pores for the kept ones (so an unchanged
        // cluster gives a difference of exactly zero), then the new pores.
        let mut after = vec![0.0; capacity];
        let mut kept_as = vec![None; old_n];
        for p in 0..n {
            match sources {
                None => kept_as[p] = Some(p),
                Some(s) => {
                    if let PoreSource::Kept(o) = s[p] {
                        kept_as[o as usize] = Some(p);
                    }
                }
            }
        }
        for &p in kept_as.iter().flatten() {
            if let Some(c) = group[p] {
                after[c.index()] += liquid[p];
            }
        }
        if let Some(s) = sources {
            for p in 0..n {
                if let (PoreSource::Contained(_), Some(c)) = (s[p], group[p]) {
                    after[c.index()] += liquid[p];
                }
            }
        }
        // Representative entry radii of the new network's liquid pores.
        let wet: Vec<bool> = state.iter().map(|&s| s != PoreState::Empty).collect();
        let mut rep = vec![0.0f64; n];
        for th in &network.throats {
            let [a, b] = th.pores.map(|x| x as usize);
            if wet[a] && !wet[b] {
                rep[a] = rep[a].max(th.entry_radius);
            }
            if wet[b] && !wet[a] {
                rep[b] = rep[b].max(th.entry_radius);
            }
        }
        let mut live = vec![false; capacity];
        for c in old_labels.iter().flatten() {
            live[c.index()] = true;
        }
        let mut target: Vec<Option<usize>> = (0..capacity)
            .map(|c| {
                let id = ClusterId::new(c);
                live[c]
                    .then(|| self.draining_of(id))
                    .flatten()
                    .and_then(|d| kept_as[d as usize])
                    .filter(|&p| group[p] == Some(id))
            })
            .collect();
        let survived: Vec<bool> = target.iter().map(Option::is_some).collect();
        // Clusters whose draining pore did not survive: the pore with the largest representative
        // radius (the lowest id on a tie: pores are visited in increasing id).
        for p in 0..n {
            let Some(c) = group[p].map(ClusterId::index) else {
                continue;
            };
            if survived[c] {
                continue;
            }
            if target[c].is_none_or(|q| rep[p] > rep[q]) {
                target[c] = Some(p);
            }
        }
        let rho = self.constants().liquid_density;
        let mut out = Transfer {
            liquid_before: before.iter().sum(),
            relabelled: sources.is_some() || fill_changed,
            ..Transfer::default()
        };
        let mut booked = 0.0;
        for c in 0..capacity {
            let diff = before[c] - after[c];
            match target[c] {
                None => {
                    if before[c] != 0.0 {
                        out.vanished_clusters += 1;
                        booked += before[c];
                    }
                }
                Some(t) => {
                    if diff == 0.0 {
                        continue;
                    }
                    let v = network.pores[t].volume;
                    let wanted = liquid[t] + diff;
                    let clamped = wanted.clamp(0.0, v);
                    if clamped != wanted {
                        out.clamped_clusters += 1;
                        booked += wanted - clamped;
                    }
                    liquid[t] = clamped;
                    if clamped < v {
                        state[t] = PoreState::Partial;
                    }
                }
            }
        }
        out.adjustment_mass = booked * rho;
        out.liquid_after = liquid.iter().sum();
        let mut progress = self.progress();
        progress.adjustment_mass += out.adjustment_mass;
        let labels = (!out.relabelled).then(|| old_labels.to_vec());
        let options: SolverOptions = self.solver_options();
        let dryer = Dryer::from_state(
            network,
            cfg,
            options,
            StartState {
                state,
                liquid,
                labels,
                progress: Some(progress),
            },
            PatternChoice {
                reuse,
                carried_over: true,
            },
        )?;
        Ok((dryer, out))
    }
}

/// Asserts that two dryers are the same bit for bit now: state and books (the checkpoint's
/// bytes), cluster rates, representative radii and the vapour field.
#[cfg(test)]
pub(crate) fn assert_same_dryer(a: &Dryer, b: &Dryer) {
    let bytes = |d: &Dryer| {
        let state = d.checkpoint().expect("exact mode");
        bincode::serde::encode_to_vec(&state, bincode::config::standard()).unwrap()
    };
    let bits = |d: &Dryer| -> Vec<u64> {
        let n = d.network().pores.len();
        let mut v: Vec<u64> = (0..n).map(|p| d.psi(p).to_bits()).collect();
        v.extend((0..n).map(|p| d.cluster_rate_of(p).to_bits()));
        v.extend(d.representative_radii().iter().map(|r| r.to_bits()));
        v.push(d.evaporation_rate().to_bits());
        v
    };
    assert_eq!(bytes(a), bytes(b), "state bytes");
    assert_eq!(bits(a), bits(b), "field, rates, radii");
}

/// [`assert_same_dryer`] now and after every step to dry (both dryers are consumed).
#[cfg(test)]
pub(crate) fn assert_same_to_dry(mut a: Dryer, mut b: Dryer) {
    assert_same_dryer(&a, &b);
    loop {
        match (a.step(), b.step()) {
            (None, None) => break,
            (Some(ra), Some(rb)) => {
                let (ra, rb) = (ra.unwrap(), rb.unwrap());
                assert_eq!(format!("{ra:?}"), format!("{rb:?}"), "step {}", ra.step);
                assert_same_dryer(&a, &b);
            }
            (ra, rb) => panic!("one dryer stopped first: {ra:?} vs {rb:?}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drying::synthetic::{lattice, LatticeSpec};
    use geometry::random::SplitMix64;
    use std::sync::Arc;

    /// The in-place transfer (topology kept) is the full rebuild bit for bit, through a chain
    /// of transfers with new geometry (void volumes, areas, lengths, entry radii) and drying
    /// steps in between, and it does keep the topology-only part.
    #[test]
    fn the_in_place_transfer_is_the_rebuild_bit_for_bit() {
        let (mut d, cfg) = dried_some(12);
        let mut rng = SplitMix64::new(17);
        let mut kept = 0;
        for round in 0..6 {
            let mut net = d.network().clone();
            for p in &mut net.pores {
                if p.region == Region::Main {
                    p.volume *= rng.uniform(0.98, 1.02);
                }
            }
            for t in &mut net.throats {
                t.entry_radius *= rng.uniform(0.99, 1.01);
                t.facet_area *= rng.uniform(0.99, 1.01);
                t.length *= rng.uniform(0.99, 1.01);
            }
            let (fast, tf) = d.carry_over(net.clone(), None, &cfg).unwrap();
            let (full, tr) = d.carry_over_rebuilt(net.clone(), None, &cfg).unwrap();
            assert_eq!(tf, tr);
            if Arc::ptr_eq(fast.pattern(), d.pattern()) {
                kept += 1;
            }
            assert!(!Arc::ptr_eq(full.pattern(), d.pattern()));
            assert_same_to_dry(fast, full);
            let (next, _) = d.carry_over(net, None, &cfg).unwrap();
            d = next;
            for _ in 0..(3 + round) {
                if let Some(r) = d.step() {
                    r.unwrap();
                }
            }
        }
        // The first transfer leaves a dryer of `Dryer::new` (no kept order): it builds the
        // pattern; every later one keeps it.
        assert_eq!(kept, 5);
    }

    fn dried_some(steps: usize) -> (Dryer, DryingConfig) {
        let cfg = DryingConfig::default();
        let net = lattice(&LatticeSpec::cube(6, 5, 2, 9));
        let mut d = Dryer::new(net, &cfg).unwrap();
        for _ in 0..steps {
            d.step().unwrap().unwrap();
        }
        (d, cfg)
    }

    /// initial = remaining + evaporated + adjustment, relative to the initial mass.
    fn balance(d: &Dryer) -> f64 {
        let rho = d.constants().liquid_density;
        let remaining = d.liquid_volumes().iter().sum::<f64>() * rho;
        let initial = d.initial_liquid_mass();
        (initial - remaining - d.evaporated_mass() - d.liquid_adjustment_mass()).abs() / initial
    }

    /// Carrying a state over to the same network changes nothing: the same pores empty in the
    /// same order at the same times, with an empty ledger.
    #[test]
    fn carrying_over_to_the_same_network_continues_the_same_drying() {
        let (mut a, cfg) = dried_some(40);
        let (mut b, t) = a.carry_over(a.network().clone(), None, &cfg).unwrap();
        assert_eq!(t.adjustment_mass, 0.0);
        assert!(!t.relabelled);
        assert_eq!(b.liquid_volumes(), a.liquid_volumes());
        assert_eq!((b.time(), b.steps()), (a.time(), a.steps()));
        for p in 0..a.network().pores.len() {
            assert_eq!(a.cluster_of(p), b.cluster_of(p), "labels are kept");
        }
        while let Some(ra) = a.step() {
            let ra = ra.unwrap();
            let rb = b.step().unwrap().unwrap();
            assert_eq!(ra.invaded_pore, rb.invaded_pore, "step {}", ra.step);
            assert!(
                (ra.time - rb.time).abs() <= 1e-12 * ra.time,
                "step {}",
                ra.step
            );
        }
        assert!(b.step().is_none());
    }

    /// Random changes of every main pore's void volume, repeatedly during a run: the ledger
    /// keeps initial = remaining + evaporated + adjustment at every step, and it is booked only
    /// where a clamp acted.
    #[test]
    fn the_ledger_balances_the_liquid_at_every_step() {
        let (mut d, cfg) = dried_some(10);
        let mut rng = SplitMix64::new(3);
        let mut clamped = 0;
        while !d.is_dry() {
            let mut net = d.network().clone();
            for p in &mut net.pores {
                if p.region == Region::Main {
                    p.volume *= rng.uniform(0.97, 1.03);
                }
            }
            let before = d.liquid_volumes().iter().sum::<f64>();
            let (next, t) = d.carry_over(net, None, &cfg).unwrap();
            assert!((t.liquid_before - before).abs() <= 1e-15 * before);
            let moved = t.liquid_before - t.liquid_after;
            let rho = cfg.liquid_density_kg_m3;
            assert!(
                (moved * rho - t.adjustment_mass).abs() <= 1e-12 * d.initial_liquid_mass(),
                "what left the pores is what was booked"
            );
            if t.clamped_clusters == 0 && t.vanished_clusters == 0 {
                assert_eq!(t.adjustment_mass, 0.0);
            } else {
                clamped += 1;
            }
            d = next;
            assert!(balance(&d) < 1e-12, "{}", balance(&d));
            for (l, p) in d.liquid_volumes().iter().zip(&d.network().pores) {
                assert!(*l >= 0.0 && *l <= p.volume);
            }
            for _ in 0..3 {
                if let Some(r) = d.step() {
                    r.unwrap();
                    assert!(balance(&d) < 1e-12, "{}", balance(&d));
                }
            }
        }
        assert!(clamped > 0, "full clusters clamp when their pores grow");
        assert!(balance(&d) < 1e-12);
    }

    /// A new network whose pores are the old ones in reverse order (sources name them): each
    /// pore keeps its liquid, the drying goes on with the pores renamed.
    #[test]
    fn renumbered_pores_keep_their_liquid() {
        let (d, cfg) = dried_some(25);
        let old = d.network();
        let n = old.pores.len();
        let new_of = |p: usize| (n - 1 - p) as u32;
        let mut net = old.clone();
        net.pores.reverse();
        for t in &mut net.throats {
            t.pores = t.pores.map(|p| new_of(p as usize));
        }
        let sources: Vec<PoreSource> = (0..n).map(|p| PoreSource::Kept(new_of(p))).collect();
        let (e, t) = d.carry_over(net, Some(&sources), &cfg).unwrap();
        assert!(t.relabelled);
        assert_eq!(t.adjustment_mass, 0.0);
        for p in 0..n {
            assert_eq!(
                e.liquid_volumes()[new_of(p) as usize],
                d.liquid_volumes()[p]
            );
            assert_eq!(e.pore_states()[new_of(p) as usize], d.pore_states()[p]);
        }
        assert_eq!(e.cluster_count(), d.cluster_count());
        assert!(
            (e.evaporation_rate() - d.evaporation_rate()).abs() <= 1e-12 * d.evaporation_rate()
        );
    }

    /// A new pore takes the fraction of the old pore containing it; a cluster whose draining
    /// pore is gone gives its difference to its pore with the largest representative radius.
    #[test]
    fn contained_pores_take_the_fraction_and_the_draining_pore_takes_the_difference() {
        let (d, cfg) = dried_some(25);
        let old = d.network();
        let n = old.pores.len();
        let drain = d
            .draining_pore_of((0..n).find(|&p| d.cluster_of(p).is_some()).unwrap())
            .unwrap() as usize;
        // The draining pore is "replaced" by a new pore of twice its volume that it contains.
        let mut net = old.clone();
        net.pores[drain].volume *= 2.0;
        let sources: Vec<PoreSource> = (0..n)
            .map(|p| {
                if p == drain {
                    PoreSource::Contained(p as u32)
                } else {
                    PoreSource::Kept(p as u32)
                }
            })
            .collect();
        let (e, t) = d.carry_over(net, Some(&sources), &cfg).unwrap();
        let f = d.liquid_volumes()[drain] / old.pores[drain].volume;
        // Its fraction doubled the liquid there; the cluster's difference (minus that gain)
        // went to the cluster's pore with the largest representative radius.
        let gained = f * 2.0 * old.pores[drain].volume - d.liquid_volumes()[drain];
        let c = d.cluster_of(drain);
        let mut best: Option<usize> = None;
        for p in 0..n {
            if d.cluster_of(p) == c {
                let r = e.representative_radii()[p];
                if best.is_none_or(|b| r > e.representative_radii()[b]) {
                    best = Some(p);
                }
            }
        }
        let b = best.unwrap();
        let expected = if b == drain {
            d.liquid_volumes()[drain]
        } else {
            d.liquid_volumes()[b] - gained
        };
        if expected >= 0.0 && expected <= e.network().pores[b].volume {
            // The difference is that of two sums over the whole cluster.
            let cluster = d.cluster_volume_of(drain).unwrap().0;
            assert!((e.liquid_volumes()[b] - expected).abs() <= 1e-14 * cluster);
            assert_eq!(t.adjustment_mass, 0.0);
        }
        let total = |x: &Dryer| x.liquid_volumes().iter().sum::<f64>();
        let rho = cfg.liquid_density_kg_m3;
        assert!((total(&d) - total(&e) - t.adjustment_mass / rho).abs() <= 1e-15 * total(&d));
    }
}
