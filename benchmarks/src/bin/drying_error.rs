//! Error and cost of the approximate drying mode against the exact one, per tolerance.
//!
//! `cargo run --release -p benchmarks --bin drying_error -- --network DIR [--network DIR]...
//! [--tolerances 1e-2,1e-3,1e-4] [--sizes 12,16]`
//!
//! Each network (`DIR/network.bin` of `pnm-proc network`, or a synthetic lattice of `--sizes`)
//! dries once in exact mode (the default bordered solver) and once per tolerance in approximate
//! mode, with the default `[drying]` otherwise. Reported per tolerance, against exact:
//! - `dtime%`: total drying time, relative difference in %;
//! - `max|dS|`: the largest saturation difference at equal time (S(t) is linear within a step);
//! - `rate%`: the largest and the mean relative difference of the evaporation rate at equal
//!   saturation, on S = 0.999, 0.998, ..., 0.05 (the rate of the step whose interval holds S);
//! - `mlc`: the largest and the mean |difference| of the MLC ratio at equal saturation, same
//!   grid;
//! - `prof`: the largest |difference| of a slice saturation over the nine decile profiles;
//! - `differ%`: the share of steps whose invaded pore differs;
//! - `mass`: the largest relative liquid mass-balance error, initial liquid against a fresh sum
//!   of the pore liquids plus the evaporated mass, at every step (every `--mass-check-every`
//!   steps when given);
//! - CPU s and us/step of each run, refreshes, relaxations and rate updates per step, ball
//!   solves.
//!
//! Reports numbers, asserts nothing.

use anyhow::{bail, Context, Result};
use pnm::drying::{Dryer, DryingNetwork, ProfileRecorder, Region, Slices, StepRecord};
use run_config::{DryingConfig, DryingMode};

struct Args {
    networks: Vec<String>,
    sizes: Vec<usize>,
    tolerances: Vec<f64>,
    mass_every: Option<usize>,
}

fn parse_args() -> Result<Args> {
    let mut args = Args {
        networks: Vec::new(),
        sizes: Vec::new(),
        tolerances: vec![1e-2, 1e-3, 1e-4],
        mass_every: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = || it.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--network" => args.networks.push(value()?),
            "--sizes" => {
                args.sizes = value()?
                    .split(',')
                    .map(|s| s.trim().parse().context("--sizes: integers"))
                    .collect::<Result<_>>()?
            }
            "--tolerances" => {
                args.tolerances = value()?
                    .split(',')
                    .map(|s| s.trim().parse().context("--tolerances: numbers"))
                    .collect::<Result<_>>()?
            }
            "--mass-check-every" => {
                args.mass_every = Some(value()?.parse().context("--mass-check-every")?)
            }
            other => bail!("unknown argument {other:?}"),
        }
    }
    Ok(args)
}

/// One drying run's curves.
struct Run {
    records: Vec<StepRecord>,
    profiles: ProfileRecorder,
    cpu: f64,
    mass_error: f64,
    stats: pnm::drying::SolverStats,
}

fn dry(net: &DryingNetwork, cfg: &DryingConfig, mass_every: usize) -> Result<Run> {
    let c0 = cpu_seconds();
    let mut dryer = Dryer::new(net.clone(), cfg)?;
    let slices = Slices::bottom_up(dryer.network(), cfg.profile_slices);
    let mut profiles = ProfileRecorder::deciles();
    let initial = dryer.main_volume();
    let rho = cfg.liquid_density_kg_m3;
    let mut records = Vec::new();
    let mut mass_error = 0.0f64;
    let mut check_time = 0.0;
    while let Some(r) = dryer.step() {
        let r = r?;
        if profiles.is_due(r.saturation) {
            profiles.observe(r.saturation, r.time, &slices, &dryer.liquid_volumes());
        }
        if r.step % mass_every == 0 || dryer.is_dry() {
            let c = cpu_seconds();
            let remaining: f64 = dryer.liquid_volumes().iter().sum();
            let balance = (initial - remaining - dryer.evaporated_mass() / rho).abs() / initial;
            mass_error = mass_error.max(balance);
            check_time += cpu_seconds() - c;
        }
        records.push(r);
    }
    Ok(Run {
        records,
        profiles,
        cpu: cpu_seconds() - c0 - check_time,
        mass_error,
        stats: dryer.solver_stats(),
    })
}

/// S at time `t` of a run (linear within a step).
fn saturation_at(records: &[StepRecord], t: f64) -> f64 {
    benchmarks::saturation_at(records, t, |r| (r.time, r.saturation))
}

/// The record of the step whose saturation interval holds `s` (S falls step by step).
fn record_at(records: &[StepRecord], s: f64) -> Option<&StepRecord> {
    let k = records.partition_point(|r| r.saturation > s);
    records.get(k)
}

/// Saturations of the equal-saturation comparisons: 0.999, 0.998, ..., 0.05.
fn saturation_grid() -> impl Iterator<Item = f64> {
    (1..=950).map(|j| 1.0 - j as f64 / 1000.0)
}

