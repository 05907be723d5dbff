//! Tests of the drying algorithm: conservation, an analytic limit, agreement with a brute-force
//! re-implementation, tie rules, the area switch, and determinism.

use super::diffusion::SolverOptions;
use super::synthetic::{lattice, random_graph, LatticeSpec};
use super::*;
use run_config::{DryingConfig, LinearSolver, MassExchangeArea};

/// Independent, deliberately simple re-implementation: clusters, representative radii and the
/// vapour field are recomputed from scratch every step; the diffusion system is solved densely
/// (nalgebra LU) over the gas pores only.
mod brute {
    use super::super::network::{DryingNetwork, Region};
    use run_config::{DryingConfig, MassExchangeArea};

    pub struct BruteDryer {
        pub net: DryingNetwork,
        pub gas: Vec<bool>,
        pub liquid: Vec<f64>,
        g: Vec<f64>,
        psi_inf: f64,
        rho: f64,
    }

    pub struct BruteStep {
        pub invaded: u32,
        pub dt: f64,
        pub rate: f64,
    }

    impl BruteDryer {
        pub fn new(net: DryingNetwork, cfg: &DryingConfig) -> Self {
            let t_k = cfg.temperature_c + 273.15;
            let k =
                cfg.vapour_diffusivity_m2_s * cfg.pressure_pa * cfg.vapour_molar_mass_kg_per_kmol
                    / (cfg.gas_constant_j_per_kmol_k * t_k);
            let g = net
                .throats
                .iter()
                .map(|t| {
                    let a = match cfg.mass_exchange_area {
                        MassExchangeArea::Facet => t.facet_area,
                        MassExchangeArea::Void => t.void_area,
                    };
                    k * a / t.length.max(cfg.min_throat_length_m)
                })
                .collect();
            let psi_inf = (cfg.pressure_pa - cfg.ambient_vapour_pressure_pa).ln()
                - (cfg.pressure_pa - cfg.saturation_vapour_pressure_pa).ln();
            let gas = net
                .pores
                .iter()
                .map(|p| p.region == Region::BoundaryLayer)
                .collect();
            let liquid = net
                .pores
                .iter()
                .map(super::network::DryingPore::initial_liquid)
                .collect();
            Self {
                net,
                gas,
                liquid,
                g,
                psi_inf,
                rho: cfg.liquid_density_kg_m3,
            }
        }

        /// Connected components of liquid pores, labelled 0.. in order of their lowest pore.
        pub fn components(net: &DryingNetwork, liquid: &[bool]) -> Vec<Option<usize>> {
            let n = net.pores.len();
            let mut label = vec![None; n];
            let mut next = 0;
            for s in 0..n {
                if !liquid[s] || label[s].is_some() {
                    continue;
                }
                label[s] = Some(next);
                let mut stack = vec![s];
                while let Some(p) = stack.pop() {
                    for t in &net.throats {
                        let [a, b] = t.pores;
                        let q = if a as usize == p {
                            b as usize
                        } else if b as usize == p {
                            a as usize
                        } else {
                            continue;
                        };
                        if liquid[q] && label[q].is_none() {
                            label[q] = Some(next);
                            stack.push(q);
                        }
                    }
                }
                next += 1;
            }
            label
        }

        pub fn psi(&self) -> Vec<f64> {
            let n = self.net.pores.len();
            let unknown: Vec<usize> = (0..n)
                .filter(|&p| self.gas[p] && !self.net.pores[p].ambient)
                .collect();
            let mut index = vec![None; n];
            for (i, &p) in unknown.iter().enumerate() {
                index[p] = Some(i);
            }
            let m = unknown.len();
            let mut a = nalgebra::DMatrix::<f64>::zeros(m, m);
            let mut b = nalgebra::DVector::<f64>::zeros(m);
            for (t, th) in self.net.throats.iter().enumerate() {
                let [p, q] = th.pores;
                for (i, j) in [(p as usize, q as usize), (q as usize, p as usize)] {
                    let Some(ii) = index[i] else {
                        continue;
                    };
                    a[(ii, ii)] += self.g[t];
                    if let Some(jj) = index[j] {
                        a[(ii, jj)] -= self.g[t];
                    } else if self.net.pores[j].ambient {
                        b[ii] += self.g[t] * self.psi_inf;
                    }
                }
            }
            let x = a.lu().solve(&b).expect("gas system is regular");
            (0..n)
                .map(|p| {
                    if self.net.pores[p].ambient {
                        self.psi_inf
                    } else {
                        index[p].map_or(0.0, |i| x[i])
                    }
                })
                .collect()
        }

