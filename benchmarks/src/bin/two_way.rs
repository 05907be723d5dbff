//! Two-way coupling benchmark (docs/two-way.md, "The goal at the default threshold"): the
//! whole run of CONFIG one-way and two-way at each displacement threshold, in this one call,
//! with the CPU ratios to the one-way run and what each threshold changes in the results
//! against the last (finest) one.
//!
//! `cargo run --release -p benchmarks --bin two_way -- [CONFIG] [--thresholds 1e-9,0]
//! [--moves 1e-9 --seeds 6]` (default `configs/mono1000.toml`, thresholds in metres, the
//! default's 1e-9 m and 0; run `cargo build --release --workspace` first). The runs go one
//! after the other; CPU is the orchestrator's and its children's (peers, packing) user +
//! system time, more robust under load than the wall time printed beside it.
//!
//! With `--moves L`, the scale the comparison needs: the one-way drying (`pnm-proc network`
//! and `pnm-proc dry` with CONFIG) of the one-way run's packing with every centre moved by a
//! random vector of length L (one per seed), against the unmoved packing.

use anyhow::{bail, Context, Result};
use benchmarks::runs::{self, Override};
use protocol::packing::{Packing, Sphere};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

/// What a run's result files say, for comparing two runs.
struct Outcome {
    /// Time and saturation after each drying step (drying.csv).
    drying: Vec<(f64, f64)>,
    /// Pore emptied in each drying step (drying.csv `invaded_pore`).
    emptied: Vec<i64>,
    /// Largest capillary force of the run (N, forces.csv).
    largest_force: f64,
}

fn outcome(dir: &Path) -> Result<Outcome> {
    let mut drying = Vec::new();
    let mut emptied = Vec::new();
    let mut reader = csv::Reader::from_path(dir.join("drying.csv")).context("drying.csv")?;
    for row in reader.deserialize() {
        let row: std::collections::HashMap<String, String> = row?;
        let get = |k: &str| row.get(k).with_context(|| format!("drying.csv column {k}"));
        drying.push((get("time_s")?.parse()?, get("saturation")?.parse()?));
        emptied.push(get("invaded_pore")?.parse()?);
    }
    // `pnm-proc dry` alone writes no forces.
    let forces = dir.join("forces.csv");
    if !forces.exists() {
        return Ok(Outcome {
            drying,
            emptied,
            largest_force: f64::NAN,
        });
    }
    let mut largest_force = 0.0f64;
    let mut reader = csv::Reader::from_path(forces).context("forces.csv")?;
    for row in reader.deserialize() {
        let row: std::collections::HashMap<String, String> = row?;
        let f: f64 = row
            .get("force_max_n")
            .context("forces.csv column force_max_n")?
            .parse()?;
        largest_force = largest_force.max(f);
    }
    Ok(Outcome {
        drying,
        emptied,
        largest_force,
    })
}

/// Saturation of `drying` at time `t`, linear within a step, as `drying_error` compares runs.
fn saturation_at(drying: &[(f64, f64)], t: f64) -> f64 {
    benchmarks::saturation_at(drying, t, |&p| p)
}

/// One line comparing run `a` with the reference run `r`.
fn compare(a: &Outcome, r: &Outcome) -> String {
    let (ta, tr) = (
        a.drying.last().map_or(f64::NAN, |d| d.0),
        r.drying.last().map_or(f64::NAN, |d| d.0),
    );
    let same = a
        .emptied
        .iter()
        .zip(&r.emptied)
        .filter(|(x, y)| x == y)
        .count();
    // At the step times of both runs: the largest difference of two piecewise linear curves
    // is at a vertex of one of them.
    let ds = a
        .drying
        .iter()
        .chain(&r.drying)
        .map(|&(t, _)| (saturation_at(&a.drying, t) - saturation_at(&r.drying, t)).abs())
        .fold(0.0f64, f64::max);
    let force = (a.largest_force - r.largest_force) / r.largest_force;
    let force = if force.is_finite() {
        format!(", largest force {force:+.2e}")
    } else {
        String::new()
    };
    format!(
        "drying time {:+.2e}, same emptied pore in {same} of {} steps, largest |dS| at equal time {ds:.2e}{force}",
        (ta - tr) / tr,
        r.emptied.len(),
    )
}

/// `packing` with every centre moved by a random direction times `length` (m).
fn moved(packing: &Packing, length: f64, seed: u64) -> Result<Packing> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let spheres = packing
        .spheres()
        .iter()
        .map(|s| {
            // A uniform direction: a point of the unit ball away from its centre, normalised.
            let d = loop {
                let v: [f64; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
                let n = v.iter().map(|c| c * c).sum::<f64>().sqrt();
                if (0.1..=1.0).contains(&n) {
                    break v.map(|c| c / n);
                }
            };
            Sphere {
                centre: std::array::from_fn(|k| s.centre[k] + length * d[k]),
                radius: s.radius,
            }
        })
        .collect();
    Ok(Packing::new(spheres)?)
}

