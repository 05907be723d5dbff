//! The stepping drying algorithm (model.md section 5, thesis 3.3): one pore empties per step.

use super::clusters::{ClusterId, Clusters};
use super::diffusion::{
    new_solver, DiffusionError, SolverOptions, SolverStats, VapourNetwork, VapourPattern,
    VapourSolver,
};
use super::events::{Events, LiquidState, LiquidView};
use super::network::{Adjacency, DryingNetwork, DryingPore, InvalidNetwork, Region};
use run_config::DryingConfig;
use std::borrow::Cow;
use std::sync::Arc;

/// Liquid content of a pore.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PoreState {
    /// Main pore full of liquid.
    Full,
    /// Main pore that has started to drain (vapour-saturated gas plus liquid).
    Partial,
    /// Gas: an emptied main pore, or any boundary-layer pore.
    Empty,
}

/// What one step did, and the state right after it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepRecord {
    /// Step number k (1 for the first emptied pore).
    pub step: usize,
    /// Time at the end of the step, s.
    pub time: f64,
    /// Duration of the step, s.
    pub dt: f64,
    /// The pore that became empty.
    pub invaded_pore: u32,
    /// Total evaporation rate during the step, kg/s.
    pub evaporation_rate: f64,
    /// Network saturation after the step.
    pub saturation: f64,
    /// Number of liquid clusters after the step.
    pub clusters: usize,
    /// Main liquid cluster ratio after the step (0 once dry).
    pub mlc_ratio: f64,
}

