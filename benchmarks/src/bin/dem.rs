//! DEM benchmark: packing generation time (Mono 1000, Mono 1600) and the cost of one relaxation
//! iteration per interaction. Reports numbers, asserts nothing.
//!
//! `cargo run --release -p benchmarks --bin dem` (generation and relaxation numbers), or the
//! coupled-run replay used to profile the DEM side of a real drying run without the exchange:
//!
//! - `dem record RESULTS_DIR FORCES.bin`: rebuilds the pore network of a finished
//!   `orchestrator run` (its `config.toml` and `packing/packing.csv`), dries it one pore per
//!   coupling step as `pnm-proc serve` does, and writes every step's capillary force vector
//!   (f64 little endian, 3 N per step);
//! - `dem replay RESULTS_DIR FORCES.bin [--strength-scale S] [--first-load-increments K]
//!   [--steps K] [--csv OUT]`: relaxes the bonded
//!   aggregate under that force sequence step by step (as `dem-proc serve` does, the first
//!   load ramped by `[dem] first_load_increments`) and reports
//!   CPU time per step, iterations, unconverged steps, the largest displacement and a hash of
//!   the final positions (the same hash on two runs = bit-identical results); `--csv` writes
//!   one row per step (columns named in its header: iterations, convergence, held particles
//!   with a force, mean interaction force, force scale of the absolute criterion, xi, max bond
//!   utilisation, CPU seconds).
//!
//! - `dem compare RESULTS_DIR FORCES.bin [--tolerance T] [--strength-scale S] [--steps K]
//!   [--threads N]`: relaxes two aggregates side by side under the same force sequence, one
//!   by explicit steps and one by the implicit relaxation, both at tolerance T (default 1e-5);
//!   reports the largest difference of their positions after every step against the
//!   displacement scale (the largest displacement of the explicit run from the packing), the
//!   broken bonds of each (bond, mode, coupling step) and whether they agree, xi and the CPU
//!   time of each.
//!
//! - `dem large N [--relaxation R] [--threads T] [--parallel-min-particles P]
//!   [--max-iterations M] [--tolerance T] [the other `[dem]` options of replay]`: generates a Mono aggregate of N particles in the
//!   Mono 1000 box scaled by (N / 1000)^(1/3) per side (same seed and `[packing]` keys
//!   otherwise), bonds it, and relaxes it once under a downward force of 1e-4 N per particle
//!   with a lateral part of up to +-1e-4 N (random, seed 7), by explicit steps and by the
//!   implicit relaxation (or only the `--relaxation` given); reports wall and CPU time and the
//!   peak resident memory (VmHWM) after each stage, per particle. `dem large --packing FILE
//!   ...` does the same on a packing file instead of generating one (e.g. the tiled 1e5 box of
//!   `configs/large/mono102400.toml`).
//!
//! References (thesis setup, Yade): ~27 s to generate Mono 1600, ~314 ns per interaction per
//! iteration. Goals: Mono 1600 under 15 s, at most 100 ns per contact per iteration.

use anyhow::Context as _;
use dem::BondedAggregate;
use output::CsvTable;
use protocol::packing::Packing;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use run_config::{DemConfig, RunConfig};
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
    output::timing::process_cpu_seconds()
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
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        None => generation_and_relaxation(),
        Some("record") => match &args[1..] {
            [dir, out] => record(Path::new(dir), Path::new(out)),
            _ => anyhow::bail!("usage: dem record RESULTS_DIR FORCES.bin"),
        },
        Some("replay") => replay(&args[1..]),
        Some("compare") => compare(&args[1..]),
        Some("large") => large(&args[1..]),
        Some(other) => {
            anyhow::bail!("unknown mode {other:?} (record, replay, compare, large, or none)")
        }
    }
}