        pub fn step(&mut self) -> Option<BruteStep> {
            let n = self.net.pores.len();
            let liquid_mask: Vec<bool> = (0..n).map(|p| !self.gas[p]).collect();
            let comp = Self::components(&self.net, &liquid_mask);
            let n_comp = comp.iter().flatten().max().map(|m| m + 1)?;
            let mut rep = vec![0.0f64; n];
            for th in &self.net.throats {
                let [a, b] = th.pores;
                for (p, q) in [(a as usize, b as usize), (b as usize, a as usize)] {
                    if liquid_mask[p] && self.gas[q] {
                        rep[p] = rep[p].max(th.entry_radius);
                    }
                }
            }
            // Draining pore per component: largest rep, then lowest id.
            let mut drain: Vec<Option<usize>> = vec![None; n_comp];
            for p in 0..n {
                if let Some(c) = comp[p] {
                    if rep[p] > 0.0 {
                        let better = match drain[c] {
                            None => true,
                            Some(d) => rep[p] > rep[d],
                        };
                        if better {
                            drain[c] = Some(p);
                        }
                    }
                }
            }
            let psi = self.psi();
            let mut rate = vec![0.0; n_comp];
            for (t, th) in self.net.throats.iter().enumerate() {
                let [a, b] = th.pores;
                for (p, q) in [(a as usize, b as usize), (b as usize, a as usize)] {
                    if let Some(c) = comp[p] {
                        if self.gas[q] {
                            rate[c] += self.g[t] * psi[q];
                        }
                    }
                }
            }
            let mut best: Option<(f64, usize)> = None;
            for c in 0..n_comp {
                let (Some(d), true) = (drain[c], rate[c] > 0.0) else {
                    continue;
                };
                let t = self.rho * self.liquid[d] / rate[c];
                if best.is_none_or(|(bt, bp)| t < bt || (t == bt && d < bp)) {
                    best = Some((t, d));
                }
            }
            let (dt, winner) = best?;
            for c in 0..n_comp {
                let (Some(d), true) = (drain[c], rate[c] > 0.0) else {
                    continue;
                };
                self.liquid[d] = if d == winner {
                    0.0
                } else {
                    (self.liquid[d] - rate[c] * dt / self.rho).max(0.0)
                };
            }
            self.gas[winner] = true;
            Some(BruteStep {
                invaded: winner as u32,
                dt,
                rate: rate.iter().sum(),
            })
        }
    }
}

fn cfg(solver: LinearSolver) -> DryingConfig {
    DryingConfig {
        linear_solver: solver,
        ..DryingConfig::default()
    }
}

/// A config and the solver options a dryer runs with.
#[derive(Clone, Debug)]
struct Setting {
    cfg: DryingConfig,
    options: SolverOptions,
}

impl Setting {
    /// `cfg` with the options production derives from it.
    fn new(cfg: DryingConfig) -> Self {
        Self {
            options: SolverOptions::from_config(&cfg),
            cfg,
        }
    }

    /// The bordered solver also tries the nested-dissection order at every restart, whatever
    /// the size (production: gas regions of 20 000 rows and more), and keeps the better one.
    fn dissecting(mut self) -> Self {
        self.options.dissection_min_rows = 1;
        self
    }

    /// The approximate mode solves balls from 200 pores up, whatever their share of the gas
    /// pores (production: 8 000 pores up, at most a quarter of them), so small networks take
    /// that path too.
    fn small_balls(mut self) -> Self {
        self.options.balls.first = 200;
        self.options.balls.share = 1.0;
        self
    }

    /// The approximate mode builds a new multigrid hierarchy at (nearly) every refresh, as
    /// before session 7 (production: reused until the gas region grew by `REUSE_SHARE`).
    fn hierarchy_per_refresh(mut self) -> Self {
        self.options.hierarchy_reuse = 0.0;
        self
    }

    fn dryer(&self, net: DryingNetwork) -> Dryer {
        Dryer::with_options(net, &self.cfg, self.options).unwrap()
    }
}