/// Why a dryer could not be built or advanced.
#[derive(Debug, thiserror::Error)]
pub enum DryingError {
    /// The network is invalid.
    #[error(transparent)]
    Network(#[from] InvalidNetwork),
    /// The config is invalid.
    #[error(transparent)]
    Config(#[from] protocol::config::ConfigError),
    /// The linear solver failed.
    #[error(transparent)]
    Diffusion(#[from] DiffusionError),
}

/// The liquid state of a dryer in exact mode and its running books (liquid total, cluster
/// volumes, free labels, time, masses), as they are: what a checkpoint records and a resumed
/// run is checked against bit for bit (docs/restart.md). The vapour solver's factor and
/// border are not in it: a fresh factorisation would round differently from the bordered
/// updates, so a resumed PNM drains again to the checkpoint's step instead.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DryerState {
    state: Vec<PoreState>,
    liquid: Vec<f64>,
    /// Cluster label of every pore (`None` for gas).
    labels: Vec<Option<u32>>,
    /// Liquid volume of every cluster slot (`None` for a free slot), m3.
    cluster_volumes: Vec<Option<f64>>,
    /// Free cluster labels, in the order they are reused (last first).
    free: Vec<u32>,
    liquid_total: f64,
    time: f64,
    steps: usize,
    evaporated_mass: f64,
    initial_volume: f64,
    adjustment_mass: f64,
}

impl DryerState {
    /// Drying steps done (pores emptied).
    pub fn steps(&self) -> usize {
        self.steps
    }
}

/// Derived physical constants of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DryingConstants {
    /// Stefan conductance prefactor delta_v p M_v / (R T), kg/(m s); g = prefactor * A / L.
    pub conductance_factor: f64,
    /// psi at the ambient pores: ln((p - p_v,inf) / (p - p_v*)).
    pub psi_ambient: f64,
    /// Liquid density, kg/m3.
    pub liquid_density: f64,
    /// Surface tension, N/m.
    pub surface_tension: f64,
}

impl DryingConstants {
    /// Constants of `cfg`.
    pub fn new(cfg: &DryingConfig) -> Self {
        Self {
            conductance_factor: cfg.vapour_diffusivity_m2_s
                * cfg.pressure_pa
                * cfg.vapour_molar_mass_kg_per_kmol
                / (cfg.gas_constant_j_per_kmol_k * cfg.temperature_k()),
            psi_ambient: ((cfg.pressure_pa - cfg.ambient_vapour_pressure_pa)
                / (cfg.pressure_pa - cfg.saturation_vapour_pressure_pa))
                .ln(),
            liquid_density: cfg.liquid_density_kg_m3,
            surface_tension: cfg.surface_tension_n_m,
        }
    }
}

/// Vapour conductance g_ij (kg/s per unit psi) of every throat for `cfg`.
pub fn throat_conductances(net: &DryingNetwork, cfg: &DryingConfig) -> Vec<f64> {
    let k = DryingConstants::new(cfg).conductance_factor;
    net.throats
        .iter()
        .map(|t| {
            k * t.exchange_area(cfg.mass_exchange_area) / t.length.max(cfg.min_throat_length_m)
        })
        .collect()
}

/// A drying run that advances one emptied pore per [`Dryer::step`].
///
/// Rules (model.md section 5):
/// - a liquid pore is reached when a throat leads to a gas pore; its representative entry radius
///   is the largest r_ce over those throats;
/// - the draining pore of a cluster has the largest representative r_ce, ties broken by the
///   lowest pore id; it alone loses liquid, at the cluster's whole evaporation rate E_c;
/// - the step ends when the first draining pore empties: t_c = rho_l V_l / E_c, the smallest t_c
///   wins, ties broken by the lowest pore id; every other draining pore loses E_c dt / rho_l and
///   becomes partial.
pub struct Dryer {
    net: DryingNetwork,
    /// Adjacency, conductances, throat ends and ambient flags: what the solver reads.
    links: VapourNetwork,
    /// What of `links` and the vapour system depends on the topology only, kept for the
    /// dryer of an updated network with the same topology (`drying::transfer`).
    pattern: Arc<VapourPattern>,
    constants: DryingConstants,
    state: Vec<PoreState>,
    liquid: Vec<f64>,
    rep: Vec<f64>,
    clusters: Clusters,
    /// The vapour solver chosen by `[drying] linear_solver`; the dryer only uses its trait.
    solver: Box<dyn VapourSolver>,
    /// E_c per cluster id.
    rates: Vec<f64>,
    total_rate: f64,
    time: f64,
    steps: usize,
    main_volume: f64,
    liquid_total: f64,
    evaporated_mass: f64,
    /// The solver settings (kept for a dryer rebuilt on an updated network).
    options: SolverOptions,
    /// Liquid volume at the start of the run, m3 (the first network's main void volume).
    initial_volume: f64,
    /// Liquid mass booked by the state transfers of two-way coupling, kg (signed; see
    /// [`Dryer::liquid_adjustment_mass`]).
    adjustment_mass: f64,
    /// Approximate mode (`[drying] mode = "approximate"`): the emptying-time schedule with
    /// lazily drained pores (`events.rs`); `None` in exact mode, where every draining pore is
    /// drained at every step.
    events: Option<Box<Events>>,
    /// Carried over to an updated network (two-way coupling), after `start_steps` steps of
    /// the run: such a dryer may live a single step (coupling after every drying step, the
    /// geometry followed at every step), so its solver prepares the columns of 1, 2, 4, ...
    /// likely pores in its first steps instead of the full lookahead at once (what is solved
    /// ahead and not used is thrown away with the dryer). Only when work is done changes,
    /// never a result.
    prefetch_ramp: Option<usize>,
}

/// A liquid state to start a dryer from ([`Dryer::from_state`]); not the approximate mode's
/// borrowed `events::LiquidState`.
pub(crate) struct StartState {
    /// State of every pore.
    pub(crate) state: Vec<PoreState>,
    /// Liquid volume of every pore, m3.
    pub(crate) liquid: Vec<f64>,
    /// Cluster labels to keep (the clusters are labelled afresh when `None`).
    pub(crate) labels: Option<Vec<Option<ClusterId>>>,
    /// Time, steps and the mass books of the run so far; `None` for a new run.
    pub(crate) progress: Option<Progress>,
}

/// The topology-only part of a dryer to build ([`Dryer::from_state`]).
pub(crate) struct PatternChoice {
    /// A pattern to use if it is the pattern of the network (checked; else one is built).
    pub(crate) reuse: Option<Arc<VapourPattern>>,
    /// True for a dryer carried over to an updated network: its pattern holds an elimination
    /// order of the whole vapour system that the bordered solver's restarts keep, and its
    /// first steps prepare fewer columns ahead (`Dryer::prefetch_ramp`). False for
    /// [`Dryer::new`], whose restarts order each gas region by AMD.
    pub(crate) carried_over: bool,
}

/// How far a run has come, carried to a rebuilt dryer.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Progress {
    pub(crate) time: f64,
    pub(crate) steps: usize,
    pub(crate) evaporated_mass: f64,
    pub(crate) initial_volume: f64,
    pub(crate) adjustment_mass: f64,
}

