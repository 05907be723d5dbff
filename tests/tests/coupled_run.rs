//! The whole chain with the real processes (generate -> network -> dry, forces and DEM to
//! S = 0) on the smallest thesis aggregate, Mono 37: the results directory a researcher gets,
//! repeatability, the coupling interval, and a DEM that dies mid-run.

use integration_tests::*;
use std::path::{Path, PathBuf};

/// Data rows of a CSV file, split into fields, after checking the header's first column.
fn rows(path: &Path, first_column: &str) -> Vec<Vec<String>> {
    let text = read(path);
    let mut lines = text.lines();
    let header = lines.next().expect("header");
    assert!(
        header.starts_with(first_column),
        "{}: {header}",
        path.display()
    );
    lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

fn field(row: &[String], k: usize) -> f64 {
    row[k].parse().expect("number")
}

#[test]
fn mono37_results_directory_repeats_bit_for_bit_and_the_interval_only_thins_coupling() {
    let dir = tempfile::tempdir().expect("tempdir");
    let every = mono37_config(dir.path(), "every", "");
    let thinned = mono37_config(
        dir.path(),
        "thinned",
        "[coupling]\nsaturation_interval = 0.1\n",
    );
    let outs: Vec<PathBuf> = ["a", "b", "thinned"]
        .iter()
        .map(|n| dir.path().join(n))
        .collect();
    for (out, config) in outs.iter().zip([&every, &every, &thinned]) {
        let finished = run_orchestrator(config, out, &unique_run_id("mono37"));
        assert_eq!(finished.code, Some(0), "{}", finished.stderr);
    }

    // What a researcher opens.
    let a = &outs[0];
    let steps = rows(&a.join("steps.csv"), "coupling_step");
    let forces = rows(&a.join("forces.csv"), "coupling_step");
    let drying = rows(&a.join("drying.csv"), "step");
    assert!(
        steps.len() > 100,
        "a Mono 37 network has more than 100 main pores"
    );
    assert_eq!(
        forces.len(),
        steps.len(),
        "one forces.csv row per coupling step"
    );
    // Coupling every drying step: drying.csv row k is coupling step k's state.
    assert_eq!(drying.len(), steps.len());
    for (s, d) in steps.iter().zip(&drying) {
        assert_eq!(field(s, 3), field(d, 2), "saturation of step {}", s[0]);
    }
    assert_eq!(field(steps.last().expect("rows"), 3), 0.0, "ends dry");
    for f in &forces {
        let (n, mean, sd, cov, max, min) = (
            field(f, 4),
            field(f, 5),
            field(f, 6),
            field(f, 7),
            field(f, 8),
            field(f, 9),
        );
        if n > 0.0 {
            assert!(min <= mean && mean <= max && min > 0.0, "{f:?}");
            assert!((cov - sd / mean).abs() <= 1e-12 * cov.max(1.0), "{f:?}");
        } else {
            assert_eq!((mean, max, cov), (0.0, 0.0, 0.0));
        }
    }
    let damage: serde_json::Value =
        serde_json::from_str(&read(&a.join("damage.json"))).expect("damage.json");
    let initiated = damage["bonds_initiated"].as_u64().expect("initiated");
    let intact_first = field(&steps[0], 15) as u64;
    assert_eq!(
        initiated, intact_first,
        "bonds initiated = intact bonds after step 0"
    );
    assert!(damage["strengths"]
        .as_str()
        .expect("label")
        .contains("Tab. 4.1"));
    // Tab. 4.1 strengths: capillary forces are ~1e-3 of the weakest bond (model.md section 8).
    let pi = damage["pi"].as_f64().expect("pi");
    assert!(pi > 0.0 && pi < 0.1, "Pi = {pi}");
    assert_eq!(damage["bonds_broken"].as_u64(), Some(0));
    for plot in [
        "forces",
        "damage",
        "drying_rate",
        "saturation_time",
        "aggregate",
    ] {
        assert!(
            a.join("plots").join(format!("{plot}.png")).is_file(),
            "{plot}.png"
        );
    }
    // VTK: one frame per saturation decile in every series, each naming files that exist.
    for kind in ["particles", "pores", "bonds"] {
        let pvd = read(&a.join("vtk").join(format!("{kind}.pvd")));
        let files: Vec<&str> = pvd
            .lines()
            .filter_map(|l| l.split("file=\"").nth(1))
            .map(|r| r.trim_end_matches("\"/>"))
            .collect();
        assert!(
            (10..=12).contains(&files.len()),
            "{kind}: {} frames",
            files.len()
        );
        for f in files {
            assert!(a.join("vtk").join(f).is_file(), "{f}");
        }
    }
    let first = read(&a.join("vtk/particles_000000.vtp"));
    assert!(
        first.contains("NumberOfPoints=\"37\""),
        "37 particles in the frame"
    );

    // Same config, same bits.
    let (fa, fb) = (results_files(&outs[0]), results_files(&outs[1]));
    assert_eq!(fa.len(), fb.len());
    for ((name, x), (_, y)) in fa.iter().zip(&fb) {
        assert!(x == y, "{name} differs between two runs of one config");
    }

    // One-way coupling every 0.1 of saturation: the drying itself is untouched, the DEM sees
    // fewer, larger steps.
    let t = &outs[2];
    assert_eq!(
        read(&t.join("drying.csv")),
        read(&a.join("drying.csv")),
        "the coupling interval changed the drying"
    );
    let coarse = rows(&t.join("steps.csv"), "coupling_step");
    assert!(
        (10..=12).contains(&coarse.len()),
        "{} coupling steps",
        coarse.len()
    );
    for w in coarse.windows(2) {
        let drop = field(&w[0], 3) - field(&w[1], 3);
        let dry = field(&w[1], 3) == 0.0;
        assert!(
            drop >= 0.1 || dry,
            "saturation fell by {drop} between coupling steps"
        );
    }
    assert_eq!(field(coarse.last().expect("rows"), 3), 0.0);
}

/// The pid of the running `dem-proc serve` of `run_id`, found through /proc.
fn dem_pid(run_id: &str) -> Option<i32> {
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: i32 = e.file_name().to_str()?.parse().ok()?;
        let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
        let args: Vec<&[u8]> = cmd.split(|&b| b == 0).collect();
        let is_dem = args.first()?.ends_with(b"dem-proc");
        let is_run = args.contains(&run_id.as_bytes());
        (is_dem && is_run).then_some(pid)
    })
}

