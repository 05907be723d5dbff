//! `orchestrator sweep` on a tiny sweep (Mono 37, 2 seeds x 2 strength scales): the directory
//! layout, one packing per seed shared by its strength scales (a case on it gives the results
//! of a run that generates its own), each summary row against the cases' own files read back
//! here, the same bytes for any `--jobs`, and the skip of finished cases after a crash.

use integration_tests::workspace_binary;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const SEEDS: [u64; 2] = [37, 38];
const SCALES: [(f64, &str); 2] = [(1e-2, "1e-2"), (1e-3, "1e-3")];

/// The sweep file: Mono 37 coupled every 0.1 of saturation, relaxation bounded as in
/// coupled_run.rs so the debug-build suite stays short, no VTK.
fn sweep_file(dir: &Path, max_iterations: u64) -> PathBuf {
    let config = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs/mono37.toml")
        .canonicalize()
        .expect("configs/mono37.toml");
    let text = format!(
        "configs = [{:?}]\nseed_count = 2\nstrength_scales = [1e-2, 1e-3]\n\n[overrides]\n\
         coupling = {{ saturation_interval = 0.1 }}\ndem = {{ max_iterations = {max_iterations} }}\n\
         output = {{ vtk = false }}\n",
        config.display().to_string()
    );
    let path = dir.join("tiny.toml");
    std::fs::write(&path, text).expect("write sweep file");
    path
}

fn sweep(file: &Path, out: &Path, jobs: u32) -> (Option<i32>, String) {
    let output = std::process::Command::new(workspace_binary("orchestrator"))
        .arg("sweep")
        .arg(file)
        .arg("--out")
        .arg(out)
        .arg("--jobs")
        .arg(jobs.to_string())
        .env("DRYSIM_LOG", "info")
        .output()
        .expect("start orchestrator sweep");
    (
        output.status.code(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&read(path)).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A CSV file as rows of `column -> field` (the sweep's tables quote nothing).
fn table(path: &Path) -> Vec<BTreeMap<String, String>> {
    let text = read(path);
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .expect("header")
        .split(',')
        .map(str::to_string)
        .collect();
    lines
        .map(|l| {
            let fields: Vec<&str> = l.split(',').collect();
            assert_eq!(fields.len(), header.len(), "{}: {l}", path.display());
            header
                .iter()
                .cloned()
                .zip(fields.into_iter().map(str::to_string))
                .collect()
        })
        .collect()
}

fn seed_dir(out: &Path, seed: u64) -> PathBuf {
    out.join("mono37/default").join(format!("seed-{seed}"))
}

fn case_dir(out: &Path, seed: u64, scale: &str) -> PathBuf {
    seed_dir(out, seed).join(format!("strength-{scale}"))
}

/// What this test reads itself from one case's files.
fn case_values(dir: &Path) -> BTreeMap<&'static str, f64> {
    let damage = json(&dir.join("damage.json"));
    let packing = json(&dir.join("../packing/packing.json"));
    let drying = read(&dir.join("drying.csv"));
    let header: Vec<&str> = drying.lines().next().expect("header").split(',').collect();
    let time_col = header.iter().position(|h| *h == "time_s").expect("time_s");
    let last: Vec<&str> = drying.lines().last().expect("rows").split(',').collect();
    let forces = read(&dir.join("forces.csv"));
    let columns: Vec<&str> = forces.lines().next().expect("header").split(',').collect();
    let col = |name: &str| columns.iter().position(|h| *h == name).expect("column");
    let at_half: Vec<f64> = forces
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|f| f.parse().expect("number"))
                .collect::<Vec<f64>>()
        })
        .find(|r| r[col("saturation")] <= 0.5)
        .expect("a coupling step at S <= 0.5");
    let n = |k: &str| {
        damage[k]
            .as_f64()
            .unwrap_or_else(|| panic!("damage.json {k}"))
    };
    BTreeMap::from([
        ("bonds", n("bonds_initiated")),
        ("bonds_broken", n("bonds_broken")),
        ("broken_tension", n("broken_tension")),
        ("broken_shear", n("broken_shear")),
        ("damage_percent", n("damage_percent")),
        ("max_bond_utilisation", n("max_bond_utilisation")),
        (
            "coordination_number",
            packing["coordination_number"].as_f64().expect("Z"),
        ),
        ("force_mean_mn_s50", at_half[col("force_mean_n")] * 1e3),
        (
            "drying_time_h",
            last[time_col].parse::<f64>().expect("time") / 3600.0,
        ),
    ])
}

