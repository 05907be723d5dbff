//! Tests of the approximate mode (`[drying] mode = "approximate"`): the exact limit at tolerance
//! 0, mass balance at every step, determinism, and an error that shrinks with the tolerance.

use super::{compare_with_brute, rel, Setting};
use crate::drying::synthetic::{lattice, random_graph, LatticeSpec};
use crate::drying::{DryingNetwork, SolverStats, StepRecord};
use run_config::{DryingConfig, DryingMode};

fn approximate(tolerance: f64) -> DryingConfig {
    DryingConfig {
        mode: DryingMode::Approximate,
        tolerance,
        ..DryingConfig::default()
    }
}

fn dry(net: &DryingNetwork, cfg: &DryingConfig) -> Vec<StepRecord> {
    dry_with(net, &Setting::new(cfg.clone())).0
}

/// A whole drying with `setting`: the records and the solver's counters.
fn dry_with(net: &DryingNetwork, setting: &Setting) -> (Vec<StepRecord>, SolverStats) {
    let mut d = setting.dryer(net.clone());
    let mut out = Vec::new();
    while let Some(r) = d.step() {
        out.push(r.unwrap());
    }
    assert!(d.is_dry());
    (out, d.solver_stats())
}

/// With tolerance 0 every step refreshes the field: the brute-force re-implementation's steps,
/// rates, liquid, clusters and vapour field, step for step.
#[test]
fn approximate_with_tolerance_zero_matches_brute_force() {
    let setting = Setting::new(approximate(0.0));
    for seed in 0..4u64 {
        let net = random_graph(60, 4, 30, 5, seed);
        assert_eq!(compare_with_brute(net, &setting), 60);
    }
    compare_with_brute(lattice(&LatticeSpec::cube(4, 5, 3, 11)), &setting);
    // Tree-like: many splits.
    compare_with_brute(random_graph(80, 2, 0, 3, 99), &setting);
}

/// Tolerance 0 against the exact mode on a lattice with a boundary-layer slab: the same pore
/// at every step, times and rates to solver precision.
#[test]
fn approximate_with_tolerance_zero_equals_exact_step_for_step() {
    let net = lattice(&LatticeSpec::cube(9, 9, 5, 17));
    let exact = dry(&net, &DryingConfig::default());
    let approx = dry(&net, &approximate(0.0));
    assert_eq!(exact.len(), approx.len());
    for (k, (e, a)) in exact.iter().zip(&approx).enumerate() {
        assert_eq!(e.invaded_pore, a.invaded_pore, "step {k}");
        assert!(rel(e.time, a.time) < 1e-9, "time at step {k}");
        assert!(
            rel(e.evaporation_rate, a.evaporation_rate) < 1e-9,
            "rate at step {k}"
        );
        assert!((e.saturation - a.saturation).abs() < 1e-12, "S at step {k}");
        assert!((e.mlc_ratio - a.mlc_ratio).abs() < 1e-9, "MLC at step {k}");
        assert_eq!(e.clusters, a.clusters, "clusters at step {k}");
    }
}

/// Liquid left in the pores (a fresh sum) plus the evaporated mass equals the initial liquid to
/// 1e-9 at every step, for loose and tight tolerances, with and without ball solves, and on a
/// network that splits often.
#[test]
fn approximate_conserves_liquid_mass_every_step() {
    let nets = [
        lattice(&LatticeSpec::cube(8, 8, 5, 3)),
        random_graph(150, 2, 0, 4, 3),
    ];
    for net in nets {
        let settings = [0.3, 1e-2, 1e-4].into_iter().flat_map(|tolerance| {
            let setting = Setting::new(approximate(tolerance));
            [setting.clone(), setting.small_balls()]
        });
        for setting in settings {
            let (cfg, tolerance) = (&setting.cfg, setting.cfg.tolerance);
            let rho = cfg.liquid_density_kg_m3;
            let mut d = setting.dryer(net.clone());
            let v0 = d.main_volume();
            let mut integral = 0.0;
            let mut steps = 0;
            while let Some(r) = d.step() {
                let r = r.unwrap();
                steps += 1;
                integral += r.evaporation_rate * r.dt;
                let liquid = d.liquid_volumes();
                assert!(liquid.iter().all(|&v| v >= 0.0), "step {steps}");
                let remaining: f64 = liquid.iter().sum();
                let err = (v0 - remaining - d.evaporated_mass() / rho).abs() / v0;
                assert!(
                    err <= 1e-9,
                    "tol {tolerance} step {steps}: mass error {err:e}"
                );
                assert!(
                    (d.evaporated_mass() - integral).abs() <= 1e-9 * integral,
                    "tol {tolerance} step {steps}"
                );
                assert!(
                    (d.saturation() - remaining / v0).abs() <= 1e-9,
                    "tol {tolerance} step {steps}: S {} vs {}",
                    d.saturation(),
                    remaining / v0
                );
            }
            assert!(d.liquid_volumes().iter().all(|&v| v == 0.0));
        }
    }
}

