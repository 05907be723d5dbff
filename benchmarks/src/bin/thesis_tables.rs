//! Thesis-style tables from the results directories of coupled runs, next to the thesis values.
//!
//! `cargo run --release -p benchmarks --bin thesis_tables -- RUNS_DIR [--forces-only]`, or
//! `... thesis_tables -- --sweeps SWEEP_DIR...` for the forces over the seeds of
//! `orchestrator sweep` directories (their `cases.csv`).
//!
//! RUNS_DIR holds one `orchestrator run` results directory per run, named `<case>-s<scale>`
//! (`mono100-s1.0`, `poly1164-s1e-3`, ...; `<scale>` is `[dem] strength_scale`). Printed as
//! markdown:
//! - capillary force statistics at S = 0.7, 0.5, 0.3 (thesis Tab. 5.1-5.4): mean, SD, COV, max,
//!   min of |F| over the particles with a non-zero force, from `steps.csv` at the first coupling
//!   step at or below each saturation;
//! - the distribution of the per-step maximum force over the whole drying (Tab. 5.5-5.7);
//! - damage per run from `damage.json` (Tab. 6.1-6.5), with Pi and the largest bond
//!   utilisation, and the DEM convergence from `steps.csv`.
//!
//! The thesis numbers below are transcribed from `shared/spec/thesis.md` (mN, %); they are
//! reference data to compare with, not results. Reports, asserts nothing.

use anyhow::{bail, Context, Result};
use benchmarks::thesis;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Network saturations of Tab. 5.1-5.4.
const SATURATIONS: [f64; 3] = [0.7, 0.5, 0.3];

/// The columns of `steps.csv` these tables use (the others are ignored), read by header name.
#[derive(Clone, Debug, serde::Deserialize)]
struct Step {
    saturation: f64,
    #[serde(rename = "loaded_particles")]
    loaded: u64,
    #[serde(rename = "force_mean_n")]
    mean: f64,
    #[serde(rename = "force_sd_n")]
    sd: f64,
    #[serde(rename = "force_max_n")]
    max: f64,
    #[serde(rename = "force_min_n")]
    min: f64,
    #[serde(rename = "dem_iterations")]
    iterations: u64,
    /// 1 converged, 0 not.
    dem_converged: u8,
}

impl Step {
    fn converged(&self) -> bool {
        self.dem_converged != 0
    }
}

/// One results directory.
struct Run {
    dir: PathBuf,
    steps: Vec<Step>,
    damage: Option<serde_json::Value>,
    mean_radius: Option<f64>,
}

fn read_steps(path: &Path) -> Result<Vec<Step>> {
    let mut reader =
        csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    reader
        .deserialize()
        .enumerate()
        .map(|(k, row)| row.with_context(|| format!("{} row {}", path.display(), k + 2)))
        .collect()
}

fn mean_radius(dir: &Path) -> Option<f64> {
    let packing = protocol::packing::Packing::read(&dir.join("packing/packing.csv")).ok()?;
    let s = packing.spheres();
    Some(s.iter().map(|s| s.radius).sum::<f64>() / s.len() as f64)
}

fn read_run(dir: &Path) -> Result<Run> {
    let steps = read_steps(&dir.join("steps.csv"))?;
    let damage = std::fs::read_to_string(dir.join("damage.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    Ok(Run {
        dir: dir.to_path_buf(),
        steps,
        damage,
        mean_radius: mean_radius(dir),
    })
}

/// First step at or below `s` with a loaded particle.
fn at_saturation(steps: &[Step], s: f64) -> Option<&Step> {
    steps.iter().find(|st| st.saturation <= s && st.loaded > 0)
}

fn mn(x: f64) -> String {
    format!("{:.3}", x * 1e3)
}

/// The force columns of a sweep's `cases.csv` (docs/results.md, "Sweeps").
#[derive(serde::Deserialize)]
struct SweepCase {
    config: String,
    variant: String,
    seed: u64,
    status: String,
    force_mean_mn_s70: Option<f64>,
    force_cov_percent_s70: Option<f64>,
    force_mean_mn_s50: Option<f64>,
    force_cov_percent_s50: Option<f64>,
    force_mean_mn_s30: Option<f64>,
    force_cov_percent_s30: Option<f64>,
    max_force_mean_mn: Option<f64>,
    max_force_cov_percent: Option<f64>,
}