impl Dryer {
    /// Validates `network` and `cfg`, fills every main pore with liquid and solves the initial
    /// vapour field.
    pub fn new(network: DryingNetwork, cfg: &DryingConfig) -> Result<Self, DryingError> {
        Self::with_options(network, cfg, SolverOptions::from_config(cfg))
    }

    /// [`Dryer::new`] with the solver settings `options` instead of those of `cfg` (tests set
    /// the rules production does not expose).
    pub(crate) fn with_options(
        network: DryingNetwork,
        cfg: &DryingConfig,
        options: SolverOptions,
    ) -> Result<Self, DryingError> {
        let state: Vec<PoreState> = network
            .pores
            .iter()
            .map(|p| {
                if p.region == Region::Main {
                    PoreState::Full
                } else {
                    PoreState::Empty
                }
            })
            .collect();
        let liquid: Vec<f64> = network
            .pores
            .iter()
            .map(DryingPore::initial_liquid)
            .collect();
        Self::from_state(
            network,
            cfg,
            options,
            StartState {
                state,
                liquid,
                labels: None,
                progress: None,
            },
            PatternChoice {
                reuse: None,
                carried_over: false,
            },
        )
    }

    /// A dryer on `network` whose pores hold `start` (every main pore full for a new run; the
    /// carried-over state of an earlier network in two-way coupling, `drying::transfer`):
    /// validates network and config, labels the clusters (keeping `start.labels` when given),
    /// makes every gas pore's row of the vapour system and solves it. `pattern.reuse` saves
    /// the topology-only work when it fits `network`, without changing any result.
    pub(crate) fn from_state(
        network: DryingNetwork,
        cfg: &DryingConfig,
        options: SolverOptions,
        start: StartState,
        pattern: PatternChoice,
    ) -> Result<Self, DryingError> {
        cfg.validate()?;
        network.validate_fields()?;
        for (t, th) in network.throats.iter().enumerate() {
            let area = th.exchange_area(cfg.mass_exchange_area);
            if area <= 0.0 {
                return Err(InvalidNetwork::MassExchangeArea {
                    throat: t,
                    area: cfg.mass_exchange_area,
                    value: area,
                }
                .into());
            }
        }
        let constants = DryingConstants::new(cfg);
        let throats: Vec<[u32; 2]> = network.throats.iter().map(|t| t.pores).collect();
        let ambient: Vec<bool> = network.pores.iter().map(|p| p.ambient).collect();
        let psi = constants.psi_ambient;
        let carried_over = pattern.carried_over;
        let pattern = match pattern.reuse {
            // The same throats and ambient flags: the connectivity check passed for them.
            Some(p) if p.fits(&throats, &ambient, psi, carried_over) => p,
            _ => {
                let adj = Adjacency::new(&network);
                network.validate_connectivity(&adj)?;
                Arc::new(VapourPattern::new(
                    throats,
                    ambient,
                    adj,
                    psi,
                    carried_over,
                )?)
            }
        };
        let g = throat_conductances(&network, cfg);
        let n = network.pores.len();
        let StartState {
            state,
            liquid,
            labels,
            progress,
        } = start;
        debug_assert_eq!((state.len(), liquid.len()), (n, n));
        let wet: Vec<bool> = state.iter().map(|&s| s != PoreState::Empty).collect();
        let main_volume: f64 = network.pores.iter().map(DryingPore::initial_liquid).sum();
        if main_volume <= 0.0 {
            return Err(InvalidNetwork::NoMainVolume.into());
        }
        let mut rep = vec![0.0; n];
        for th in &network.throats {
            let [a, b] = th.pores;
            for (p, q) in [(a as usize, b as usize), (b as usize, a as usize)] {
                if wet[p] && !wet[q] {
                    rep[p] = f64::max(rep[p], th.entry_radius);
                }
            }
        }
        let clusters = match labels {
            Some(labels) => Clusters::from_labels(labels, &rep, &liquid),
            None => Clusters::build(&pattern.adjacency, &wet, &rep, &liquid),
        };
        let links = VapourNetwork {
            adjacency: Arc::clone(&pattern.adjacency),
            conductance: g,
            throats: pattern.throats().to_vec(),
            ambient: pattern.ambient().to_vec(),
            psi_ambient: psi,
        };
        let positions: Vec<[f64; 3]> = network.pores.iter().map(|p| p.position).collect();
        let mut solver = new_solver(&links, &pattern, &positions, options)?;
        for (p, (&w, &a)) in wet.iter().zip(&links.ambient).enumerate() {
            if !w && !a {
                solver.set_gas(p, &links);
            }
        }
        solver.solve(&links)?;
        let liquid_total = if clusters.count() == 0 {
            0.0
        } else {
            liquid.iter().sum()
        };
        let progress = progress.unwrap_or(Progress {
            time: 0.0,
            steps: 0,
            evaporated_mass: 0.0,
            initial_volume: main_volume,
            adjustment_mass: 0.0,
        });
        let mut this = Self {
            net: network,
            links,
            pattern,
            constants,
            state,
            liquid,
            rep,
            clusters,
            solver,
            options,
            rates: Vec::new(),
            total_rate: 0.0,
            time: progress.time,
            steps: progress.steps,
            main_volume,
            liquid_total,
            evaporated_mass: progress.evaporated_mass,
            initial_volume: progress.initial_volume,
            adjustment_mass: progress.adjustment_mass,
            events: None,
            prefetch_ramp: carried_over.then_some(progress.steps),
        };
        this.compute_rates();
        if options.approximate.is_some() {
            let mut events = Box::new(Events::new(this.constants.liquid_density));
            let mut s = LiquidState {
                liquid: &mut this.liquid,
                state: &mut this.state,
                clusters: &mut this.clusters,
                rates: &this.rates,
            };
            let ids: Vec<ClusterId> = s.clusters.ids().collect();
            // Settled now: 0 for a new run, the carried-over time for a dryer rebuilt on an
            // updated network (two-way coupling).
            let now = this.time;
            for c in ids {
                events.schedule(c, now, &mut s);
            }
            this.events = Some(events);
        }
        Ok(this)
    }