/// Every solver as production runs it, and the bordered one comparing both orders at every
/// restart: with the default cap, with a small border so it refactorises often, and uncapped
/// (the border grows until the cost model restarts it).
fn all_solvers() -> Vec<Setting> {
    let bordered = |border_size| {
        Setting::new(DryingConfig {
            border_size,
            ..cfg(LinearSolver::Bordered)
        })
    };
    vec![
        Setting::new(cfg(LinearSolver::Direct)),
        Setting::new(cfg(LinearSolver::Bordered)),
        Setting::new(cfg(LinearSolver::Bordered)).dissecting(),
        bordered(5).dissecting(),
        bordered(usize::MAX).dissecting(),
    ]
}

/// The bordered solver's incrementally kept cluster rates (module `rates`: per-cluster sums
/// updated when pores empty and clusters split) equal a plain pass over every throat with psi
/// read from the solver, for every cluster at every step, on networks that split into many
/// clusters, with small, default and uncapped borders.
#[test]
fn drying_incremental_cluster_rates_match_a_full_pass() {
    let nets = [
        lattice(&LatticeSpec::cube(6, 6, 4, 5)),
        random_graph(120, 3, 10, 6, 7),
        random_graph(150, 2, 0, 4, 3),
    ];
    let mut max_clusters = 0;
    for net in nets {
        for border_size in [3, 64, usize::MAX] {
            let setting = Setting::new(DryingConfig {
                border_size,
                ..cfg(LinearSolver::Bordered)
            })
            .dissecting();
            let mut d = setting.dryer(net.clone());
            let mut step = 0;
            loop {
                let pairs = d.rates_against_reference();
                let total: f64 = pairs.iter().map(|p| p.1.abs()).sum();
                for (k, &(fast, reference)) in pairs.iter().enumerate() {
                    assert!(
                        (fast - reference).abs() <= 1e-11 * total,
                        "border {border_size} step {step} cluster #{k}: {fast} vs {reference}"
                    );
                }
                max_clusters = max_clusters.max(pairs.len());
                match d.step() {
                    None => break,
                    Some(r) => r.unwrap(),
                };
                step += 1;
            }
            assert!(d.is_dry());
        }
    }
    assert!(max_clusters >= 5, "the networks must split: {max_clusters}");
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(f64::MIN_POSITIVE)
}

/// Checks that the dryer's labels partition the liquid pores exactly like a fresh
/// connected-components labelling of its own pore states.
fn assert_labels_match_components(d: &Dryer, step: usize) {
    let net = d.network();
    let liquid: Vec<bool> = d
        .pore_states()
        .iter()
        .map(|s| *s != PoreState::Empty)
        .collect();
    let fresh = brute::BruteDryer::components(net, &liquid);
    let n_fresh = fresh.iter().flatten().max().map_or(0, |m| m + 1);
    assert_eq!(d.cluster_count(), n_fresh, "cluster count at step {step}");
    let mut map: std::collections::HashMap<u32, usize> = Default::default();
    let mut back: std::collections::HashMap<usize, u32> = Default::default();
    for (p, &fresh_p) in fresh.iter().enumerate() {
        match (d.cluster_of(p), fresh_p) {
            (None, None) => {}
            (Some(a), Some(b)) => {
                assert_eq!(*map.entry(a).or_insert(b), b, "pore {p} step {step}");
                assert_eq!(*back.entry(b).or_insert(a), a, "pore {p} step {step}");
            }
            other => panic!("pore {p} step {step}: label {other:?}"),
        }
    }
}

