//! Drying benchmark: wall time of the TPNM drying algorithm on synthetic cubic-lattice networks
//! with a boundary-layer slab, and cost per step vs network size, for both linear solvers.
//!
//! `cargo run --release -p benchmarks --bin drying -- [--sizes 10,21,30,40] [--max-steps N]
//! [--solvers bordered,pcg,direct] [--border-size M] [--refactor-iterations K]`
//!
//! Size n means an n x n x n main lattice plus an n x n x (n/2) boundary-layer slab (the thesis'
//! Mono 1600 network has ~9000 main pores plus its BL: n = 21 gives 9261 main + 4410 BL pores).
//! With `--max-steps` a run stops after that many emptied pores (reported as such); otherwise
//! every run dries completely. Reports times and ratios, asserts nothing.

use anyhow::{bail, Context, Result};
use pnm_proc::drying::synthetic::{lattice, LatticeSpec};
use pnm_proc::drying::Dryer;
use protocol::config::{DryingConfig, LinearSolver};
use std::time::Instant;

struct Args {
    sizes: Vec<usize>,
    max_steps: Option<usize>,
    solvers: Vec<LinearSolver>,
    refactor_iterations: Option<usize>,
    border_size: Option<usize>,
}

fn parse_args() -> Result<Args> {
    let mut args = Args {
        sizes: vec![10, 15, 21],
        max_steps: None,
        solvers: vec![
            LinearSolver::Bordered,
            LinearSolver::Pcg,
            LinearSolver::Direct,
        ],
        refactor_iterations: None,
        border_size: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = || it.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--sizes" => {
                args.sizes = value()?
                    .split(',')
                    .map(|s| s.trim().parse().context("--sizes: integers"))
                    .collect::<Result<_>>()?
            }
            "--refactor-iterations" => {
                args.refactor_iterations = Some(value()?.parse().context("--refactor-iterations")?)
            }
            "--border-size" => args.border_size = Some(value()?.parse().context("--border-size")?),
            "--max-steps" => args.max_steps = Some(value()?.parse().context("--max-steps")?),
            "--solvers" => {
                args.solvers = value()?
                    .split(',')
                    .map(|s| match s.trim() {
                        "pcg" => Ok(LinearSolver::Pcg),
                        "bordered" => Ok(LinearSolver::Bordered),
                        "direct" => Ok(LinearSolver::Direct),
                        other => bail!("--solvers: unknown {other:?} (bordered, pcg, direct)"),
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
        "{:>5} {:>7} {:>7} {:>9} {:>7} {:>6} {:>9} {:>10} {:>10} {:>10} {:>10} {:>8} {:>8} {:>9}",
        "n",
        "pores",
        "main",
        "nnz(L)",
        "steps",
        "solver",
        "setup_s",
        "total_s",
        "us/step",
        "us/1st10%",
        "us/last10%",
        "factors",
        "pcg_it/st",
        "dry_h"
    );
    for &n in &args.sizes {
        let spec = LatticeSpec::cube(n, n, (n / 2).max(1), 2024);
        let net = lattice(&spec);
        let pores = net.pores.len();
        let main = n * n * n;
        for &solver in &args.solvers {
            let mut cfg = DryingConfig {
                linear_solver: solver,
                ..DryingConfig::default()
            };
            if let Some(m) = args.border_size {
                cfg.border_size = m;
            }
            if let Some(k) = args.refactor_iterations {
                cfg.pcg_refactor_iterations = k;
                cfg.pcg_max_iterations = cfg.pcg_max_iterations.max(4 * k);
            }
            let t0 = Instant::now();
            let mut dryer = Dryer::new(net.clone(), &cfg)?;
            let setup = t0.elapsed().as_secs_f64();
            let limit = args.max_steps.unwrap_or(usize::MAX).min(main);
            let mut step_times = Vec::with_capacity(limit);
            let t1 = Instant::now();
            while step_times.len() < limit {
                let ts = Instant::now();
                match dryer.step() {
                    None => break,
                    Some(r) => {
                        r?;
                    }
                }
                step_times.push(ts.elapsed().as_secs_f64());
            }
            let total = t1.elapsed().as_secs_f64();
            let steps = step_times.len();
            let tenth = (steps / 10).max(1);
            let mean = |s: &[f64]| 1e6 * s.iter().sum::<f64>() / s.len().max(1) as f64;
            let stats = dryer.solver_stats();
            println!(
                "{:>5} {:>7} {:>7} {:>9} {:>7} {:>6} {:>9.3} {:>10.3} {:>10.1} {:>10.1} {:>10.1} {:>8} {:>8.2} {:>9}",
                n,
                pores,
                main,
                stats.factor_nnz,
                steps,
                match solver {
                    LinearSolver::Pcg => "pcg",
                    LinearSolver::Direct => "direct",
                    LinearSolver::Bordered => "border",
                },
                setup,
                total,
                mean(&step_times),
                mean(&step_times[..tenth.min(steps)]),
                mean(&step_times[steps.saturating_sub(tenth)..]),
                stats.factorizations,
                stats.pcg_iterations as f64 / steps.max(1) as f64,
                if dryer.is_dry() {
                    format!("{:.2}", dryer.time() / 3600.0)
                } else {
                    format!("(S={:.2})", dryer.saturation())
                }
            );
        }
    }
    Ok(())
}