/// Config and packing of a finished coupled run.
fn results_inputs(dir: &Path) -> anyhow::Result<(RunConfig, Packing)> {
    let cfg_path = dir.join("config.toml");
    let cfg =
        RunConfig::read(&cfg_path).with_context(|| format!("reading {}", cfg_path.display()))?;
    let packing_path = dir.join("packing/packing.csv");
    let packing = Packing::read(&packing_path)
        .with_context(|| format!("reading {}", packing_path.display()))?;
    Ok((cfg, packing))
}

/// Dries the run's network one pore per step and writes the force vector of every step.
fn record(dir: &Path, out: &Path) -> anyhow::Result<()> {
    use pnm::drying::{Dryer, DryingNetwork};
    use pnm::forces::{capillary_forces, ForceOptions};
    use std::io::Write as _;
    let (cfg, packing) = results_inputs(dir)?;
    let net_cfg = &cfg.network;
    let bl = if net_cfg.boundary_layer && !net_cfg.boundary_layer_packing.is_empty() {
        let p = dir.join(&net_cfg.boundary_layer_packing);
        Some(Packing::read(&p).with_context(|| format!("reading {}", p.display()))?)
    } else {
        None
    };
    let (net, _) = pnm::network::build::build_timed(&packing, net_cfg, bl.as_ref())?;
    let mut dryer = Dryer::new(DryingNetwork::from_pore_network(&net), &cfg.drying)?;
    let mut file = std::io::BufWriter::new(
        std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?,
    );
    let options = ForceOptions::default();
    let mut steps = 0u64;
    loop {
        if steps > 0 && !dryer.is_dry() {
            if let Some(r) = dryer.step() {
                r?;
            }
        }
        let forces = capillary_forces(&net, &dryer.liquid_pressures(), &options)?;
        for v in &forces.main {
            file.write_all(&v.to_le_bytes())?;
        }
        steps += 1;
        if dryer.is_dry() || steps >= cfg.coupling.max_steps {
            break;
        }
    }
    file.flush()?;
    println!(
        "recorded {steps} steps of {} particles to {}",
        packing.len(),
        out.display()
    );
    Ok(())
}

/// One row of `dem replay --csv`: one coupling step.
#[derive(Default, serde::Serialize)]
struct ReplayStep {
    step: u64,
    iterations: u64,
    /// Stiffness factorisations (implicit relaxation).
    factorizations: u64,
    converged: bool,
    /// Converged by the absolute criterion while xi was not met.
    converged_absolute: bool,
    /// Held particles with a non-zero force (not applied).
    held_loaded: usize,
    mean_interaction_force_n: f64,
    /// F_ref of the absolute criterion after the step.
    convergence_force_scale_n: f64,
    unbalanced_force_ratio: f64,
    max_bond_utilisation: f64,
    /// CPU time of set forces + relax.
    cpu_s: f64,
}

/// The force sequence `dem record` wrote for `particles` particles: its bytes and the bytes
/// of one step (3 N little-endian f64).
fn read_force_sequence(path: &str, particles: usize) -> anyhow::Result<(Vec<u8>, usize)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {path}"))?;
    let per_step = 3 * particles * 8;
    if bytes.len() % per_step != 0 {
        anyhow::bail!(
            "{path}: {} bytes is not a multiple of 3 x {particles} f64",
            bytes.len()
        );
    }
    Ok((bytes, per_step))
}

/// The increments `dem-proc serve` applies the forces of coupling step `step` in: the first
/// load ramped (`[dem] first_load_increments`), every later one at once.
fn first_load_increments(dem: &run_config::DemConfig, step: u64) -> u32 {
    if step == 0 {
        dem.first_load_increments
    } else {
        1
    }
}

/// One step of a force sequence into `forces`.
fn decode_forces(step: &[u8], forces: &mut [f64]) {
    for (f, b) in forces.iter_mut().zip(step.chunks_exact(8)) {
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        *f = f64::from_le_bytes(a);
    }
}