fn main() -> Result<()> {
    let args = parse_args()?;
    let cases = benchmarks::drying_cases(&args.sizes, &args.networks)?;
    println!(
        "{:>10} {:>7} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7} {:>7} {:>8} {:>8} {:>8} {:>9} {:>8} {:>9} {:>8} {:>8} {:>6} {:>6} {:>6}",
        "network", "pores", "tol", "dtime%", "max|dS|", "rate%max", "rate%avg", "mlc max", "mlc avg",
        "prof", "differ%", "mass", "cpu_s", "us/step", "x exact", "refresh", "relax/st", "upd/st", "dry_h", "cg_it", "balls", "builds"
    );
    for (name, net) in &cases {
        let pores = net.pores.len();
        let main = net
            .pores
            .iter()
            .filter(|p| p.region == Region::Main)
            .count();
        let every = args.mass_every.unwrap_or(if pores * main < 2_000_000_000 {
            1
        } else {
            1 + pores * main / 2_000_000_000
        });
        let exact_cfg = DryingConfig::default();
        let exact = dry(net, &exact_cfg, every)?;
        let te = exact.records.last().map_or(0.0, |r| r.time);
        let steps_e = exact.records.len().max(1);
        println!(
            "{:>10} {:>7} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7} {:>7} {:>8.1e} {:>8.2} {:>8.1} {:>9} {:>8} {:>9} {:>8} {:>8.3}",
            name, pores, "exact", "-", "-", "-", "-", "-", "-", "-", "-", exact.mass_error, exact.cpu,
            1e6 * exact.cpu / steps_e as f64, "1", "-", "-", "-", te / 3600.0
        );
        for &tol in &args.tolerances {
            let cfg = DryingConfig {
                mode: DryingMode::Approximate,
                tolerance: tol,
                ..DryingConfig::default()
            };
            let approx = dry(net, &cfg, every)?;
            let ta = approx.records.last().map_or(0.0, |r| r.time);
            let mut times: Vec<f64> = exact
                .records
                .iter()
                .chain(&approx.records)
                .map(|r| r.time)
                .collect();
            times.sort_by(f64::total_cmp);
            let max_ds = times
                .iter()
                .map(|&t| {
                    (saturation_at(&exact.records, t) - saturation_at(&approx.records, t)).abs()
                })
                .fold(0.0, f64::max);
            let (mut rate_max, mut rate_sum, mut mlc_max, mut mlc_sum, mut n) =
                (0.0f64, 0.0, 0.0f64, 0.0, 0);
            for s in saturation_grid() {
                let (Some(a), Some(e)) =
                    (record_at(&approx.records, s), record_at(&exact.records, s))
                else {
                    continue;
                };
                let dr = (a.evaporation_rate - e.evaporation_rate).abs() / e.evaporation_rate;
                let dm = (a.mlc_ratio - e.mlc_ratio).abs();
                rate_max = rate_max.max(dr);
                rate_sum += dr;
                mlc_max = mlc_max.max(dm);
                mlc_sum += dm;
                n += 1;
            }
            let prof = exact
                .profiles
                .profiles
                .iter()
                .zip(&approx.profiles.profiles)
                .flat_map(|(e, a)| e.slices.iter().zip(&a.slices).map(|(x, y)| (x - y).abs()))
                .fold(0.0, f64::max);
            let common = exact.records.len().min(approx.records.len());
            let differ = exact.records[..common]
                .iter()
                .zip(&approx.records[..common])
                .filter(|(e, a)| e.invaded_pore != a.invaded_pore)
                .count()
                + exact.records.len().abs_diff(approx.records.len());
            let steps = approx.records.len().max(1) as f64;
            let st = approx.stats;
            println!(
                "{:>10} {:>7} {:>9.0e} {:>8.3} {:>8.4} {:>8.3} {:>8.3} {:>8.4} {:>7.4} {:>7.4} {:>7.2} {:>8.1e} {:>8.2} {:>8.1} {:>9.2} {:>8} {:>9.1} {:>8.2} {:>8.3} {:>6} {:>6} {:>6}",
                name,
                pores,
                tol,
                100.0 * (ta - te) / te,
                max_ds,
                100.0 * rate_max,
                100.0 * rate_sum / n.max(1) as f64,
                mlc_max,
                mlc_sum / n.max(1) as f64,
                prof,
                100.0 * differ as f64 / steps_e as f64,
                approx.mass_error,
                approx.cpu,
                1e6 * approx.cpu / steps,
                exact.cpu / approx.cpu,
                st.refreshes,
                st.relaxations as f64 / steps,
                st.rate_updates as f64 / steps,
                ta / 3600.0,
                st.refresh_iterations / st.refreshes.max(1),
                st.ball_solves,
                st.hierarchy_builds
            );
        }
    }
    Ok(())
}

/// CPU time of this process, s (user + system): less disturbed than wall time when the machine
/// is shared.
fn cpu_seconds() -> f64 {
    output::timing::process_cpu_seconds()
}