fn compare_with_brute(net: DryingNetwork, setting: &Setting) -> usize {
    let mut fast = setting.dryer(net.clone());
    let mut slow = brute::BruteDryer::new(net, &setting.cfg);
    let mut steps = 0;
    loop {
        let a = fast.step().map(|r| r.unwrap());
        let b = slow.step();
        match (a, b) {
            (None, None) => break,
            (Some(a), Some(b)) => {
                steps += 1;
                assert_eq!(a.invaded_pore, b.invaded, "invaded pore at step {steps}");
                assert!(rel(a.evaporation_rate, b.rate) < 1e-9, "rate step {steps}");
                assert!(
                    (a.dt - b.dt).abs() <= 1e-9 * a.dt.max(b.dt) + 1e-300,
                    "dt step {steps}: {} vs {}",
                    a.dt,
                    b.dt
                );
                for (p, (&x, &y)) in fast.liquid_volumes().iter().zip(&slow.liquid).enumerate() {
                    assert!(
                        (x - y).abs() <= 1e-9 * fast.main_volume(),
                        "liquid of pore {p} at step {steps}"
                    );
                }
                assert_labels_match_components(&fast, steps);
                // The whole vapour field, front and interior (the bordered solver computes
                // interior rows on demand only).
                let psi = slow.psi();
                let scale = psi.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                for (p, &y) in psi.iter().enumerate() {
                    let x = fast.psi(p);
                    assert!(
                        (x - y).abs() <= 1e-9 * scale,
                        "psi of pore {p} at step {steps}: {x} vs {y}"
                    );
                }
            }
            (a, b) => panic!(
                "step {steps}: fast {:?} brute {:?}",
                a.map(|r| r.invaded_pore),
                b.map(|s| s.invaded)
            ),
        }
    }
    assert!(fast.is_dry());
    steps
}

#[test]
fn drying_matches_brute_force_on_random_graphs() {
    for seed in 0..6u64 {
        let net = random_graph(60, 4, 30, 5, seed);
        for setting in all_solvers() {
            let steps = compare_with_brute(net.clone(), &setting);
            assert_eq!(steps, 60);
        }
    }
}

#[test]
fn drying_matches_brute_force_on_lattice_with_bl_slab() {
    let net = lattice(&LatticeSpec::cube(4, 5, 3, 11));
    for setting in all_solvers() {
        let steps = compare_with_brute(net.clone(), &setting);
        assert_eq!(steps, 4 * 4 * 5);
    }
    // Tree-like graphs split often: many clusters.
    let tree = random_graph(80, 2, 0, 3, 99);
    for setting in all_solvers() {
        compare_with_brute(tree.clone(), &setting);
    }
}

/// At each restart the bordered solver keeps AMD's or the nested-dissection factor, whichever
/// has fewer entries on the front rows' paths (here compared at every size). On this tree-like
/// graph both are taken, and the run still matches the brute force at every step; under the
/// production rule (dissection from 20 000 rows on) this small network takes AMD only.
#[test]
fn drying_matches_brute_force_with_either_ordering() {
    let tree = random_graph(80, 2, 0, 3, 99);
    let production = Setting::new(DryingConfig {
        border_size: usize::MAX,
        ..cfg(LinearSolver::Bordered)
    });
    let setting = production.clone().dissecting();
    compare_with_brute(tree.clone(), &setting);
    let mut dryer = setting.dryer(tree.clone());
    while let Some(r) = dryer.step() {
        r.unwrap();
    }
    let stats = dryer.solver_stats();
    assert!(
        stats.dissection_orderings > 0 && stats.dissection_orderings < stats.factorizations,
        "{stats:?}"
    );
    let mut dryer = production.dryer(tree);
    while let Some(r) = dryer.step() {
        r.unwrap();
    }
    assert_eq!(dryer.solver_stats().dissection_orderings, 0);
}

/// The bordered solver solves some border columns ahead, in batches, for the pores expected to
/// empty next. In test builds every such column is compared bit for bit with its own solve when
/// it is used (diffusion.rs); this checks that the path is taken, and that the columns that
/// need a solve mostly come from a batch.
#[test]
fn drying_uses_prefetched_border_columns() {
    let net = lattice(&LatticeSpec::cube(8, 8, 6, 7));
    let setting = Setting::new(DryingConfig {
        border_size: usize::MAX,
        ..cfg(LinearSolver::Bordered)
    })
    .dissecting();
    let mut dryer = setting.dryer(net);
    while let Some(r) = dryer.step() {
        r.unwrap();
    }
    let stats = dryer.solver_stats();
    assert!(stats.prefetched_columns > 0, "{stats:?}");
    // Solves with the factor: restarts and batches, fewer than the columns they served.
    assert!(
        stats.factor_solves < stats.factorizations + stats.prefetched_columns,
        "{stats:?}"
    );
    // Every column used came from a batch; the batches solved at most MAX_BATCH each.
    assert!(stats.batch_columns >= stats.prefetched_columns, "{stats:?}");
    assert!(
        stats.batch_columns <= super::diffusion::MAX_BATCH as u64 * stats.factor_solves,
        "{stats:?}"
    );
}