impl SweepCase {
    /// (mean mN, COV %) at S = 0.7, 0.5, 0.3, then of the per-step maximum.
    fn forces(&self) -> [(Option<f64>, Option<f64>); 4] {
        [
            (self.force_mean_mn_s70, self.force_cov_percent_s70),
            (self.force_mean_mn_s50, self.force_cov_percent_s50),
            (self.force_mean_mn_s30, self.force_cov_percent_s30),
            (self.max_force_mean_mn, self.max_force_cov_percent),
        ]
    }
}

/// Mean ± sample SD of the values present, with `digits` decimals ("-" without any).
fn mean_sd(values: impl Iterator<Item = Option<f64>>, digits: usize) -> String {
    let v: Vec<f64> = values.flatten().collect();
    if v.is_empty() {
        return "-".into();
    }
    let (mean, sd) = benchmarks::mean_and_sample_sd(&v);
    format!("{mean:.digits$} ± {sd:.digits$}")
}

/// `--sweeps DIR...`: the capillary forces of Tab. 5.1-5.7 over the seeds of sweep directories
/// (`cases.csv`; one-way coupling, so every strength scale of a seed gives the same forces and
/// the first completed case of each seed is taken).
fn sweep_forces(dirs: &[String]) -> Result<()> {
    let mut seeds: BTreeMap<(String, String), BTreeMap<u64, SweepCase>> = BTreeMap::new();
    for dir in dirs {
        let path = Path::new(dir).join("cases.csv");
        let mut reader =
            csv::Reader::from_path(&path).with_context(|| format!("reading {}", path.display()))?;
        for row in reader.deserialize::<SweepCase>() {
            let case = row.with_context(|| format!("a row of {}", path.display()))?;
            if case.status != "completed" {
                continue;
            }
            let of_seed = seeds
                .entry((case.config.clone(), case.variant.clone()))
                .or_default();
            if let Some(first) = of_seed.get(&case.seed) {
                if first.forces() != case.forces() {
                    bail!(
                        "{}: {} seed {} has other forces at another strength scale (two-way runs?)",
                        path.display(),
                        case.config,
                        case.seed
                    );
                }
            } else {
                of_seed.insert(case.seed, case);
            }
        }
    }
    let mut keys: Vec<&(String, String)> = seeds.keys().collect();
    keys.sort_by_key(|(c, v)| {
        (
            thesis::CASES
                .iter()
                .position(|k| k == c)
                .unwrap_or(thesis::CASES.len()),
            c.clone(),
            v.clone(),
        )
    });
    println!("#### Capillary forces over the seeds (Tab. 5.1-5.7)\n");
    println!("mN (before force_scale), over the loaded particles at the first coupling step at or below S, and of the largest |F| of each coupling step; mean ± sample SD over the seeds; thesis (one aggregate each) in brackets as mean mN, COV %.\n");
    println!("| aggregate | seeds | mean S 0.7 | COV % S 0.7 | mean S 0.5 | COV % S 0.5 | mean S 0.3 | COV % S 0.3 | max: mean | max: COV % |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for key in keys {
        let (config, variant) = key;
        let cases: Vec<&SweepCase> = seeds[key].values().collect();
        let name = if variant == "default" {
            config.clone()
        } else {
            format!("{config} ({variant})")
        };
        let thesis = thesis::forces(config);
        let thesis_max = thesis::max_force(config);
        let mut cells = Vec::new();
        for k in 0..4 {
            let reference = if k < 3 {
                thesis.map(|t| (t[k].0, t[k].2))
            } else {
                thesis_max.map(|t| (t.0, t.2))
            };
            let with = |ours: String, t: Option<f64>, digits: usize| match t {
                Some(t) => format!("{ours} ({t:.digits$})"),
                None => ours,
            };
            cells.push(with(
                mean_sd(cases.iter().map(|c| c.forces()[k].0), 3),
                reference.map(|r| r.0),
                3,
            ));
            cells.push(with(
                mean_sd(cases.iter().map(|c| c.forces()[k].1), 1),
                reference.map(|r| r.1),
                1,
            ));
        }
        let seed_list: Vec<String> = cases.iter().map(|c| c.seed.to_string()).collect();
        println!(
            "| {name} | {} | {} |",
            seed_list.join(", "),
            cells.join(" | ")
        );
    }
    Ok(())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().is_some_and(|a| a == "--sweeps") {
        return sweep_forces(&args[1..]);
    }
    let forces_only = args.iter().any(|a| a == "--forces-only");
    let Some(root) = args.iter().find(|a| !a.starts_with("--")) else {
        bail!("usage: thesis_tables RUNS_DIR [--forces-only] (subdirectories <case>-s<strength_scale>)");
    };
    let root = PathBuf::from(root);
    let mut runs: BTreeMap<(String, String), Run> = BTreeMap::new();
    for entry in std::fs::read_dir(&root).with_context(|| format!("reading {}", root.display()))? {
        let path = entry?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        let Some((case, scale)) = name.split_once("-s") else {
            continue;
        };
        if !path.join("steps.csv").exists() {
            continue;
        }
        match read_run(&path) {
            Ok(run) => {
                runs.insert((case.to_string(), scale.to_string()), run);
            }
            Err(e) => eprintln!("skipping {}: {e:#}", path.display()),
        }
    }
    let strength1 = |case: &str| runs.get(&(case.to_string(), "1.0".to_string()));

    println!("### Capillary force at S = 0.7, 0.5, 0.3 (Tab. 5.1-5.4 style), strength_scale 1\n");
    println!("Over particles with a non-zero force, at the first coupling step at or below S (S used in brackets). Ours | thesis. Mean force relative to Mono 1000 in the last column (thesis factor in brackets).\n");
    println!("| Aggregate | S (used) | loaded | mean mN | SD mN | COV % | max mN | min mN | thesis mean / SD mN, COV % | mean / Mono 1000 |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for (k, &s) in SATURATIONS.iter().enumerate() {
        let reference = strength1("mono1000").and_then(|r| at_saturation(&r.steps, s));
        let thesis_ref = thesis::forces("mono1000").map(|t| t[k].0);
        for case in thesis::CASES {
            let Some(run) = strength1(case) else { continue };
            let Some(st) = at_saturation(&run.steps, s) else {
                continue;
            };
            let thesis = thesis::forces(case).map(|t| t[k]);
            let ratio = match (reference, thesis, thesis_ref) {
                (Some(r), Some(t), Some(tr)) => {
                    format!("{:.2} ({:.2})", st.mean / r.mean, t.0 / tr)
                }
                (Some(r), _, _) => format!("{:.2}", st.mean / r.mean),
                _ => String::new(),
            };
            println!(
                "| {case} | {s} ({:.3}) | {} | {} | {} | {:.1} | {} | {} | {} | {ratio} |",
                st.saturation,
                st.loaded,
                mn(st.mean),
                mn(st.sd),
                100.0 * st.sd / st.mean,
                mn(st.max),
                mn(st.min),
                thesis.map_or(String::new(), |t| format!(
                    "{:.3} / {:.3}, {:.1}",
                    t.0, t.1, t.2
                )),
            );
        }
    }

    println!("\n### Maximum force per coupling step over the whole drying (Tab. 5.5-5.7 style)\n");
    println!("| Aggregate | mean radius mm (thesis) | steps | mean of max mN | SD mN | COV % | thesis mean / SD mN, COV % |");
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for case in thesis::CASES {
        let Some(run) = strength1(case) else { continue };
        let maxima: Vec<f64> = run
            .steps
            .iter()
            .filter(|s| s.loaded > 0)
            .map(|s| s.max)
            .collect();
        let n = maxima.len() as f64;
        let mean = maxima.iter().sum::<f64>() / n;
        let sd = (maxima.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / n).sqrt();
        println!(
            "| {case} | {} ({}) | {} | {} | {} | {:.1} | {} |",
            run.mean_radius
                .map_or("?".into(), |r| format!("{:.3}", r * 1e3)),
            thesis::mean_radius_mm(case).map_or(String::new(), |r| format!("{r}")),
            maxima.len(),
            mn(mean),
            mn(sd),
            100.0 * sd / mean,
            thesis::max_force(case).map_or(String::new(), |t| format!(
                "{:.3} / {:.3}, {:.1}",
                t.0, t.1, t.2
            )),
        );
    }

    if forces_only {
        return Ok(());
    }
    println!("\n### Damage (Tab. 6.1-6.5 style), every run\n");
    println!("strength_scale 1 = thesis Tab. 4.1; any other value is a calibration, not physics. Thesis columns: Tab. 6.1/6.3/6.5 for strength 1 (the thesis' own Tab. 4.1 runs) and, for 5e-4, Tab. 6.2/6.4 (half strength, compared with half the 1e-3 calibration).\n");
    println!("| Aggregate | strength_scale | steps (unconverged) | DEM iterations | bonds | broken (tension / shear) | damage % | Pi | max utilisation | thesis bonds / broken / damage % |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    let mut scales: Vec<String> = runs.keys().map(|(_, s)| s.clone()).collect();
    scales.sort_by(|a, b| {
        let (x, y) = (
            a.parse::<f64>().unwrap_or(0.0),
            b.parse::<f64>().unwrap_or(0.0),
        );
        y.total_cmp(&x)
    });
    scales.dedup();
    for scale in &scales {
        for case in thesis::CASES {
            let Some(run) = runs.get(&(case.to_string(), scale.clone())) else {
                continue;
            };
            let unconverged = run.steps.iter().filter(|s| !s.converged()).count();
            let iterations: u64 = run.steps.iter().map(|s| s.iterations).sum();
            let d = run.damage.as_ref();
            let g = |k: &str| d.and_then(|d| d.get(k)).and_then(|v| v.as_f64());
            let thesis = match scale.as_str() {
                "1.0" => thesis::damage(case),
                "5e-4" => thesis::damage_half(case),
                _ => None,
            };
            println!(
                "| {case} | {scale} | {} ({unconverged}) | {iterations} | {} | {} ({} / {}) | {} | {} | {} | {} |",
                run.steps.len(),
                g("bonds_initiated").map_or("?".into(), |v| format!("{v}")),
                g("bonds_broken").map_or("?".into(), |v| format!("{v}")),
                g("broken_tension").map_or("?".into(), |v| format!("{v}")),
                g("broken_shear").map_or("?".into(), |v| format!("{v}")),
                g("damage_percent").map_or("?".into(), |v| format!("{v:.1}")),
                g("pi").map_or("?".into(), |v| format!("{v:.2e}")),
                g("max_bond_utilisation").map_or("?".into(), |v| format!("{v:.2e}")),
                thesis.map_or(String::new(), |t| format!("{} / {} / {:.1}", t.0, t.1, t.2)),
            );
        }
    }
    println!("\n### Damage % by strength_scale (sweep)\n");
    print!("| Aggregate |");
    for scale in &scales {
        print!(" {scale} |");
    }
    println!(" thesis (Tab. 4.1 / half) |");
    println!("| --- |{}", " --- |".repeat(scales.len() + 1));
    for case in thesis::CASES {
        print!("| {case} |");
        for scale in &scales {
            let v = runs
                .get(&(case.to_string(), scale.clone()))
                .and_then(|r| r.damage.as_ref())
                .and_then(|d| d.get("damage_percent"))
                .and_then(|v| v.as_f64());
            print!(" {} |", v.map_or("".into(), |v| format!("{v:.1}")));
        }
        let full = thesis::damage(case).map_or("".into(), |t| format!("{:.1}", t.2));
        let half = thesis::damage_half(case).map_or("-".into(), |t| format!("{:.1}", t.2));
        println!(" {full} / {half} |");
    }
    for run in runs.values() {
        if run.damage.is_none() {
            eprintln!("{}: no damage.json", run.dir.display());
        }
    }
    Ok(())
}