#[test]
fn killing_the_real_dem_mid_run_is_named_and_keeps_the_results() {
    kill_the_dem_mid_run("");
}

/// The same in two-way coupling: the network follows the DEM until the DEM dies.
#[test]
fn killing_the_real_dem_mid_two_way_run_is_named_and_keeps_the_results() {
    kill_the_dem_mid_run("[coupling]\nmode = \"two-way\"\n");
}

fn kill_the_dem_mid_run(overrides: &str) {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = mono37_config(dir.path(), "kill", overrides);
    let out = dir.path().join("run");
    let run_id = unique_run_id("kill-dem");
    let child = orchestrator_run(&config, &out, &run_id)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start orchestrator");
    // Wait until 20 coupling steps are on disk, then kill the DEM.
    let started = std::time::Instant::now();
    let pid = loop {
        assert!(
            started.elapsed().as_secs() < 120,
            "run did not reach step 20"
        );
        let lines = std::fs::read_to_string(out.join("steps.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if lines > 20 {
            if let Some(pid) = dem_pid(&run_id) {
                break pid;
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    let pid = rustix::process::Pid::from_raw(pid).expect("a positive pid");
    rustix::process::kill_process(pid, rustix::process::Signal::KILL).expect("kill dem-proc");
    let output = child.wait_with_output().expect("orchestrator");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(7), "{stderr}");
    assert!(
        stderr.contains("dem-proc"),
        "the dead process is named: {stderr}"
    );

    let steps = completed_steps(&out);
    let k = steps.len();
    assert!(k >= 20, "{k} steps kept");
    assert_eq!(
        steps,
        (0..k as u64).collect::<Vec<_>>(),
        "steps.csv holds 0..k-1"
    );
    assert_eq!(rows(&out.join("forces.csv"), "coupling_step").len(), k);
    // The PNM drained at least one pore per completed step before it was stopped.
    let drying = rows(&out.join("drying.csv"), "step");
    assert!(
        drying.len() >= k,
        "drying.csv has {} rows for {k} steps",
        drying.len()
    );
    let damage: serde_json::Value =
        serde_json::from_str(&read(&out.join("damage.json"))).expect("damage.json");
    assert_eq!(damage["coupling_steps"].as_u64(), Some(k as u64));
    let run: serde_json::Value =
        serde_json::from_str(&read(&out.join("run.json"))).expect("run.json");
    assert_eq!(run["status"], "failed");
    assert_eq!(run["exit_code"], 7);
    let left =
        protocol::resources::leftovers(&protocol::services::RunId::new(&run_id).expect("id"));
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// The example DEM peer (examples/rust_dem) in place of dem-proc, with its shipped config
/// (Mono 100, two-way): every relaxation converges, nothing is bonded, and the positions it
/// sends back are the rest positions plus F / k, as the real pnm-proc measures them.
#[test]
fn the_rust_dem_example_couples_with_the_real_pnm_and_returns_rest_plus_force_over_k() {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/mono100-rust-dem.toml");
    let table: toml::Table = toml::from_str(&read(&config)).expect("config");
    let dem = &table["processes"]["dem"];
    assert_eq!(dem["program"].as_str(), Some("rust-dem"));
    let args: Vec<&str> = dem["args"]
        .as_array()
        .expect("args")
        .iter()
        .map(|a| a.as_str().expect("text"))
        .collect();
    let stiffness: f64 = args[args.iter().position(|&a| a == "--stiffness").expect("k") + 1]
        .parse()
        .expect("stiffness");
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("run");
    let finished = run_orchestrator(&config, &out, &unique_run_id("rust-dem"));
    assert_eq!(finished.code, Some(0), "{}", finished.stderr);

    let steps = rows(&out.join("steps.csv"), "coupling_step");
    assert!(steps.len() > 100, "{} coupling steps", steps.len());
    assert_eq!(field(steps.last().expect("rows"), 3), 0.0, "ends dry");
    for s in &steps {
        assert_eq!(s[11], "1", "converged: {s:?}");
        assert!(field(s, 12) < 1e-10, "unbalanced force ratio: {s:?}");
        assert_eq!(
            (s[13].as_str(), s[14].as_str(), s[15].as_str()),
            ("0.0", "0", "0")
        );
    }
    // The PNM reads the positions answering steps 0 .. K-2 (the last step's are never read)
    // and logs the largest distance of any particle from its packing position: max |F| / k.
    let answered = &steps[..steps.len() - 1];
    let expected = answered.iter().map(|s| field(s, 8)).fold(0.0, f64::max) / stiffness;
    let log = peer_log(&out, "pnm-proc");
    let measured: f64 = log
        .split("largest_displacement_m=")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .unwrap_or_else(|| panic!("pnm-proc logged no displacement:\n{log}"))
        .parse()
        .expect("displacement");
    assert!(expected > 0.0);
    assert!(
        (measured - expected).abs() <= 1e-6 * expected,
        "largest displacement {measured} m, max |F| / k = {expected} m"
    );
    let run: serde_json::Value =
        serde_json::from_str(&read(&out.join("run.json"))).expect("run.json");
    assert_eq!(run["status"], "completed");
}