#[test]
fn drying_conserves_liquid_mass_every_step() {
    let net = lattice(&LatticeSpec::cube(6, 6, 4, 5));
    let c = DryingConfig::default();
    let rho = c.liquid_density_kg_m3;
    let mut d = Dryer::new(net, &c).unwrap();
    let v0 = d.main_volume();
    let mut integral = 0.0;
    let mut steps = 0;
    while let Some(r) = d.step() {
        let r = r.unwrap();
        steps += 1;
        integral += r.evaporation_rate * r.dt;
        let remaining: f64 = d.liquid_volumes().iter().sum();
        let err = (v0 - remaining - integral / rho).abs() / v0;
        assert!(err <= 1e-9, "step {steps}: relative mass error {err:e}");
        assert!((d.evaporated_mass() - integral).abs() <= 1e-12 * integral);
        assert!((d.saturation() - remaining / v0).abs() <= 1e-9);
    }
    assert_eq!(steps, 6 * 6 * 6);
    assert!(d.liquid_volumes().iter().all(|&v| v == 0.0));
}

/// Main pore 0 is the only one touching the gas escape, a straight chain of `n_chain` gas pores
/// (the last ambient) with equal area and length. Side pores 1..=k hang on pore 0 and each has a
/// dead-end gas pore with a larger entry radius, so they drain first while pore 0's meniscus
/// stays put: the rate must stay at the closed-form Stefan flux
/// E = delta_v p M_v / (R T) * A / (N L) * ln((p - p_v,inf) / (p - p_v*)) throughout.
fn chain_network(k: usize, n_chain: usize, area: f64, length: f64) -> DryingNetwork {
    let mut pores = Vec::new();
    let mut throats = Vec::new();
    let throat = |a: usize, b: usize, r: f64| DryingThroat {
        pores: [a as u32, b as u32],
        entry_radius: r,
        facet_area: area,
        void_area: 0.5 * area,
        length,
    };
    let main = |v: f64, z: f64| DryingPore {
        volume: v,
        position: [0.0, 0.0, z],
        region: Region::Main,
        ambient: false,
    };
    pores.push(main(2.0e-11, 0.0));
    for i in 1..=k {
        pores.push(main(1.0e-11 * (1.0 + 0.1 * i as f64), -(i as f64) * length));
    }
    // Dead-end gas pores.
    for i in 1..=k {
        pores.push(DryingPore {
            volume: 1e-11,
            position: [length, 0.0, -(i as f64) * length],
            region: Region::BoundaryLayer,
            ambient: false,
        });
        throats.push(throat(i, k + i, 5.0e-5 + 1e-7 * i as f64));
        throats.push(throat(0, i, 0.5e-6));
    }
    // The chain.
    let first = pores.len();
    for c in 0..n_chain {
        pores.push(DryingPore {
            volume: 1e-11,
            position: [0.0, 0.0, (c + 1) as f64 * length],
            region: Region::BoundaryLayer,
            ambient: c + 1 == n_chain,
        });
    }
    throats.push(throat(0, first, 1.0e-6));
    for c in 1..n_chain {
        throats.push(throat(first + c - 1, first + c, 1.0e-6));
    }
    DryingNetwork {
        pores,
        throats,
        height: length,
    }
}

#[test]
fn drying_chain_reproduces_stefan_flux_and_constant_rate() {
    let (k, n_chain, area, length) = (5, 7, 4.0e-8, 2.5e-4);
    for setting in all_solvers() {
        let c = &setting.cfg;
        let net = chain_network(k, n_chain, area, length);
        let total_volume: f64 = net
            .pores
            .iter()
            .filter(|p| p.region == Region::Main)
            .map(|p| p.volume)
            .sum();
        let t_k = c.temperature_c + 273.15;
        let stefan = c.vapour_diffusivity_m2_s * c.pressure_pa * c.vapour_molar_mass_kg_per_kmol
            / (c.gas_constant_j_per_kmol_k * t_k)
            * area
            / (n_chain as f64 * length)
            * ((c.pressure_pa - c.ambient_vapour_pressure_pa)
                / (c.pressure_pa - c.saturation_vapour_pressure_pa))
                .ln();
        let mut d = setting.dryer(net);
        assert!(rel(d.evaporation_rate(), stefan) < 1e-9);
        let mut order = Vec::new();
        while let Some(r) = d.step() {
            let r = r.unwrap();
            assert!(
                rel(r.evaporation_rate, stefan) < 1e-9,
                "step {}: {} vs {}",
                r.step,
                r.evaporation_rate,
                stefan
            );
            assert_eq!(r.clusters, usize::from(r.invaded_pore != 0));
            order.push(r.invaded_pore);
        }
        // Largest dead-end radius first, pore 0 (the surface meniscus) last.
        assert_eq!(order, vec![5, 4, 3, 2, 1, 0]);
        let expected_time = c.liquid_density_kg_m3 * total_volume / stefan;
        assert!(rel(d.time(), expected_time) < 1e-9);
    }
}

