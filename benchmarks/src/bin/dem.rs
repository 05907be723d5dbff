//! DEM benchmark: packing generation time (Mono 1000, Mono 1600) and the cost of one relaxation
//! iteration per interaction. Reports numbers, asserts nothing.
//!
//! `cargo run --release -p benchmarks --bin dem`
//!
//! References (thesis setup, Yade): ~27 s to generate Mono 1600, ~314 ns per interaction per
//! iteration. Goals: Mono 1600 under 15 s, at most 100 ns per contact per iteration.

use anyhow::Context as _;
use dem_proc::BondedAggregate;
use protocol::config::{DemConfig, RunConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::time::Instant;

/// Iterations timed per relaxation measurement.
const TIMED_ITERATIONS: u64 = 5_000;
/// Relative change of every force for the second relaxation (-).
const PERTURBATION: f64 = 0.01;
/// Magnitude scale of the random test forces (N): the order of Ch. 5 capillary forces.
const TEST_FORCE: f64 = 1e-4;

/// CPU time of this process (user + system, s). The machine is shared, so wall time alone
/// overstates the cost when other jobs run.
fn cpu_seconds() -> f64 {
    // SAFETY: getrusage only writes into the zeroed struct we pass.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    if rc != 0 {
        return f64::NAN;
    }
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(usage.ru_utime) + tv(usage.ru_stime)
}

/// Wall and CPU seconds of `f`.
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64, f64) {
    let (t, c) = (Instant::now(), cpu_seconds());
    let out = f();
    (out, t.elapsed().as_secs_f64(), cpu_seconds() - c)
}

fn config(name: &str) -> anyhow::Result<RunConfig> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../configs/{name}.toml"));
    RunConfig::read(&path).with_context(|| format!("reading {}", path.display()))
}

fn main() -> anyhow::Result<()> {
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "# dem benchmark (release build expected); load average {}",
        load.trim()
    );
    let mut mono1600 = None;
    for (name, yade_s) in [("mono1000", None), ("mono1600", Some(27.0))] {
        let cfg = config(name)?;
        let (g, wall, s) = timed(|| dem_proc::generate(&cfg.packing, &cfg.dem, cfg.run.seed));
        let g = g?;
        let steps = g.report.compaction.growth_steps + g.report.compaction.final_steps;
        print!(
            "generate {name}: CPU {s:.2} s (wall {wall:.2} s), {steps} steps, {:.1} us/step, {} particles, mean radius {:.4} mm, porosity {:.3}, bonds {}",
            s / steps as f64 * 1e6,
            g.report.particles,
            g.report.mean_radius * 1e3,
            g.report.porosity.value,
            g.report.bonds_at_detection_factor_1
        );
        match yade_s {
            Some(y) => println!(" (Yade ~{y} s: ratio {:.2}, goal < 15 s)", s / y),
            None => println!(),
        }
        if name == "mono1600" {
            mono1600 = Some((g, cfg.dem.clone()));
        }
    }
    let Some((g, dem)) = mono1600 else {
        anyhow::bail!("mono1600 was not generated");
    };
    // Fixed-count relaxation: tolerance 0 so that every timed iteration runs.
    let fixed_count = DemConfig {
        unbalanced_force_tolerance: f64::MIN_POSITIVE,
        max_iterations: TIMED_ITERATIONS,
        ..dem.clone()
    };
    let mut agg = BondedAggregate::new(&g.packing, &fixed_count)?;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let forces: Vec<f64> = (0..3 * agg.particle_count())
        .map(|_| TEST_FORCE * (2.0 * rng.random::<f64>() - 1.0))
        .collect();
    agg.set_external_forces(&forces)?;
    let (out, wall, s) = timed(|| agg.relax());
    let per_iter = s / out.iterations as f64;
    let pairs = agg.interaction_count();
    let bonds = agg.bond_count();
    println!(
        "relax mono1600: {} iterations in CPU {s:.3} s (wall {wall:.3} s) = {:.1} us/iteration; {} neighbour-list pairs \
         ({:.1} ns per pair per iteration), {} bonds ({:.1} ns per bond per iteration); \
         (Yade ~314 ns per interaction per iteration, goal <= 100 ns)",
        out.iterations,
        per_iter * 1e6,
        pairs,
        per_iter / pairs as f64 * 1e9,
        bonds,
        per_iter / bonds as f64 * 1e9,
    );
    // Relaxation to convergence with the default tolerance.
    let mut agg = BondedAggregate::new(&g.packing, &dem)?;
    agg.set_external_forces(&forces)?;
    let (out, wall, s) = timed(|| agg.relax());
    println!(
        "relax mono1600 to xi < {}: converged {}, {} iterations, CPU {s:.3} s (wall {wall:.3} s), xi {:.2e}, broken {}, \
         max bond utilisation {:.2e}, Pi {:.2e}",
        dem.unbalanced_force_tolerance,
        out.converged,
        out.iterations,
        out.unbalanced_force_ratio,
        out.broken.len(),
        out.max_bond_utilisation,
        agg.load_ratio()
    );
    // Same forces, but none on the rattlers (particles touching no other particle).
    let spheres = g.packing.spheres();
    let mut touches = vec![false; spheres.len()];
    for i in 0..spheres.len() {
        for j in i + 1..spheres.len() {
            let d: f64 = (0..3)
                .map(|k| (spheres[j].centre[k] - spheres[i].centre[k]).powi(2))
                .sum::<f64>()
                .sqrt();
            if d <= spheres[i].radius + spheres[j].radius {
                touches[i] = true;
                touches[j] = true;
            }
        }
    }
    let caged: Vec<f64> = forces
        .iter()
        .enumerate()
        .map(|(k, &f)| if touches[k / 3] { f } else { 0.0 })
        .collect();
    let mut no_rattlers = BondedAggregate::new(&g.packing, &dem)?;
    no_rattlers.set_external_forces(&caged)?;
    let (out, wall, s) = timed(|| no_rattlers.relax());
    println!(
        "relax mono1600 without forces on the {} rattlers: converged {}, {} iterations, CPU {s:.3} s \
         (wall {wall:.3} s), xi {:.2e}",
        touches.iter().filter(|t| !**t).count(),
        out.converged,
        out.iterations,
        out.unbalanced_force_ratio,
    );
    // The coupled regime: the next step changes every force by ~1 % from the equilibrium reached.
    let perturbed: Vec<f64> = forces
        .iter()
        .map(|f| f * (1.0 + PERTURBATION * (2.0 * rng.random::<f64>() - 1.0)))
        .collect();
    agg.set_external_forces(&perturbed)?;
    let (out, wall, s) = timed(|| agg.relax());
    println!(
        "relax mono1600 again after a +-{} % force change: converged {}, {} iterations, CPU {s:.3} s \
         (wall {wall:.3} s), xi {:.2e}",
        PERTURBATION * 100.0,
        out.converged,
        out.iterations,
        out.unbalanced_force_ratio,
    );
    Ok(())
}