    /// The state and books ([`DryerState`]). Exact mode only: `None` in the approximate mode,
    /// whose emptying-time schedule is not part of the state.
    pub fn checkpoint(&self) -> Option<DryerState> {
        if self.events.is_some() {
            return None;
        }
        let (cluster_volumes, free) = self.clusters.books();
        Some(DryerState {
            state: self.state.clone(),
            liquid: self.liquid.clone(),
            labels: self
                .clusters
                .labels()
                .iter()
                .map(|c| c.map(|c| c.index() as u32))
                .collect(),
            cluster_volumes,
            free: free.iter().map(|c| c.index() as u32).collect(),
            liquid_total: self.liquid_total,
            time: self.time,
            steps: self.steps,
            evaporated_mass: self.evaporated_mass,
            initial_volume: self.initial_volume,
            adjustment_mass: self.adjustment_mass,
        })
    }

    /// E_c of every cluster from the current vapour field: sum over meniscus throats (liquid pore
    /// of c, gas neighbour j) of g (psi_j - 0), as the solver keeps it.
    fn compute_rates(&mut self) {
        self.solver
            .cluster_rates(&self.clusters, &self.links, &mut self.rates);
        self.total_rate = self.clusters.ids().map(|c| self.rates[c.index()]).sum();
    }

