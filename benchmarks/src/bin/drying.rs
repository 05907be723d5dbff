//! Drying benchmark: wall time of the TPNM drying algorithm on synthetic cubic-lattice networks
//! with a boundary-layer slab, and cost per step vs network size, for both linear solvers.
//!
//! `cargo run --release -p benchmarks --bin drying -- [--sizes 10,21,30,40 | none]
//! [--network DIR]... [--max-steps N] [--solvers bordered,direct,approximate] [--border-size M]
//! [--tolerance T]`
//!
//! `approximate` is `[drying] mode = "approximate"` with `tolerance` T (default: the config's
//! default); the other two are the exact mode's linear solvers.
//!
//! `--network DIR` (repeatable) adds a real network: `DIR/network.bin` as written by
//! `pnm-proc network`, adapted with `DryingNetwork::from_pore_network`. `--border-size 1000000`
//! lifts the border cap so the bordered solver's cost model alone chooses the restarts. Times are
//! reported as wall and CPU (user + system) seconds; the CPU figure is the one to compare on a
//! shared machine.
//!
//! Size n means an n x n x n main lattice plus an n x n x (n/2) boundary-layer slab (the thesis'
//! Mono 1600 network has ~9000 main pores plus its BL: n = 21 gives 9261 main + 4410 BL pores).
//! With `--max-steps` a run stops after that many emptied pores (reported as such); otherwise
//! every run dries completely. Reports times and ratios, asserts nothing.
//!
//! Bordered-solver counters per step: `solves/st` factor sweeps (a batch counts once),
//! `cols/st` border columns those sweeps solved (guesses that did not come true included),
//! `prefetch%` steps whose pore's column was ready; `clust/st` is the mean number of clusters,
//! each of which gets a new rate every step.

use anyhow::{bail, Context, Result};
use pnm::drying::{Dryer, Region};
use run_config::{DryingConfig, DryingMode, LinearSolver};
use std::time::Instant;

/// A solver row: an exact linear solver or the approximate mode.
#[derive(Clone, Copy)]
enum Solver {
    Exact(LinearSolver),
    Approximate,
}

struct Args {
    sizes: Vec<usize>,
    max_steps: Option<usize>,
    solvers: Vec<Solver>,
    tolerance: Option<f64>,
    border_size: Option<usize>,
    networks: Vec<String>,
}

fn parse_args() -> Result<Args> {
    let mut args = Args {
        sizes: vec![10, 15, 21],
        max_steps: None,
        solvers: vec![
            Solver::Exact(LinearSolver::Bordered),
            Solver::Exact(LinearSolver::Direct),
        ],
        tolerance: None,
        border_size: None,
        networks: Vec::new(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = || it.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--sizes" => {
                args.sizes = value()?
                    .split(',')
                    .filter(|s| !s.trim().is_empty() && s.trim() != "none")
                    .map(|s| s.trim().parse().context("--sizes: integers"))
                    .collect::<Result<_>>()?
            }
            "--tolerance" => args.tolerance = Some(value()?.parse().context("--tolerance")?),
            "--border-size" => args.border_size = Some(value()?.parse().context("--border-size")?),
            "--network" => args.networks.push(value()?),
            "--max-steps" => args.max_steps = Some(value()?.parse().context("--max-steps")?),
            "--solvers" => {
                args.solvers = value()?
                    .split(',')
                    .map(|s| match s.trim() {
                        "bordered" => Ok(Solver::Exact(LinearSolver::Bordered)),
                        "direct" => Ok(Solver::Exact(LinearSolver::Direct)),
                        "approximate" => Ok(Solver::Approximate),
                        other => {
                            bail!("--solvers: unknown {other:?} (bordered, direct, approximate)")
                        }
                    })
                    .collect::<Result<_>>()?
            }
            other => bail!("unknown argument {other:?}"),
        }
    }
    Ok(args)
}