/// Same config, same network: bit-identical records.
#[test]
fn approximate_is_bit_identical_between_runs() {
    let net = lattice(&LatticeSpec::cube(7, 7, 4, 21));
    let key = |r: &StepRecord| {
        (
            r.invaded_pore,
            r.time.to_bits(),
            r.evaporation_rate.to_bits(),
            r.saturation.to_bits(),
            r.mlc_ratio.to_bits(),
        )
    };
    for setting in [
        Setting::new(approximate(1e-2)),
        Setting::new(approximate(1e-2)).small_balls(),
    ] {
        let a: Vec<_> = dry_with(&net, &setting).0.iter().map(key).collect();
        let b: Vec<_> = dry_with(&net, &setting).0.iter().map(key).collect();
        assert_eq!(a, b);
    }
}

/// S at time `t` (linear within a step).
fn saturation_at(records: &[StepRecord], t: f64) -> f64 {
    let k = records.partition_point(|r| r.time < t);
    let Some(r) = records.get(k) else {
        return 0.0;
    };
    let (t0, s0) = match k {
        0 => (0.0, 1.0),
        _ => (records[k - 1].time, records[k - 1].saturation),
    };
    if r.time <= t0 {
        return r.saturation;
    }
    s0 + (r.saturation - s0) * (t - t0) / (r.time - t0)
}

/// Relative drying-time error and the largest |dS| at equal time against `exact`.
fn errors(exact: &[StepRecord], approx: &[StepRecord]) -> (f64, f64) {
    let end = |r: &[StepRecord]| r.last().map_or(0.0, |r| r.time);
    let dtime = rel(end(exact), end(approx));
    let max_ds = exact
        .iter()
        .chain(approx)
        .map(|r| (saturation_at(exact, r.time) - saturation_at(approx, r.time)).abs())
        .fold(0.0, f64::max);
    (dtime, max_ds)
}

/// The error against exact shrinks with the tolerance, and a loose tolerance is really
/// approximate (so the comparison can fail).
#[test]
fn approximate_error_shrinks_with_the_tolerance() {
    let net = lattice(&LatticeSpec::cube(14, 14, 7, 5));
    let exact = dry(&net, &DryingConfig::default());
    let loose = errors(&exact, &dry(&net, &approximate(0.2)));
    let middle = errors(&exact, &dry(&net, &approximate(2e-2)));
    let tight = errors(&exact, &dry(&net, &approximate(1e-4)));
    eprintln!("dtime, max|dS|: loose {loose:?} middle {middle:?} tight {tight:?}");
    assert!(loose.0 > 0.0 && loose.1 > 0.0, "{loose:?}");
    assert!(tight.0 < middle.0 && middle.0 < loose.0, "drying time");
    assert!(tight.1 < middle.1 && middle.1 < loose.1, "max |dS|");
    assert!(tight.0 < 1e-3 && tight.1 < 1e-2, "{tight:?}");
}