    /// The pores likely to empty in the next steps, `winner` (emptying now) first: its liquid
    /// neighbours by entry radius (it reaches them), the next pores of its cluster in draining
    /// order, then the draining pores of the clusters that empty next (`next`, by time).
    fn likely_next_pores(&self, winner: u32, next: &[(f64, u32)]) -> Vec<u32> {
        let mut wanted = self.solver.lookahead();
        if let Some(start) = self.prefetch_ramp {
            let own_steps = self
                .steps
                .saturating_sub(start)
                .min(usize::BITS as usize - 1);
            wanted = wanted.min(1usize << own_steps);
        }
        let mut likely = vec![winner];
        let mut neighbours: Vec<(f64, u32)> = self
            .links
            .adjacency
            .neighbours(winner as usize)
            .iter()
            .filter(|&&(_, q)| self.clusters.label(q as usize).is_some())
            .map(|&(t, q)| (self.net.throats[t as usize].entry_radius, q))
            .collect();
        neighbours.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let own = self
            .clusters
            .label(winner as usize)
            .into_iter()
            .flat_map(|c| self.clusters.reached_in_order(c).skip(1).take(3));
        let others = next.iter().map(|e| e.1);
        for p in neighbours.iter().map(|n| n.1).chain(own).chain(others) {
            if likely.len() >= wanted {
                break;
            }
            if !likely.contains(&p) {
                likely.push(p);
            }
        }
        likely
    }

    /// Empties the next pore. Returns `None` when no liquid is left (or, which validation rules
    /// out, no cluster evaporates).
    pub fn step(&mut self) -> Option<Result<StepRecord, DryingError>> {
        if self.clusters.count() == 0 {
            return None;
        }
        if self.events.is_some() {
            return self.step_by_events();
        }
        let rho = self.constants.liquid_density;
        // The cluster whose draining pore empties first (ties: lowest pore id), and the few that
        // follow it (the bordered solver prepares their columns together).
        let mut best: Option<(f64, u32)> = None;
        let mut next = NextPores::new(self.solver.lookahead());
        for c in self.clusters.ids() {
            let e_c = self.rates[c.index()];
            let Some((pore, _)) = self.clusters.draining(c) else {
                continue;
            };
            if e_c <= 0.0 {
                continue;
            }
            let t_c = rho * self.liquid[pore as usize] / e_c;
            next.offer(t_c, pore);
            let better = match best {
                None => true,
                Some((t, p)) => t_c < t || (t_c == t && pore < p),
            };
            if better {
                best = Some((t_c, pore));
            }
        }
        let (dt, winner) = best?;
        if self.solver.may_prefetch_for(winner) {
            let likely = self.likely_next_pores(winner, &next.entries);
            self.solver.prefetch(&likely, &self.links);
        }
        let rate = self.total_rate;
        let ids: Vec<_> = self.clusters.ids().collect();
        for c in ids {
            let e_c = self.rates[c.index()];
            let Some((pore, _)) = self.clusters.draining(c) else {
                continue;
            };
            if e_c <= 0.0 {
                continue;
            }
            let p = pore as usize;
            let old = self.liquid[p];
            let new = if pore == winner {
                0.0
            } else {
                (old - e_c * dt / rho).max(0.0)
            };
            self.liquid[p] = new;
            self.state[p] = PoreState::Partial;
            self.liquid_total -= old - new;
            self.clusters.remove_volume(c, old - new);
        }
        self.evaporated_mass += rate * dt;
        self.time += dt;
        self.steps += 1;
        self.empty_pore(winner as usize);
        if let Err(e) = self.solver.solve(&self.links) {
            return Some(Err(e.into()));
        }
        self.compute_rates();
        Some(Ok(self.record(dt, winner, rate, self.mlc_ratio())))
    }

    /// The record of the step just done: it emptied `winner` after `dt` at total rate `rate`;
    /// `mlc_ratio` as the mode computes it.
    fn record(&self, dt: f64, winner: u32, rate: f64, mlc_ratio: f64) -> StepRecord {
        StepRecord {
            step: self.steps,
            time: self.time,
            dt,
            invaded_pore: winner,
            evaporation_rate: rate,
            saturation: self.saturation(),
            clusters: self.clusters.count(),
            mlc_ratio,
        }
    }