/// Runs `pnm-proc` with `args`, output to null.
fn pnm_proc(args: &[&std::ffi::OsStr], dir: &Path) -> Result<()> {
    let status = std::process::Command::new(runs::release_binary("pnm-proc"))
        .args(args)
        .env("DRYSIM_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .status()
        .context("start pnm-proc")?;
    if !status.success() {
        bail!("pnm-proc {args:?} failed ({status}) in {}", dir.display());
    }
    Ok(())
}

/// One-way drying of `packing` with `config`'s `[network]` and `[drying]`, in `dir`.
fn dry_packing(packing: &Packing, config: &Path, dir: &Path) -> Result<Outcome> {
    std::fs::create_dir_all(dir)?;
    let (file, net) = (dir.join("packing.csv"), dir.join("net"));
    packing.write(&file)?;
    let network_args = [
        "network".as_ref(),
        "--packing".as_ref(),
        file.as_os_str(),
        "--config".as_ref(),
        config.as_os_str(),
        "--out".as_ref(),
        net.as_os_str(),
        "--exports".as_ref(),
        "none".as_ref(),
    ];
    pnm_proc(&network_args, dir)?;
    let dry_args = [
        "dry".as_ref(),
        "--network".as_ref(),
        net.as_os_str(),
        "--config".as_ref(),
        config.as_os_str(),
        "--out".as_ref(),
        dir.as_os_str(),
    ];
    pnm_proc(&dry_args, dir)?;
    outcome(dir)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/mono1000.toml");
    let mut thresholds = vec![1e-9, 0.0];
    let (mut moves, mut seeds) = (None, 6u64);
    let mut i = 0;
    while i < args.len() {
        if args[i] == "--thresholds" {
            let list = args.get(i + 1).context("--thresholds T1,T2,...")?;
            thresholds = list
                .split(',')
                .map(|t| t.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .with_context(|| format!("--thresholds {list}: metres, comma-separated"))?;
            i += 2;
        } else if args[i] == "--moves" {
            moves = Some(args.get(i + 1).context("--moves L")?.parse::<f64>()?);
            i += 2;
        } else if args[i] == "--seeds" {
            seeds = args.get(i + 1).context("--seeds N")?.parse::<u64>()?;
            i += 2;
        } else {
            config = PathBuf::from(&args[i]);
            i += 1;
        }
    }
    runs::require_release_build()?;
    let dir = std::env::temp_dir().join(format!("drysim-bench-two-way-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let mode = |m: &str| Override {
        section: "coupling",
        key: "mode",
        value: toml::Value::String(m.into()),
    };
    let one_way_cfg = runs::variant(&config, &dir, "one-way", &[mode("one-way")])?;
    let one_way_out = dir.join("one-way");
    let one_way = runs::run_config(&one_way_cfg, &one_way_out)?;
    println!("## {}", config.display());
    println!(
        "| run | CPU s | ratio | wall s | updates | moved spheres | largest lag m | ledger (of the initial liquid) |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    println!(
        "| one-way | {:.1} | 1 | {:.1} | - | - | - | - |",
        one_way.cpu, one_way.wall
    );
    let mut outcomes = Vec::new();
    for (k, &t) in thresholds.iter().enumerate() {
        let name = format!("two-way-{k}");
        let cfg = runs::variant(
            &config,
            &dir,
            &name,
            &[
                mode("two-way"),
                Override {
                    section: "network",
                    key: "displacement_threshold_m",
                    value: toml::Value::Float(t),
                },
            ],
        )?;
        let out = dir.join(&name);
        let timed = runs::run_config(&cfg, &out)?;
        let updates = &timed.run["network_updates"];
        let damage: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("damage.json"))?)?;
        println!(
            "| two-way, threshold {t:e} m | {:.1} | {:.2} | {:.1} | {} | {} | {:.2e} | {:.2e} |",
            timed.cpu,
            timed.cpu / one_way.cpu,
            timed.wall,
            damage["network_following"]["updates"],
            updates["moved_spheres"],
            updates["largest_lag_m"].as_f64().unwrap_or(f64::NAN),
            updates["liquid_adjustment_relative"]
                .as_f64()
                .unwrap_or(f64::NAN),
        );
        outcomes.push((t, outcome(&out)?));
    }
    if let Some((finest, reference)) = outcomes.last() {
        println!("\nAgainst the two-way run at threshold {finest:e} m:");
        for (t, o) in &outcomes[..outcomes.len() - 1] {
            println!("- threshold {t:e} m: {}", compare(o, reference));
        }
        println!("- one-way: {}", compare(&outcome(&one_way_out)?, reference));
    }
    if let Some(length) = moves {
        let packing = Packing::read(&one_way_out.join("packing").join("packing.csv"))?;
        let base = dry_packing(&packing, &one_way_cfg, &dir.join("unmoved"))?;
        println!(
            "\nOne-way drying, every centre moved by {length:e} m, against the unmoved packing:"
        );
        for seed in 1..=seeds {
            let o = dry_packing(
                &moved(&packing, length, seed)?,
                &one_way_cfg,
                &dir.join(format!("moved-{seed}")),
            )?;
            println!("- seed {seed}: {}", compare(&o, &base));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