fn main() -> Result<()> {
    let args = parse_args()?;
    println!(
        "{:>10} {:>7} {:>7} {:>9} {:>7} {:>6} {:>9} {:>10} {:>10} {:>10} {:>10} {:>10} {:>8} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>6} {:>6}",
        "n",
        "pores",
        "main",
        "nnz(L)",
        "steps",
        "solver",
        "setup_s",
        "total_s",
        "cpu_s",
        "us/step",
        "us/1st10%",
        "us/last10%",
        "factors",
        "nd",
        "solves/st",
        "cols/st",
        "prefetch%",
        "clust/st",
        "refresh",
        "dry_h",
        "balls",
        "builds"
    );
    let cases = benchmarks::drying_cases(&args.sizes, &args.networks)?;
    for (n, net) in &cases {
        let pores = net.pores.len();
        let main = net
            .pores
            .iter()
            .filter(|p| p.region == Region::Main)
            .count();
        for &solver in &args.solvers {
            let mut cfg = DryingConfig::default();
            match solver {
                Solver::Exact(linear) => cfg.linear_solver = linear,
                Solver::Approximate => {
                    cfg.mode = DryingMode::Approximate;
                    if let Some(t) = args.tolerance {
                        cfg.tolerance = t;
                    }
                }
            }
            if let Some(m) = args.border_size {
                cfg.border_size = m;
            }
            let t0 = Instant::now();
            let mut dryer = Dryer::new(net.clone(), &cfg)?;
            let setup = t0.elapsed().as_secs_f64();
            let limit = args.max_steps.unwrap_or(usize::MAX).min(main);
            let mut step_times = Vec::with_capacity(limit);
            // Clusters after each step: every step re-evaluates each cluster's rate, the floor
            // of the cost per step.
            let mut cluster_steps = 0usize;
            let t1 = Instant::now();
            let c1 = cpu_seconds();
            while step_times.len() < limit {
                let ts = Instant::now();
                match dryer.step() {
                    None => break,
                    Some(r) => {
                        cluster_steps += r?.clusters;
                    }
                }
                step_times.push(ts.elapsed().as_secs_f64());
            }
            let total = t1.elapsed().as_secs_f64();
            let cpu = cpu_seconds() - c1;
            let steps = step_times.len();
            let tenth = (steps / 10).max(1);
            let mean = |s: &[f64]| 1e6 * s.iter().sum::<f64>() / s.len().max(1) as f64;
            let stats = dryer.solver_stats();
            println!(
                "{:>10} {:>7} {:>7} {:>9} {:>7} {:>6} {:>9.3} {:>10.3} {:>10.3} {:>10.1} {:>10.1} {:>10.1} {:>8} {:>6} {:>9.3} {:>9.3} {:>9.1} {:>9.1} {:>9} {:>9} {:>6} {:>6}",
                n,
                pores,
                main,
                stats.factor_nnz,
                steps,
                match solver {
                    Solver::Exact(LinearSolver::Direct) => "direct",
                    Solver::Exact(LinearSolver::Bordered) => "border",
                    Solver::Approximate => "approx",
                },
                setup,
                total,
                cpu,
                mean(&step_times),
                mean(&step_times[..tenth.min(steps)]),
                mean(&step_times[steps.saturating_sub(tenth)..]),
                stats.factorizations,
                stats.dissection_orderings,
                stats.factor_solves as f64 / steps.max(1) as f64,
                stats.batch_columns as f64 / steps.max(1) as f64,
                100.0 * stats.prefetched_columns as f64 / steps.max(1) as f64,
                cluster_steps as f64 / steps.max(1) as f64,
                stats.refreshes,
                if dryer.is_dry() {
                    format!("{:.2}", dryer.time() / 3600.0)
                } else {
                    format!("(S={:.2})", dryer.saturation())
                },
                stats.ball_solves,
                stats.hierarchy_builds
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