/// Applies a `[dem]` option of `replay`, `compare` and `large` (`--strength-scale`, `--tolerance`,
/// `--first-load-increments`, ...) to `dem`; false when `key` is not one.
fn set_dem_option(dem: &mut run_config::DemConfig, key: &str, value: &str) -> anyhow::Result<bool> {
    let parse_err = || format!("{key} {value:?}");
    match key {
        "--strength-scale" => dem.strength_scale = value.parse().with_context(parse_err)?,
        "--first-load-increments" => {
            dem.first_load_increments = value.parse().with_context(parse_err)?
        }
        "--tolerance" => dem.unbalanced_force_tolerance = value.parse().with_context(parse_err)?,
        "--max-iterations" => dem.max_iterations = value.parse().with_context(parse_err)?,
        "--implicit-refresh-ratio" => {
            dem.implicit_refresh_ratio = value.parse().with_context(parse_err)?
        }
        "--implicit-iterations" => {
            dem.implicit_iterations = value.parse().with_context(parse_err)?
        }
        "--threads" => dem.threads = value.parse().with_context(parse_err)?,
        "--parallel-min-particles" => {
            dem.parallel_min_particles = value.parse().with_context(parse_err)?
        }
        "--relaxation" => dem.relaxation = parse_relaxation(value)?,
        _ => return Ok(false),
    }
    Ok(true)
}

/// `implicit` or `explicit`.
fn parse_relaxation(value: &str) -> anyhow::Result<run_config::Relaxation> {
    Ok(match value {
        "implicit" => run_config::Relaxation::Implicit,
        "explicit" => run_config::Relaxation::Explicit,
        other => anyhow::bail!("--relaxation {other:?}: implicit or explicit"),
    })
}