#[test]
fn drying_tie_rules_pick_lowest_pore_id() {
    // Two main pores joined to each other and to one ambient pore by identical throats: equal
    // representative radii in one cluster, so pore 0 drains first.
    let pore = |region, ambient| DryingPore {
        volume: 1e-11,
        position: [0.0; 3],
        region,
        ambient,
    };
    let th = |a: u32, b: u32| DryingThroat {
        pores: [a, b],
        entry_radius: 1e-5,
        facet_area: 1e-8,
        void_area: 5e-9,
        length: 1e-4,
    };
    let net = DryingNetwork {
        pores: vec![
            pore(Region::Main, false),
            pore(Region::Main, false),
            pore(Region::BoundaryLayer, true),
        ],
        throats: vec![th(1, 2), th(0, 2), th(0, 1)],
        height: 1e-4,
    };
    let mut d = Dryer::new(net.clone(), &DryingConfig::default()).unwrap();
    assert_eq!(d.draining_pore_of(1), Some(0));
    assert_eq!(d.step().unwrap().unwrap().invaded_pore, 0);
    // Without the 0-1 throat: two clusters with exactly equal t_c; the lowest id wins.
    let mut net2 = net;
    net2.throats.pop();
    let mut d = Dryer::new(net2, &DryingConfig::default()).unwrap();
    assert_eq!(d.cluster_count(), 2);
    let r = d.step().unwrap().unwrap();
    assert_eq!(r.invaded_pore, 0);
    // Pore 1 lost exactly as much as pore 0 had: it is partial with (almost) nothing left.
    assert_eq!(d.pore_states()[1], PoreState::Partial);
    assert_eq!(d.step().unwrap().unwrap().invaded_pore, 1);
    assert!(d.step().is_none());
}

#[test]
fn drying_void_area_switch_scales_conductances() {
    // Every void area is half its facet area: the psi field is unchanged, rates halve and
    // times double, and the invasion order is the same.
    let net = chain_network(3, 4, 4.0e-8, 2.0e-4);
    let facet = DryingConfig::default();
    let void = DryingConfig {
        mass_exchange_area: MassExchangeArea::Void,
        ..DryingConfig::default()
    };
    let mut a = Dryer::new(net.clone(), &facet).unwrap();
    let mut b = Dryer::new(net, &void).unwrap();
    while let (Some(x), Some(y)) = (a.step(), b.step()) {
        let (x, y) = (x.unwrap(), y.unwrap());
        assert_eq!(x.invaded_pore, y.invaded_pore);
        assert!(rel(x.evaporation_rate, 2.0 * y.evaporation_rate) < 1e-12);
        assert!(rel(2.0 * x.time, y.time) < 1e-12);
    }
    assert!(a.is_dry() && b.is_dry());
}

#[test]
fn drying_is_bit_identical_between_runs_and_solvers_agree() {
    let net = lattice(&LatticeSpec::cube(5, 5, 3, 21));
    let run = |setting: &Setting| {
        let mut d = setting.dryer(net.clone());
        let mut out = Vec::new();
        while let Some(r) = d.step() {
            let r = r.unwrap();
            out.push((
                r.invaded_pore,
                r.time.to_bits(),
                r.evaporation_rate.to_bits(),
                r.saturation.to_bits(),
                r.mlc_ratio.to_bits(),
                r.clusters,
            ));
        }
        (out, d.time())
    };
    let solvers = all_solvers();
    for s in &solvers {
        let (a, ta) = run(s);
        let (b, tb) = run(s);
        assert_eq!(a, b);
        assert_eq!(ta.to_bits(), tb.to_bits());
    }
    let (a, ta) = run(&Setting::new(DryingConfig::default()));
    let (c, tc) = run(&Setting::new(cfg(LinearSolver::Direct)));
    let order =
        |v: &Vec<(u32, u64, u64, u64, u64, usize)>| v.iter().map(|x| x.0).collect::<Vec<_>>();
    assert_eq!(order(&a), order(&c));
    assert!(rel(ta, tc) < 1e-9);
}