    /// One step of the approximate mode (`events.rs`): the earliest emptying time wins (ties:
    /// lowest pore id), only the clusters whose rate or draining pore changed are settled and
    /// rescheduled.
    fn step_by_events(&mut self) -> Option<Result<StepRecord, DryingError>> {
        let mut events = self.events.take()?;
        let record = self.advance_events(&mut events);
        self.events = Some(events);
        record
    }

    fn advance_events(&mut self, events: &mut Events) -> Option<Result<StepRecord, DryingError>> {
        let rho = self.constants.liquid_density;
        let (at, winner) = events.next()?;
        let dt = (at - self.time).max(0.0);
        let rate = self.total_rate;
        let c = self
            .clusters
            .label(winner as usize)
            .expect("a scheduled pore holds liquid");
        let mut handed_back = {
            let mut s = self.liquid_state();
            events.settle(c, at, &mut s)
        };
        // What rounding left in the winner goes with it.
        let left = self.liquid[winner as usize];
        self.clusters.remove_volume(c, left);
        self.liquid_total -= rate * dt / rho + left;
        self.evaporated_mass += rate * dt;
        self.time = at;
        self.steps += 1;
        let parts = self.empty_pore(winner as usize);
        if !self.clusters.is_live(c) {
            events.forget(c);
            self.total_rate -= self.rates[c.index()];
            self.rates[c.index()] = 0.0;
        }
        for &part in &parts {
            events.start(part, at);
        }
        if let Err(e) = self.solver.solve(&self.links) {
            return Some(Err(e.into()));
        }
        let mut updates = Vec::new();
        self.solver
            .rate_updates(&self.clusters, &self.links, &mut updates);
        if self.rates.len() < self.clusters.capacity() {
            self.rates.resize(self.clusters.capacity(), 0.0);
        }
        for &(u, e_u) in &updates {
            handed_back += events.settle(u, at, &mut self.liquid_state());
            self.total_rate += e_u - self.rates[u.index()];
            self.rates[u.index()] = e_u;
            events.schedule(u, at, &mut self.liquid_state());
        }
        if self.clusters.count() == 0 {
            self.liquid_total = 0.0;
            self.total_rate = 0.0;
        } else {
            self.liquid_total += handed_back;
        }
        let largest = events.largest_volume(at, &self.liquid_view());
        let mlc_ratio = if self.liquid_total > 0.0 {
            (largest / self.liquid_total).min(1.0)
        } else {
            0.0
        };
        Some(Ok(self.record(dt, winner, rate, mlc_ratio)))
    }