/// Relaxes the aggregate under a recorded force sequence and reports the DEM cost.
fn replay(args: &[String]) -> anyhow::Result<()> {
    let [dir, forces_path, rest @ ..] = args else {
        anyhow::bail!(
            "usage: dem replay RESULTS_DIR FORCES.bin [--strength-scale S] [--first-load-increments K] [--steps K] [--csv OUT]"
        );
    };
    let (cfg, packing) = results_inputs(Path::new(dir))?;
    let mut dem = cfg.dem.clone();
    let mut max_steps = u64::MAX;
    let mut csv: Option<CsvTable<ReplayStep>> = None;
    let mut it = rest.iter();
    while let Some(a) = it.next() {
        let value = it.next().with_context(|| format!("{a} needs a value"))?;
        if set_dem_option(&mut dem, a, value)? {
            continue;
        }
        match a.as_str() {
            "--steps" => max_steps = value.parse().context("--steps")?,
            "--csv" => csv = Some(CsvTable::create(Path::new(value))?),
            other => anyhow::bail!("unknown option {other:?}"),
        }
    }
    let n = packing.len();
    let (bytes, per_step) = read_force_sequence(forces_path, n)?;
    let mut agg = BondedAggregate::new(&packing, &dem)?;
    let start = agg.positions().to_vec();
    let mut forces = vec![0.0; 3 * n];
    let (mut cpu, mut steps) = (0.0, 0u64);
    let mut slowest = (0u64, 0u64);
    let wall = Instant::now();
    for chunk in bytes
        .chunks_exact(per_step)
        .take(usize::try_from(max_steps).unwrap_or(usize::MAX))
    {
        decode_forces(chunk, &mut forces);
        let c = cpu_seconds();
        let out = agg.relax_ramped(&forces, first_load_increments(&dem, steps))?;
        let step_cpu = cpu_seconds() - c;
        cpu += step_cpu;
        if let Some(table) = csv.as_mut() {
            table.push(&ReplayStep {
                step: steps,
                iterations: out.iterations,
                factorizations: out.factorizations,
                converged: out.converged,
                converged_absolute: out.converged_absolute,
                held_loaded: out.held_loaded,
                mean_interaction_force_n: out.mean_interaction_force,
                convergence_force_scale_n: agg.convergence_force_scale(),
                unbalanced_force_ratio: out.unbalanced_force_ratio,
                max_bond_utilisation: out.max_bond_utilisation,
                cpu_s: step_cpu,
            })?;
        }
        if out.iterations > slowest.1 {
            slowest = (steps, out.iterations);
        }
        steps += 1;
    }
    let wall = wall.elapsed().as_secs_f64();
    let relaxations = agg.relaxations();
    let (iterations, unconverged) = (relaxations.iterations, relaxations.unconverged);
    let largest = agg
        .positions()
        .iter()
        .zip(&start)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    // FNV-1a over the bits of the final positions: equal hashes = bit-identical positions.
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for x in agg.positions().iter().flatten() {
        for b in x.to_bits().to_le_bytes() {
            hash = (hash ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    // Where the largest displacements are: particles by number of bonds at the start.
    let mut bonds = vec![0usize; n];
    for b in agg.bonds() {
        for i in b.particles {
            bonds[i as usize] += 1;
        }
    }
    let mut by_bonds = [0.0f64; 4];
    let mut count = [0usize; 4];
    for (k, (a, b)) in agg.positions().iter().zip(&start).enumerate() {
        let d = (a - b).norm();
        let class = bonds[k].min(3);
        by_bonds[class] = by_bonds[class].max(d);
        count[class] += 1;
    }
    println!(
        "largest displacement by bonds at start: 0 bonds ({} particles) {:.2e} m, 1 bond ({}) {:.2e} m, 2 bonds ({}) {:.2e} m, 3+ bonds ({}) {:.2e} m",
        count[0], by_bonds[0], count[1], by_bonds[1], count[2], by_bonds[2], count[3], by_bonds[3]
    );
    if let Some((work, entries)) = agg.implicit_work() {
        println!(
            "implicit work: {} analyses, {} factorisations, {} solves ({} for low-rank terms), factor {entries} entries",
            work.analyses, work.factorizations, work.solves, work.term_solves
        );
    }
    let damage = agg.damage();
    println!(
        "replay {dir}: {steps} steps, DEM CPU {cpu:.2} s (wall {wall:.2} s), {:.2} ms/step, {iterations} iterations \
         ({:.1} per step, {:.2} us/iteration), {unconverged} unconverged, slowest step {} ({} iterations), \
         broken {} of {}, max utilisation {:.3e}, largest displacement {:.3e} m, positions hash {hash:016x}",
        cpu / steps.max(1) as f64 * 1e3,
        iterations as f64 / steps.max(1) as f64,
        cpu / iterations.max(1) as f64 * 1e6,
        slowest.0,
        slowest.1,
        damage.broken_tension + damage.broken_shear,
        damage.initiated,
        damage.max_bond_utilisation,
        largest,
    );
    Ok(())
}

fn generation_and_relaxation() -> anyhow::Result<()> {
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "# dem benchmark (release build expected); load average {}",
        load.trim()
    );
    let mut mono1600 = None;
    for (name, yade_s) in [("mono1000", None), ("mono1600", Some(27.0))] {
        let cfg = config(name)?;
        let (g, wall, s) = timed(|| dem::generate(&cfg.packing, &cfg.dem, cfg.run.seed));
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
         max bond utilisation {:.2e}, Pi {}",
        dem.unbalanced_force_tolerance,
        out.converged,
        out.iterations,
        out.unbalanced_force_ratio,
        out.broken.len(),
        out.max_bond_utilisation,
        agg.load_ratio()
            .map_or("- (no bonds)".to_string(), |pi| format!("{pi:.2e}"))
    );
    // Same forces, but none on the rattlers (particles touching no other particle: with the
    // default detection factor 1.0, those without a bond, held from the start).
    let mut no_rattlers = BondedAggregate::new(&g.packing, &dem)?;
    let rattlers = no_rattlers.held().to_vec();
    let caged: Vec<f64> = forces
        .iter()
        .enumerate()
        .map(|(k, &f)| if rattlers[k / 3] { 0.0 } else { f })
        .collect();
    no_rattlers.set_external_forces(&caged)?;
    let (out, wall, s) = timed(|| no_rattlers.relax());
    println!(
        "relax mono1600 without forces on the {} rattlers: converged {}, {} iterations, CPU {s:.3} s \
         (wall {wall:.3} s), xi {:.2e}",
        rattlers.iter().filter(|&&r| r).count(),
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

/// Peak resident memory of this process so far (bytes; 0 where it cannot be read).
fn peak_rss_bytes() -> u64 {
    output::resources::peak_rss_bytes().unwrap_or(0)
}

/// `dem large N ...` / `dem large --packing FILE ...`: generation (or reading) and one
/// relaxation of a large aggregate, with time and peak memory per stage.
fn large(args: &[String]) -> anyhow::Result<()> {
    let usage = "usage: dem large N|--packing FILE [--relaxation R] [--threads T] [--parallel-min-particles P] [--max-iterations M] [--tolerance T]";
    let (source, rest) = match args {
        [flag, file, rest @ ..] if flag == "--packing" => (Err(Path::new(file)), rest),
        [n, rest @ ..] => (Ok(n.parse::<u64>().context("N")?), rest),
        [] => anyhow::bail!(usage),
    };
    let mut cfg = config("mono1000")?;
    let mut dem = cfg.dem.clone();
    let mut relaxation = None;
    for pair in rest.chunks(2) {
        let [key, value] = pair else {
            anyhow::bail!("option {:?} without a value", pair[0]);
        };
        // `--relaxation` chooses which relaxations run (both without it), so it is not the
        // `[dem]` option of `replay`; the others are.
        if key == "--relaxation" {
            relaxation = Some(parse_relaxation(value)?);
        } else if !set_dem_option(&mut dem, key, value)? {
            anyhow::bail!("unknown option {key:?}");
        }
    }
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let start_rss = peak_rss_bytes();
    let packing = match source {
        Ok(n) => {
            let scale = (n as f64 / cfg.packing.particles as f64).cbrt();
            cfg.packing.particles = n;
            cfg.packing.width *= scale;
            cfg.packing.depth *= scale;
            cfg.packing.height *= scale;
            println!(
                "# dem large {n}: box {:.2} x {:.2} x {:.2} mm, {} thread(s) from {} particles; load average {}",
                cfg.packing.width * 1e3,
                cfg.packing.depth * 1e3,
                cfg.packing.height * 1e3,
                dem.threads,
                dem.parallel_min_particles,
                load.trim()
            );
            let (g, wall, s) = timed(|| dem::generate(&cfg.packing, &cfg.dem, cfg.run.seed));
            let g = g?;
            let gen_rss = peak_rss_bytes();
            println!(
                "generate: CPU {s:.1} s (wall {wall:.1} s), {} growth + {} final steps, mean radius {:.4} mm, porosity {:.3}, \
                 bonds {}; peak RSS {:.0} MB ({:.0} B per particle; {:.0} MB at start)",
                g.report.compaction.growth_steps,
                g.report.compaction.final_steps,
                g.report.mean_radius * 1e3,
                g.report.porosity.value,
                g.report.bonds_at_detection_factor_1,
                gen_rss as f64 / 1e6,
                gen_rss as f64 / n as f64,
                start_rss as f64 / 1e6,
            );
            g.packing
        }
        Err(file) => {
            let (p, wall, s) = timed(|| Packing::read(file));
            let p = p.with_context(|| format!("reading {}", file.display()))?;
            println!(
                "# dem large --packing {}: {} particles, {} thread(s) from {} particles; load average {}",
                file.display(),
                p.len(),
                dem.threads,
                dem.parallel_min_particles,
                load.trim()
            );
            println!(
                "read: CPU {s:.2} s (wall {wall:.2} s); peak RSS {:.0} MB ({:.0} MB at start)",
                peak_rss_bytes() as f64 / 1e6,
                start_rss as f64 / 1e6
            );
            p
        }
    };
    let n = packing.len() as u64;
    let per_particle = |bytes: u64| bytes as f64 / n as f64;
    let relaxations = match relaxation {
        Some(r) => vec![r],
        None => vec![
            run_config::Relaxation::Explicit,
            run_config::Relaxation::Implicit,
        ],
    };
    for relaxation in relaxations {
        let dem = DemConfig {
            relaxation,
            ..dem.clone()
        };
        let (agg, wall, s) = timed(|| BondedAggregate::new(&packing, &dem));
        let mut agg = agg?;
        println!(
            "{relaxation:?}: bond: CPU {s:.2} s (wall {wall:.2} s), {} bonds, {} pairs; peak RSS {:.0} MB",
            agg.bond_count(),
            agg.interaction_count(),
            peak_rss_bytes() as f64 / 1e6
        );
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let forces: Vec<f64> = (0..agg.particle_count())
            .flat_map(|_| {
                let mut lateral = || TEST_FORCE * (2.0 * rng.random::<f64>() - 1.0);
                [lateral(), lateral(), -TEST_FORCE]
            })
            .collect();
        agg.set_external_forces(&forces)?;
        let (out, wall, s) = timed(|| agg.relax());
        let rss = peak_rss_bytes();
        println!(
            "{relaxation:?}: relax to xi < {}: converged {}, {} iterations ({} factorisations), CPU {s:.1} s \
             (wall {wall:.1} s), {:.3} us per iteration per particle, xi {:.2e}, broken {}; peak RSS {:.0} MB = \
             {:.0} B per particle",
            dem.unbalanced_force_tolerance,
            out.converged,
            out.iterations,
            out.factorizations,
            s / out.iterations.max(1) as f64 / n as f64 * 1e6,
            out.unbalanced_force_ratio,
            out.broken.len(),
            rss as f64 / 1e6,
            per_particle(rss),
        );
    }
    Ok(())
}

/// One bond failure of a replay: coupling step, bond, mode.
type Failure = (u64, u32, protocol::messages::BreakMode);

/// Relaxes an explicit and an implicit aggregate side by side under a recorded force sequence
/// and reports how far apart their equilibria and their broken bonds are.
fn compare(args: &[String]) -> anyhow::Result<()> {
    let [dir, forces_path, rest @ ..] = args else {
        anyhow::bail!(
            "usage: dem compare RESULTS_DIR FORCES.bin [--steps K] [the [dem] options of replay: --tolerance T, --strength-scale S, --threads N, ...]"
        );
    };
    let (cfg, packing) = results_inputs(Path::new(dir))?;
    let mut dem = cfg.dem.clone();
    dem.unbalanced_force_tolerance = 1e-5;
    let mut max_steps = u64::MAX;
    let mut it = rest.iter();
    while let Some(a) = it.next() {
        let value = it.next().with_context(|| format!("{a} needs a value"))?;
        if set_dem_option(&mut dem, a, value)? {
            continue;
        }
        match a.as_str() {
            "--steps" => max_steps = value.parse().context("--steps")?,
            other => anyhow::bail!("unknown option {other:?}"),
        }
    }
    let n = packing.len();
    let (bytes, per_step) = read_force_sequence(forces_path, n)?;
    let names = ["explicit", "implicit"];
    let mut aggs = Vec::new();
    for relaxation in [
        run_config::Relaxation::Explicit,
        run_config::Relaxation::Implicit,
    ] {
        let cfg = DemConfig {
            relaxation,
            ..dem.clone()
        };
        aggs.push(BondedAggregate::new(&packing, &cfg)?);
    }
    let start = aggs[0].positions().to_vec();
    let mut forces = vec![0.0; 3 * n];
    let mut cpu = [0.0f64; 2];
    let mut xi_max = [0.0f64; 2];
    let mut failures: [Vec<Failure>; 2] = [Vec::new(), Vec::new()];
    let (mut scale, mut worst, mut worst_step, mut steps) = (0.0f64, 0.0f64, 0u64, 0u64);
    let mut unconverged_steps = 0u64;
    let (mut worst_braced, mut worst_braced_step) = (0.0f64, 0u64);
    for chunk in bytes
        .chunks_exact(per_step)
        .take(usize::try_from(max_steps).unwrap_or(usize::MAX))
    {
        decode_forces(chunk, &mut forces);
        let mut all_converged = true;
        for (k, agg) in aggs.iter_mut().enumerate() {
            let c = cpu_seconds();
            let out = agg.relax_ramped(&forces, first_load_increments(&dem, steps))?;
            cpu[k] += cpu_seconds() - c;
            all_converged &= out.converged;
            if out.converged {
                xi_max[k] = xi_max[k].max(out.unbalanced_force_ratio);
            }
            failures[k].extend(out.broken.iter().map(|b| (steps, b.bond.0, b.failure.mode)));
        }
        unconverged_steps += u64::from(!all_converged);
        for (a, b) in aggs[0].positions().iter().zip(&start) {
            scale = scale.max((a - b).norm());
        }
        let gap = aggs[0]
            .positions()
            .iter()
            .zip(aggs[1].positions())
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        if gap > worst {
            (worst, worst_step) = (gap, steps);
        }
        // The same over the particles with at least three intact bonds in both: those not
        // free to roll about their neighbours (bonds carry no moment).
        let intact = |agg: &BondedAggregate| {
            let mut count = vec![0usize; n];
            for b in agg.bonds().iter().filter(|b| b.broken.is_none()) {
                for i in b.particles {
                    count[i as usize] += 1;
                }
            }
            count
        };
        let (ca, cb) = (intact(&aggs[0]), intact(&aggs[1]));
        let braced_gap = (0..n)
            .filter(|&i| ca[i] >= 3 && cb[i] >= 3)
            .map(|i| (aggs[0].positions()[i] - aggs[1].positions()[i]).norm())
            .fold(0.0, f64::max);
        if braced_gap > worst_braced {
            (worst_braced, worst_braced_step) = (braced_gap, steps);
        }
        steps += 1;
    }
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "compare {dir}: {steps} steps, {n} particles, tolerance {:e}, load average {}",
        dem.unbalanced_force_tolerance,
        load.trim()
    );
    for k in 0..2 {
        let r = aggs[k].relaxations();
        println!(
            "  {}: CPU {:.2} s, {} iterations, {} factorisations, {} unconverged, {} finished by explicit steps, largest xi at a converged step {:.2e}, broken {}",
            names[k],
            cpu[k],
            r.iterations,
            r.factorizations,
            r.unconverged,
            r.explicit_fallbacks,
            xi_max[k],
            failures[k].len()
        );
    }
    println!(
        "  steps where either did not converge: {unconverged_steps}; displacement scale {scale:.3e} m; largest position difference {worst:.3e} m = {:.2e} of the scale (step {worst_step})",
        worst / scale.max(f64::MIN_POSITIVE)
    );
    println!(
        "  over particles with >= 3 intact bonds in both: largest position difference {worst_braced:.3e} m = {:.2e} of the scale (step {worst_braced_step})",
        worst_braced / scale.max(f64::MIN_POSITIVE)
    );
    // The mechanism-blind measure (dem::aggregate::agreement) on the final states.
    let a = dem::aggregate::agreement::compare(&aggs[0], &aggs[1], &start);
    println!(
        "  final state, determined part ({} particles, the bond core without rolling or spin): largest position difference {:.3e} m = {:.2e} of its displacement {:.3e} m; the other {} moving particles {:.3e} m; bond forces {:.3e} N = {:.2e} of the largest",
        a.determined,
        a.determined_position_gap,
        a.determined_position_gap / a.displacement_scale.max(f64::MIN_POSITIVE),
        a.displacement_scale,
        a.mechanism,
        a.mechanism_position_gap,
        a.bond_force_gap,
        a.bond_force_gap / a.bond_force_scale.max(f64::MIN_POSITIVE),
    );
    let same = failures[0] == failures[1];
    println!("  broken bonds (step, bond, mode) identical: {same}");
    if !same {
        for k in 0..2 {
            println!("  {} failures: {:?}", names[k], failures[k]);
        }
    }
    Ok(())
}