/// Ball solves (here from 200 pores up) spare refreshes without loosening the bound: the same
/// network and tolerances as above, never more refreshes than with the neighbourhood alone
/// (fewer at the tight one, where nearly every step would refresh), the error still shrinking
/// with the tolerance and as small at the tight one.
#[test]
fn ball_solves_spare_refreshes_and_the_error_still_shrinks() {
    let net = lattice(&LatticeSpec::cube(14, 14, 7, 5));
    let exact = dry(&net, &DryingConfig::default());
    let mut errs = Vec::new();
    for tolerance in [0.2, 2e-2, 1e-4] {
        let plain = Setting::new(approximate(tolerance));
        let (_, without) = dry_with(&net, &plain);
        let (records, with) = dry_with(&net, &plain.small_balls());
        eprintln!(
            "tol {tolerance}: without {} {} with {} {}",
            without.refreshes, without.ball_solves, with.refreshes, with.ball_solves
        );
        assert_eq!(
            without.ball_solves, 0,
            "production balls on a small network"
        );
        assert!(
            with.refreshes <= without.refreshes,
            "tol {tolerance}: refreshes {} with balls, {} without",
            with.refreshes,
            without.refreshes
        );
        if tolerance < 0.1 {
            assert!(with.ball_solves > 0, "tol {tolerance}: no ball solved");
        }
        if tolerance < 1e-3 {
            assert!(with.refreshes < without.refreshes, "tol {tolerance}");
        }
        errs.push(errors(&exact, &records));
    }
    eprintln!("dtime, max|dS| with balls: {errs:?}");
    let [loose, middle, tight] = [errs[0], errs[1], errs[2]];
    assert!(loose.0 > 0.0 && loose.1 > 0.0, "{loose:?}");
    assert!(tight.0 < middle.0 && middle.0 < loose.0, "drying time");
    assert!(tight.1 < middle.1 && middle.1 < loose.1, "max |dS|");
    assert!(tight.0 < 1e-3 && tight.1 < 1e-2, "{tight:?}");
}

/// The refreshes reuse the multigrid hierarchy until the gas region grew by `REUSE_SHARE`: far
/// fewer hierarchies than refreshes (each build multiplies the rows it was built on by more than
/// 1 + share, so at most 2 + ln(rows) / ln(1 + share) builds), where building one per refresh
/// gives as many as refreshes; and since the hierarchy only preconditions, the same drying to
/// within the tolerance: the error against exact still shrinks with the tolerance, as small at
/// the tight one, with balls too.
#[test]
fn refreshes_reuse_the_hierarchy_and_the_error_still_shrinks() {
    let net = lattice(&LatticeSpec::cube(14, 14, 7, 5));
    let exact = dry(&net, &DryingConfig::default());
    let share = crate::drying::diffusion::REUSE_SHARE;
    for balls in [false, true] {
        let mut errs = Vec::new();
        for tolerance in [0.2, 2e-2, 1e-4] {
            let mut setting = Setting::new(approximate(tolerance));
            if balls {
                setting = setting.small_balls();
            }
            let (_, before) = dry_with(&net, &setting.clone().hierarchy_per_refresh());
            let (records, reused) = dry_with(&net, &setting);
            eprintln!(
                "balls {balls} tol {tolerance}: per refresh {} builds / {} refreshes, reused {} / {}",
                before.hierarchy_builds, before.refreshes, reused.hierarchy_builds, reused.refreshes
            );
            assert_eq!(before.hierarchy_builds, before.refreshes, "without reuse");
            let bound = 2.0 + (reused.rows as f64).ln() / share.ln_1p();
            assert!(
                (reused.hierarchy_builds as f64) <= bound,
                "tol {tolerance}: {} builds, bound {bound}",
                reused.hierarchy_builds
            );
            if tolerance < 1e-3 {
                assert!(
                    reused.hierarchy_builds * 4 < reused.refreshes,
                    "tol {tolerance}: {} builds for {} refreshes",
                    reused.hierarchy_builds,
                    reused.refreshes
                );
            }
            errs.push(errors(&exact, &records));
        }
        eprintln!("dtime, max|dS| reusing the hierarchy, balls {balls}: {errs:?}");
        let [loose, middle, tight] = [errs[0], errs[1], errs[2]];
        assert!(loose.0 > 0.0 && loose.1 > 0.0, "{loose:?}");
        assert!(tight.0 < middle.0 && middle.0 < loose.0, "drying time");
        assert!(tight.1 < middle.1 && middle.1 < loose.1, "max |dS|");
        assert!(tight.0 < 1e-3 && tight.1 < 1e-2, "{tight:?}");
    }
}