#[test]
fn drying_pressures_mlc_and_profiles_are_consistent() {
    let net = lattice(&LatticeSpec::cube(5, 6, 3, 3));
    let c = DryingConfig::default();
    let mut d = Dryer::new(net.clone(), &c).unwrap();
    let slices = Slices::bottom_up(&net, 6);
    // Every main pore in exactly one slice; slices ordered bottom-up.
    let mut all: Vec<u32> = slices.pores.iter().flatten().copied().collect();
    all.sort_unstable();
    assert_eq!(all, (0..150).collect::<Vec<u32>>());
    assert!(slices.pores.len() >= 5 && slices.pores.len() <= 6);
    assert!(slices.height.windows(2).all(|w| w[0] < w[1]));
    let mut rec = ProfileRecorder::deciles();
    assert!((d.mlc_ratio() - 1.0).abs() < 1e-12);
    while let Some(r) = d.step() {
        let r = r.unwrap();
        rec.observe(r.saturation, r.time, &slices, &d.liquid_volumes());
        assert!(
            r.mlc_ratio > 0.0 && r.mlc_ratio <= 1.0 + 1e-12 || r.clusters == 0,
            "{r:?}"
        );
        let p = d.liquid_pressures();
        for (i, s) in d.pore_states().iter().enumerate() {
            match s {
                PoreState::Empty => assert_eq!(p[i], 0.0),
                _ => {
                    let e = d.draining_pore_of(i).unwrap() as usize;
                    let r_star = d.representative_radii()[e];
                    assert_eq!(p[i], -c.surface_tension_n_m / r_star);
                    // The draining pore has the largest radius of its cluster.
                    assert!(d.representative_radii()[i] <= r_star);
                }
            }
        }
        // Volume-weighted mean of slice saturations is the network saturation.
        let s = slices.saturation(&d.liquid_volumes());
        let vol: f64 = slices.volume.iter().sum();
        let mean: f64 = s
            .iter()
            .zip(&slices.volume)
            .map(|(a, b)| a * b)
            .sum::<f64>()
            / vol;
        assert!((mean - r.saturation).abs() < 1e-9);
    }
    assert_eq!(rec.profiles.len(), 9);
    assert!(rec.profiles.windows(2).all(|w| w[0].time <= w[1].time));
}

#[test]
fn drying_rejects_bad_networks_by_name() {
    let reject = |net: DryingNetwork, cfg: &DryingConfig| match Dryer::new(net, cfg) {
        Err(DryingError::Network(e)) => e,
        Err(e) => panic!("not a network error: {e}"),
        Ok(_) => panic!("accepted"),
    };
    let mut net = lattice(&LatticeSpec::cube(2, 2, 1, 1));
    net.throats[3].entry_radius = -1.0;
    let err = reject(net, &DryingConfig::default());
    assert_eq!(
        err,
        InvalidNetwork::ThroatValue {
            throat: 3,
            quantity: ThroatQuantity::EntryRadius,
            value: -1.0
        }
    );
    assert_eq!(
        err.to_string(),
        "throat 3: entry radius must be finite and > 0, got -1"
    );
    let mut net = lattice(&LatticeSpec::cube(2, 2, 1, 1));
    for p in &mut net.pores {
        p.ambient = false;
    }
    let err = reject(net, &DryingConfig::default());
    assert_eq!(err, InvalidNetwork::NoAmbientPore { pore: 0 });
    assert!(err.to_string().contains("ambient"), "{err}");
    let mut net = lattice(&LatticeSpec::cube(2, 2, 1, 1));
    net.throats[1].void_area = 0.0;
    let void = DryingConfig {
        mass_exchange_area: MassExchangeArea::Void,
        ..DryingConfig::default()
    };
    let err = reject(net, &void);
    assert!(
        matches!(err, InvalidNetwork::MassExchangeArea { throat: 1, .. }),
        "{err}"
    );
}

mod approximate;