fn mean_and_sample_sd(values: &[f64]) -> (f64, f64) {
    let m = values.iter().sum::<f64>() / values.len() as f64;
    let var = values.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (values.len() - 1) as f64;
    (m, var.sqrt())
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1e-300)
}

const TABLES: [&str; 3] = ["cases.csv", "summary.csv", "summary.md"];

fn tables(out: &Path) -> Vec<String> {
    TABLES.iter().map(|t| read(&out.join(t))).collect()
}

#[test]
fn tiny_sweep_layout_statistics_jobs_independence_and_restart() {
    let scratch = tempfile::tempdir().expect("tempdir");
    let file = sweep_file(scratch.path(), 20_000);
    let (a, b) = (scratch.path().join("a"), scratch.path().join("b"));

    let (code, stderr) = sweep(&file, &a, 2);
    assert_eq!(code, Some(0), "{stderr}");

    // Layout: one results directory per case, with its config and log, and the sweep's files.
    for seed in SEEDS {
        for (scale, name) in SCALES {
            let dir = case_dir(&a, seed, name);
            let run = json(&dir.join("run.json"));
            assert_eq!(run["status"], "completed", "{}", dir.display());
            assert!(dir.join("orchestrator.log").is_file());
            let cfg = run_config::RunConfig::read(&dir.join("case.toml")).expect("case.toml");
            assert_eq!(cfg.run.seed, seed);
            assert_eq!(cfg.dem.strength_scale, scale);
            assert_eq!(cfg.coupling.saturation_interval, 0.1);
            assert_eq!(json(&dir.join("damage.json"))["strength_scale"], scale);
        }
        // One seed, one packing, generated once for all its strengths.
        let shared = seed_dir(&a, seed).join("packing/packing.csv");
        assert!(shared.is_file(), "{}", shared.display());
        assert!(seed_dir(&a, seed).join("packing.toml").is_file());
        for (_, name) in SCALES {
            let case = case_dir(&a, seed, name);
            assert!(!case.join("packing").exists(), "the case generated its own");
            let cfg = run_config::RunConfig::read(&case.join("case.toml")).expect("case.toml");
            assert_eq!(cfg.run.packing, "../packing/packing.csv");
        }
    }
    assert_ne!(
        read(&seed_dir(&a, 37).join("packing/packing.csv")),
        read(&seed_dir(&a, 38).join("packing/packing.csv")),
        "the seed changes the packing"
    );

    // A case on the shared packing has the results of the same case run on its own, which
    // generates its packing itself.
    let case = case_dir(&a, 38, "1e-3");
    let alone_config = scratch.path().join("alone.toml");
    let text = read(&case.join("case.toml")).replace("packing = \"../packing/packing.csv\"\n", "");
    assert!(!text.contains("../packing"), "{text}");
    std::fs::write(&alone_config, text).expect("write");
    let alone = scratch.path().join("alone");
    let status = std::process::Command::new(workspace_binary("orchestrator"))
        .arg("run")
        .arg(&alone_config)
        .arg("--out")
        .arg(&alone)
        .output()
        .expect("orchestrator run");
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    assert_eq!(
        read(&alone.join("packing/packing.csv")),
        read(&seed_dir(&a, 38).join("packing/packing.csv"))
    );
    for f in [
        "damage.json",
        "bonds.csv",
        "steps.csv",
        "forces.csv",
        "drying.csv",
    ] {
        assert_eq!(read(&alone.join(f)), read(&case.join(f)), "{f}");
    }
    for f in [
        "sweep.toml",
        "costs.csv",
        "plots/damage_vs_strength.png",
        "plots/utilisation_vs_strength.png",
    ] {
        assert!(a.join(f).is_file(), "{f}");
    }

    // Each summary row is the mean / sample SD / min / max of the cases read back here.
    let summary = table(&a.join("summary.csv"));
    assert_eq!(summary.len(), SCALES.len());
    for (row, (scale, name)) in summary.iter().zip(SCALES) {
        assert_eq!(row["config"], "mono37");
        assert_eq!(row["strength_scale"].parse::<f64>().expect("scale"), scale);
        assert_eq!(row["seeds"], "37 38");
        assert_eq!(
            (row["completed"].as_str(), row["not_completed"].as_str()),
            ("2", "0")
        );
        let cases: Vec<BTreeMap<&str, f64>> = SEEDS
            .iter()
            .map(|&s| case_values(&case_dir(&a, s, name)))
            .collect();
        for key in cases[0].keys() {
            let values: Vec<f64> = cases.iter().map(|c| c[key]).collect();
            let (mean, sd) = mean_and_sample_sd(&values);
            let got = |s: &str| -> f64 {
                row[&format!("{key}_{s}")]
                    .parse()
                    .unwrap_or_else(|_| panic!("{key}_{s} = {:?}", row[&format!("{key}_{s}")]))
            };
            assert!(
                close(got("mean"), mean),
                "{name} {key}: {} vs {mean}",
                got("mean")
            );
            assert!(
                close(got("std"), sd),
                "{name} {key}: {} vs {sd}",
                got("std")
            );
            assert_eq!(
                got("min"),
                values.iter().copied().fold(f64::INFINITY, f64::min)
            );
            assert_eq!(
                got("max"),
                values.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            );
        }
    }
    let md = read(&a.join("summary.md"));
    assert!(md.contains("| mono37 | 1e-3 | 37, 38 |"), "{md}");

    // The same sweep with one job: byte-identical tables.
    let (code, stderr) = sweep(&file, &b, 1);
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(tables(&a), tables(&b), "tables depend on --jobs");

    // A crash left one case unfinished: only that case runs again, the tables are the same.
    let before = tables(&a);
    let crashed = case_dir(&a, 38, "1e-3");
    let run_json = crashed.join("run.json");
    std::fs::write(
        &run_json,
        read(&run_json).replace("\"completed\"", "\"running\""),
    )
    .expect("edit");
    let untouched: Vec<(PathBuf, String)> = [(37, "1e-2"), (37, "1e-3"), (38, "1e-2")]
        .iter()
        .map(|&(s, n)| {
            let p = case_dir(&a, s, n).join("run.json");
            let text = read(&p);
            (p, text)
        })
        .collect();
    let (code, stderr) = sweep(&file, &a, 2);
    assert_eq!(code, Some(0), "{stderr}");
    for (p, text) in &untouched {
        assert_eq!(&read(p), text, "{} ran again", p.display());
    }
    assert_eq!(json(&run_json)["status"], "completed");
    let aside = PathBuf::from(format!("{}.attempt-1", crashed.display()));
    assert_eq!(
        json(&aside.join("run.json"))["status"],
        "running",
        "the old attempt is kept"
    );
    assert_eq!(tables(&a), before);

    // A finished case whose config the sweep would now change is refused, nothing is run.
    let changed = sweep_file(scratch.path(), 20_001);
    let (code, stderr) = sweep(&changed, &a, 2);
    assert_eq!(
        code,
        Some(i32::from(protocol::exit_code::RESULTS_EXIST)),
        "{stderr}"
    );
    assert!(stderr.contains("another config"), "{stderr}");
}