    /// The liquid state as the approximate mode's schedule reads it.
    fn liquid_state(&mut self) -> LiquidState<'_> {
        LiquidState {
            liquid: &mut self.liquid,
            state: &mut self.state,
            clusters: &mut self.clusters,
            rates: &self.rates,
        }
    }

    /// Pore `k` (drained to zero) becomes gas: its liquid neighbours are reached through the
    /// shared throats, its cluster is relabelled, and its row enters the vapour system. Returns
    /// the clusters a split created.
    fn empty_pore(&mut self, k: usize) -> Vec<ClusterId> {
        let c = self
            .clusters
            .label(k)
            .expect("the pore that empties holds liquid");
        self.solver.pore_emptying(&self.clusters, &self.links, k, c);
        self.state[k] = PoreState::Empty;
        self.liquid[k] = 0.0;
        for &(t, q) in self.links.adjacency.neighbours(k) {
            let q = q as usize;
            if self.clusters.label(q).is_some() {
                let r = self.net.throats[t as usize].entry_radius;
                if r > self.rep[q] {
                    self.clusters.update_reach(q as u32, self.rep[q], r);
                    self.rep[q] = r;
                }
            }
        }
        let rep_k = self.rep[k];
        let parts =
            self.clusters
                .remove_pore(k, rep_k, &self.links.adjacency, &self.rep, &self.liquid);
        for (to, part) in &parts {
            self.solver
                .part_moved(&self.clusters, &self.links, part, c, *to);
        }
        if self.clusters.count() == 0 {
            // Dry: drop the rounding residue of the running total.
            self.liquid_total = 0.0;
        }
        self.solver.set_gas(k, &self.links);
        parts.into_iter().map(|(to, _)| to).collect()
    }

    /// The network being dried.
    pub fn network(&self) -> &DryingNetwork {
        &self.net
    }

    /// Derived constants (conductance prefactor, psi_inf, density, surface tension).
    pub fn constants(&self) -> DryingConstants {
        self.constants
    }

    /// Time since the start, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Number of pores emptied so far.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// True when no liquid is left.
    pub fn is_dry(&self) -> bool {
        self.clusters.count() == 0
    }

    /// Liquid volume / main pore volume.
    pub fn saturation(&self) -> f64 {
        self.liquid_total / self.main_volume
    }

    /// Total void volume of the main pores, m3 (the initial liquid volume).
    pub fn main_volume(&self) -> f64 {
        self.main_volume
    }

    /// Liquid volume left, m3 (running total of what was removed).
    pub fn liquid_total(&self) -> f64 {
        self.liquid_total
    }

    /// Liquid mass evaporated so far, kg: the integral of the evaporation rate over time.
    pub fn evaporated_mass(&self) -> f64 {
        self.evaporated_mass
    }

    /// Liquid mass at the start of the run, kg (the first network's main void volume full).
    pub fn initial_liquid_mass(&self) -> f64 {
        self.initial_volume * self.constants.liquid_density
    }

    /// Liquid mass the state transfers of two-way coupling booked, kg, cumulative and signed
    /// (model.md section 9): what the clamps to [0, V_void] removed (positive) or added
    /// (negative), and the liquid of clusters no new pore inherited. With it, initial =
    /// remaining + evaporated + adjustment. Zero in one-way runs.
    pub fn liquid_adjustment_mass(&self) -> f64 {
        self.adjustment_mass
    }

    /// The progress a rebuilt dryer continues from.
    pub(crate) fn progress(&self) -> Progress {
        Progress {
            time: self.time,
            steps: self.steps,
            evaporated_mass: self.evaporated_mass,
            initial_volume: self.initial_volume,
            adjustment_mass: self.adjustment_mass,
        }
    }

    /// The solver settings this dryer runs with.
    pub(crate) fn solver_options(&self) -> SolverOptions {
        self.options
    }

    /// The topology-only part of this dryer (for the dryer of an updated network).
    pub(crate) fn pattern(&self) -> &Arc<VapourPattern> {
        &self.pattern
    }

    /// Cluster label of every pore.
    pub(crate) fn cluster_labels(&self) -> &[Option<ClusterId>] {
        self.clusters.labels()
    }

    /// The draining pore of cluster `c`.
    pub(crate) fn draining_of(&self, c: ClusterId) -> Option<u32> {
        self.clusters.draining(c).map(|(p, _)| p)
    }

    /// Current total evaporation rate, kg/s (the rate of the next step).
    pub fn evaporation_rate(&self) -> f64 {
        self.total_rate
    }

    /// State of every pore.
    pub fn pore_states(&self) -> &[PoreState] {
        &self.state
    }

    /// Liquid volume of every pore, m3 (0 for gas pores). Exact mode: borrowed; approximate
    /// mode: a copy with the draining pores brought to the present (O(pores)).
    pub fn liquid_volumes(&self) -> Cow<'_, [f64]> {
        match &self.events {
            None => Cow::Borrowed(&self.liquid),
            Some(events) => Cow::Owned(events.liquid_at(self.time, &self.liquid_view())),
        }
    }

    /// The liquid state for the schedule's read-only queries (approximate mode).
    fn liquid_view(&self) -> LiquidView<'_> {
        LiquidView {
            liquid: &self.liquid,
            clusters: &self.clusters,
            rates: &self.rates,
        }
    }

    /// Cluster label of pore `p`, `None` for gas. Labels are small integers reused after a
    /// cluster disappears; they identify clusters only within one state.
    pub fn cluster_of(&self, p: usize) -> Option<u32> {
        self.clusters.label(p).map(|c| c.index() as u32)
    }

    /// Number of liquid clusters.
    pub fn cluster_count(&self) -> usize {
        self.clusters.count()
    }

    /// Draining pore of the cluster containing `p` (the moving meniscus), if `p` holds liquid.
    pub fn draining_pore_of(&self, p: usize) -> Option<u32> {
        self.clusters
            .label(p)
            .and_then(|c| self.clusters.draining(c))
            .map(|(q, _)| q)
    }

    /// Representative entry radius of every pore, m (0 for pores not reached by gas).
    pub fn representative_radii(&self) -> &[f64] {
        &self.rep
    }

    /// Gauge liquid pressure of every pore, Pa: -sigma / r_ce* of its cluster (r_ce* = the
    /// draining pore's representative radius) for liquid pores, full or partial; 0 for gas.
    pub fn liquid_pressures(&self) -> Vec<f64> {
        let sigma = self.constants.surface_tension;
        let mut per_cluster = vec![0.0; self.clusters.capacity()];
        for c in self.clusters.ids() {
            if let Some((_, r)) = self.clusters.draining(c) {
                per_cluster[c.index()] = -sigma / r;
            }
        }
        self.clusters
            .labels()
            .iter()
            .map(|&c| c.map_or(0.0, |c| per_cluster[c.index()]))
            .collect()
    }

    /// Evaporation rate E_c of the cluster containing `p`, kg/s (0 for gas pores).
    pub fn cluster_rate_of(&self, p: usize) -> f64 {
        self.clusters
            .label(p)
            .map_or(0.0, |c| self.rates[c.index()])
    }

    /// Liquid volume of the cluster containing `p`, m3, and its number of pores.
    pub fn cluster_volume_of(&self, p: usize) -> Option<(f64, usize)> {
        self.clusters
            .label(p)
            .map(|c| (self.cluster_volume(c), self.clusters.size(c)))
    }

    /// Liquid volume of live cluster `c` now, m3.
    fn cluster_volume(&self, c: ClusterId) -> f64 {
        match &self.events {
            None => self.clusters.volume(c),
            Some(events) => events.volume(c, self.time, &self.liquid_view()),
        }
    }

    /// Volume of the largest cluster / total liquid volume (0 once dry). Both volumes are sums of
    /// the per-cluster running totals, so a single cluster gives exactly 1.
    pub fn mlc_ratio(&self) -> f64 {
        let (mut largest, mut total) = (0.0f64, 0.0);
        for c in self.clusters.ids() {
            let v = self.cluster_volume(c);
            largest = largest.max(v);
            total += v;
        }
        if total > 0.0 {
            largest / total
        } else {
            0.0
        }
    }

    /// psi = phi - phi* of pore `p` in the current vapour field (0 for liquid pores).
    pub fn psi(&self, p: usize) -> f64 {
        self.solver.psi(p)
    }

    /// (incrementally kept E_c, E_c from a pass over every throat) of every live cluster, by
    /// cluster id: the reference the bordered solver's rate bookkeeping is tested against.
    #[cfg(test)]
    pub(crate) fn rates_against_reference(&self) -> Vec<(f64, f64)> {
        let mut reference = Vec::new();
        super::diffusion::rates_by_throat_pass(
            |p| self.solver.psi(p),
            &self.clusters,
            &self.links,
            &mut reference,
        );
        self.clusters
            .ids()
            .map(|c| (self.rates[c.index()], reference[c.index()]))
            .collect()
    }

    /// Counters of the linear solver.
    pub fn solver_stats(&self) -> SolverStats {
        self.solver.stats()
    }
}

/// The pores with the smallest times to empty, in order (ties: lowest pore id), at most
/// `capacity` of them (the solver's lookahead): the likely next invaded pores.
struct NextPores {
    entries: Vec<(f64, u32)>,
    capacity: usize,
}

impl NextPores {
    fn new(capacity: usize) -> Self {
        Self {
            entries: Vec::with_capacity(capacity + 1),
            capacity,
        }
    }

    fn offer(&mut self, t: f64, pore: u32) {
        let before = |a: &(f64, u32)| a.0 < t || (a.0 == t && a.1 < pore);
        let at = self.entries.partition_point(before);
        if at < self.capacity {
            self.entries.insert(at, (t, pore));
            self.entries.truncate(self.capacity);
        }
    }
}
