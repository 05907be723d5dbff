//! External DEM engines in real coupled runs: the Python peer of `examples/python_dem` and
//! LAMMPS over MPI (`adapters/lammps`), each installed by its own setup script into a pinned
//! virtual environment under `target/` (cached: a second call does nothing).
//!
//! One-way coupling: the forces do not depend on the DEM, so `forces.csv` must equal dem-proc's
//! byte for byte whatever plays the DEM role. LAMMPS is also checked against dem-proc under the
//! same load (the same trajectory bit for bit, then bond normal forces at equilibrium), for
//! equal results with 1 and 2 ranks, for settings it refuses, and for clean ends when a rank or
//! mpirun dies; its bond kernel against pair_law.py and dem-proc's pair law.

use integration_tests::*;
use protocol::exit_code;
use protocol::services::RunId;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .canonicalize()
        .expect("repository root")
}

/// Runs a setup script once per test process; panics with its output if it fails.
fn setup(script: &str, done: &'static OnceLock<()>) {
    done.get_or_init(|| {
        let out = Command::new(repo().join(script))
            .output()
            .unwrap_or_else(|e| panic!("cannot run {script}: {e}"));
        assert!(
            out.status.success(),
            "{script} failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    });
}

fn python_peer() -> PathBuf {
    static DONE: OnceLock<()> = OnceLock::new();
    setup("examples/python_dem/setup.sh", &DONE);
    repo().join("examples/python_dem/run-dem.sh")
}

fn lammps() -> PathBuf {
    static DONE: OnceLock<()> = OnceLock::new();
    setup("adapters/lammps/setup.sh", &DONE);
    repo().join("adapters/lammps/drysim-lammps")
}

/// A Mono 100 config (the committed packing) in `dir`: `extra` TOML lines are appended, and the
/// DEM is `program args` when given.
fn mono100(dir: &Path, name: &str, extra: &str, dem: Option<(&Path, &[&str])>) -> PathBuf {
    let packings = repo().join("configs/packings/mono100.csv");
    let mut text = format!(
        "[run]\nname = \"{name}\"\nseed = 100\npacking = {p:?}\n\n[network]\nboundary_layer_packing = {p:?}\nboundary_layer_thickness = 2.4e-3\n\n",
        p = packings.display().to_string()
    );
    text.push_str(extra);
    if let Some((program, args)) = dem {
        let args: Vec<String> = args.iter().map(|a| format!("{a:?}")).collect();
        text.push_str(&format!(
            "\n[processes.dem]\nprogram = {:?}\nargs = [{}]\n",
            program.display().to_string(),
            args.join(", ")
        ));
    }
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("write config");
    path
}

/// The calibration preset, coupling every 0.05 of saturation (21 steps to dry). The step
/// timeout is 10 minutes, not 60 s: MPI ranks poll while they wait for each other, and on a
/// loaded machine (CI, other jobs) two ranks on two busy cores have taken longer than a minute
/// for one relaxation. The first load in one jump (`first_load_increments = 1`): it breaks
/// bonds on every engine in the first step, which the comparisons between engines need, and
/// spares the Python peer the ramp's 30 s (the ramp has its own test below).
const CALIBRATION: &str = "[coupling]\nsaturation_interval = 0.05\nstep_timeout_s = 600\n{mode}\n[dem]\nstrength_scale = 1e-3\nfirst_load_increments = 1\n";

fn calibration(mode: &str, max_steps: Option<u64>) -> String {
    let mut lines = format!("mode = \"{mode}\"\n");
    if let Some(m) = max_steps {
        lines.push_str(&format!("max_steps = {m}\n"));
    }
    CALIBRATION.replace("{mode}\n", &lines)
}

fn run_ok(config: &Path, out: &Path, tag: &str) -> String {
    let run_id = unique_run_id(tag);
    let finished = run_orchestrator(config, out, &run_id);
    assert_eq!(finished.code, Some(0), "{tag}: {}", finished.stderr);
    let left = protocol::resources::leftovers(&RunId::new(&run_id).expect("run id"));
    assert!(left.is_empty(), "{tag} left {left:?}");
    run_id
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn damage(out: &Path) -> serde_json::Value {
    serde_json::from_str(&read(&out.join("damage.json"))).expect("damage.json")
}

/// Centres of `positions.csv` (`id,x,y,z`, written by both external engines at the end).
fn positions(path: &Path) -> Vec<[f64; 3]> {
    read(path)
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .skip(1)
                .map(|x| x.parse().expect("x"))
                .collect();
            [v[0], v[1], v[2]]
        })
        .collect()
}

#[test]
fn python_peer_runs_one_way_and_two_way_and_leaves_the_forces_untouched() {
    let program = python_peer();
    let dir = tempfile::tempdir().expect("tempdir");
    let reference = mono100(dir.path(), "ref", &calibration("one-way", Some(8)), None);
    let one_way = mono100(
        dir.path(),
        "py1",
        &calibration("one-way", Some(8)),
        Some((&program, &[])),
    );
    let two_way = mono100(
        dir.path(),
        "py2",
        &calibration("two-way", Some(4)),
        Some((&program, &[])),
    );
    let (r, a, b) = (
        dir.path().join("r"),
        dir.path().join("a"),
        dir.path().join("b"),
    );
    run_ok(&reference, &r, "ref");
    run_ok(&one_way, &a, "py-one-way");
    run_ok(&two_way, &b, "py-two-way");
    assert_eq!(
        std::fs::read(a.join("forces.csv")).expect("forces"),
        std::fs::read(r.join("forces.csv")).expect("forces"),
        "one-way forces depend only on the PNM"
    );
    let (d_ref, d_py) = (damage(&r), damage(&a));
    assert_eq!(d_py["bonds_initiated"], d_ref["bonds_initiated"]);
    assert_eq!(d_py["coupling_steps"], 8);
    // The peer is a DEM: the calibration load breaks bonds, as in dem-proc, and the relaxation
    // converges at every step.
    assert!(d_py["bonds_broken"].as_u64().expect("broken") > 0);
    assert!(d_ref["bonds_broken"].as_u64().expect("broken") > 0);
    let steps = read(&a.join("steps.csv"));
    for row in steps.lines().skip(1) {
        let f: Vec<&str> = row.split(',').collect();
        assert_eq!(f[11], "1", "converged: {row}");
    }
    // Two-way: positions went back every step and the particles moved under the forces.
    assert_eq!(damage(&b)["coupling_steps"], 4);
    // The packing's columns are id,x,y,z,radius: the first three after the id are the centre.
    let x0 = positions(&repo().join("configs/packings/mono100.csv"));
    let x1 = positions(&b.join("dem-proc/positions.csv"));
    let moved = x0
        .iter()
        .zip(&x1)
        .map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(
        moved > 0.0 && moved < 1e-4,
        "largest displacement {moved} m"
    );
}

/// Runs `command`; its standard output, or a panic with its output if it fails.
fn succeeded(command: &mut Command) -> Vec<u8> {
    let out = command
        .output()
        .unwrap_or_else(|e| panic!("cannot run {command:?}: {e}"));
    assert!(
        out.status.success(),
        "{command:?} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// The interpreter of the Python peer's virtual environment (set up by `python_peer`).
fn python_interpreter() -> PathBuf {
    python_peer();
    repo().join("target/python-dem-venv/bin/python")
}

#[test]
fn python_peer_relaxation_rules_equal_dem_procs() {
    // dem.py's own unit tests (examples/python_dem/test_dem.py): dem-proc's cascade case, where
    // the absolute criterion ends the relaxation after the first break and `follow_cascades`
    // follows it to the second.
    succeeded(
        Command::new(python_interpreter()).arg(repo().join("examples/python_dem/test_dem.py")),
    );
}

/// `[dem]` keys only dem-proc reads: its relaxation numerics and threads. The Python peers,
/// the Yade peer and the LAMMPS adapter explicitly relax and have no such setting.
const DEM_PROC_ONLY_KEYS: [&str; 6] = [
    "relaxation",
    "implicit_step_limit",
    "implicit_iterations",
    "implicit_refresh_ratio",
    "threads",
    "parallel_min_particles",
];

#[test]
fn the_python_peers_dem_defaults_are_run_configs() {
    // drysim_peer.DEM_DEFAULTS fills in the keys a hand-written config leaves out; a key the
    // peers do not know (as `follow_cascades` once was) would be silently ignored there. Every
    // key of run-config's DemConfig is in it with the same default, except dem-proc's own.
    let script = "import json, sys; sys.path.insert(0, sys.argv[1]); \
                  from drysim_peer import DEM_DEFAULTS; print(json.dumps(DEM_DEFAULTS))";
    let out = succeeded(
        Command::new(python_interpreter())
            .args(["-c", script])
            .arg(repo().join("examples/python_dem")),
    );
    let python: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&out).expect("DEM_DEFAULTS as JSON");
    let rust = serde_json::to_value(run_config::DemConfig::default()).expect("DemConfig");
    let rust = rust.as_object().expect("DemConfig is a table");
    for (key, value) in rust {
        if DEM_PROC_ONLY_KEYS.contains(&key.as_str()) {
            assert!(!python.contains_key(key), "{key} is dem-proc's own");
            continue;
        }
        let got = python
            .get(key)
            .unwrap_or_else(|| panic!("[dem] {key} missing from DEM_DEFAULTS"));
        let same = match (got.as_f64(), value.as_f64()) {
            (Some(a), Some(b)) => a == b,
            _ => got == value,
        };
        assert!(same, "[dem] {key}: DEM_DEFAULTS {got}, run-config {value}");
    }
    for key in python.keys() {
        assert!(
            rust.contains_key(key),
            "DEM_DEFAULTS has {key}, run-config does not"
        );
    }
}

#[test]
fn the_first_load_ramped_breaks_none_of_the_bonds_its_jump_breaks_on_every_engine() {
    // Mono 100 at 1.5e-3 of Tab. 4.1's strengths, one coupling step (the saturated aggregate's
    // forces): in one jump every engine's relaxation breaks bonds on its way to an equilibrium
    // at which, reached in 30 relaxed increments, every bond holds (docs/dem.md, "The first
    // load"; dem-proc's counts: 9 and 0).
    let dir = tempfile::tempdir().expect("tempdir");
    let (python, lammps) = (python_peer(), lammps());
    let no_args: &[&str] = &[];
    let engines = [
        ("dem-proc", None),
        ("python", Some((python.as_path(), no_args))),
        ("lammps", Some((lammps.as_path(), &["--np", "1"][..]))),
    ];
    for (name, program) in engines {
        let mut broken = Vec::new();
        for increments in [1, 30] {
            let extra = format!(
                "[coupling]\nmax_steps = 1\nstep_timeout_s = 600\n[dem]\nstrength_scale = 1.5e-3\nfirst_load_increments = {increments}\n"
            );
            let tag = format!("ramp-{name}-{increments}");
            let config = mono100(dir.path(), &tag, &extra, program);
            let out = dir.path().join(&tag);
            run_ok(&config, &out, &tag);
            broken.push(damage(&out)["bonds_broken"].as_u64().expect("broken"));
        }
        assert!(broken[0] > 0, "{name}: the jump broke no bond");
        assert_eq!(broken[1], 0, "{name}: the ramp broke bonds");
    }
}

#[test]
fn lammps_one_way_forces_equal_dem_proc_and_one_and_two_ranks_agree() {
    let program = lammps();
    let dir = tempfile::tempdir().expect("tempdir");
    let extra = calibration("one-way", None);
    let reference = mono100(dir.path(), "ref", &extra, None);
    let np1 = mono100(dir.path(), "np1", &extra, Some((&program, &["--np", "1"])));
    let np2 = mono100(dir.path(), "np2", &extra, Some((&program, &["--np", "2"])));
    let outs: Vec<PathBuf> = ["r", "n1", "n2"]
        .iter()
        .map(|n| dir.path().join(n))
        .collect();
    for (config, out) in [&reference, &np1, &np2].iter().zip(&outs) {
        run_ok(config, out, "lammps-one-way");
    }
    let forces = std::fs::read(outs[0].join("forces.csv")).expect("forces");
    for out in &outs[1..] {
        assert_eq!(
            std::fs::read(out.join("forces.csv")).expect("forces"),
            forces
        );
        assert_eq!(
            damage(out)["bonds_initiated"],
            damage(&outs[0])["bonds_initiated"]
        );
        assert!(damage(out)["bonds_broken"].as_u64().expect("broken") > 0);
    }
    // 1 and 2 ranks: the same broken bonds (ids, steps, modes, contact points), the same
    // iterations, xi and utilisations per step, and the same final centres within 1e-9 of the
    // largest displacement (the adapter's sums do not depend on the rank count:
    // docs/external-engines.md, "Rank counts").
    for name in ["bonds.csv", "steps.csv"] {
        assert_eq!(
            read(&outs[1].join(name)),
            read(&outs[2].join(name)),
            "{name} differs between 1 and 2 ranks"
        );
    }
    let x0 = positions(&repo().join("configs/packings/mono100.csv"));
    let (x1, x2) = (
        positions(&outs[1].join("dem-proc/positions.csv")),
        positions(&outs[2].join("dem-proc/positions.csv")),
    );
    let largest = |a: &[[f64; 3]], b: &[[f64; 3]]| {
        a.iter()
            .zip(b)
            .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
            .fold(0.0, f64::max)
    };
    let moved = largest(&x0, &x1);
    assert!(moved > 0.0);
    let apart = largest(&x1, &x2);
    assert!(
        apart <= 1e-9 * moved,
        "1 and 2 ranks {apart} m apart, moved {moved} m"
    );
}

/// Bond normal forces k_n (d0 - d) at the centres `x` of one equilibrium.
fn bond_normal_forces(x: &[[f64; 3]]) -> Vec<f64> {
    let packing = protocol::packing::Packing::read(&repo().join("configs/packings/mono100.csv"))
        .expect("packing");
    let s = packing.spheres();
    let e = run_config::DemConfig::default().young_modulus;
    let mut out = Vec::new();
    let dist = |a: [f64; 3], b: [f64; 3]| {
        let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    };
    for i in 0..s.len() {
        for j in i + 1..s.len() {
            let d0 = dist(s[i].centre, s[j].centre);
            if d0 <= s[i].radius + s[j].radius {
                let kn = 2.0 * e * s[i].radius * s[j].radius / (s[i].radius + s[j].radius);
                out.push(kn * (d0 - dist(x[i], x[j])));
            }
        }
    }
    out
}

/// The points of a `vtk/bonds_*.vtp` frame (dem-proc writes shortest round-trip doubles).
fn frame_points(path: &Path) -> Vec<[f64; 3]> {
    let text = read(path);
    let start = text.find("<Points>").expect("<Points>");
    let body = &text[start..];
    let open = body.find('>').expect(">") + 1;
    let values = &body[open..];
    let values = &values[values.find('>').expect("DataArray") + 1..];
    let values = &values[..values.find('<').expect("</DataArray>")];
    let v: Vec<f64> = values
        .split_whitespace()
        .map(|x| x.parse().expect("number"))
        .collect();
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

#[test]
fn lammps_follows_dem_procs_trajectory_bit_for_bit_and_agrees_on_an_equilibrium() {
    let program = lammps();
    let dir = tempfile::tempdir().expect("tempdir");
    // The same model, step for step: 100 iterations of the calibration load (bonds, walls,
    // damping, integration; before any pair that was never bonded touches, which LAMMPS's
    // pair granular computes with other roundings: docs/external-engines.md).
    // The load in one jump: the ramp's first increments would be the 100 iterations compared.
    let extra = "[coupling]\nmax_steps = 1\nstep_timeout_s = 600\n[dem]\nstrength_scale = 1e-3\nmax_iterations = 100\nfirst_load_increments = 1\n";
    let reference = mono100(dir.path(), "tref", extra, None);
    let engine = mono100(dir.path(), "tlmp", extra, Some((&program, &["--np", "1"])));
    let (r, l) = (dir.path().join("tr"), dir.path().join("tl"));
    run_ok(&reference, &r, "traj-ref");
    run_ok(&engine, &l, "traj-lammps");
    let a = frame_points(&r.join("vtk/bonds_000000.vtp"));
    let b = positions(&l.join("dem-proc/positions.csv"));
    let x0 = positions(&repo().join("configs/packings/mono100.csv"));
    assert!(
        a.iter().zip(&x0).any(|(p, q)| p != q),
        "the particles moved"
    );
    for (k, (p, q)) in a.iter().zip(&b).enumerate() {
        let same = (0..3).all(|c| p[c].to_bits() == q[c].to_bits());
        assert!(same, "particle {k}: dem-proc {p:?}, LAMMPS {q:?}");
    }
    // Tab. 4.1 strengths (no bond breaks), the first coupling step's load, relaxed to xi < tol.
    let extra = "[coupling]\nmax_steps = 1\nstep_timeout_s = 600\n";
    let reference = mono100(dir.path(), "ref", extra, None);
    let engine = mono100(dir.path(), "lmp", extra, Some((&program, &["--np", "1"])));
    let (r, l) = (dir.path().join("r"), dir.path().join("l"));
    run_ok(&reference, &r, "eq-ref");
    run_ok(&engine, &l, "eq-lammps");
    let a = bond_normal_forces(&frame_points(&r.join("vtk/bonds_000000.vtp")));
    let b = bond_normal_forces(&positions(&l.join("dem-proc/positions.csv")));
    assert_eq!(a.len(), b.len());
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let diff: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x - y).collect();
    let relative = norm(&diff) / norm(&a);
    let max_a = a.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let max_b = b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    eprintln!("bond normal forces: relative L2 difference {relative:.4}, max {max_a:.4e} vs {max_b:.4e} N");
    // Stated tolerance (docs/external-engines.md): 3 % in L2 over all bonds, 0.5 % on the
    // largest bond force; measured 1.6 % and 0.01 %. Two equilibria, not one: both engines
    // stop at the first check with xi < tol, and the mechanisms of the aggregate make where
    // they stop depend on roundings.
    assert!(relative < 0.03, "relative L2 difference {relative}");
    assert!((max_a - max_b).abs() < 0.005 * max_a, "{max_a} vs {max_b}");
}

#[test]
fn lammps_adapter_refuses_settings_it_cannot_honour() {
    let program = lammps();
    let dir = tempfile::tempdir().expect("tempdir");
    let config = mono100(
        dir.path(),
        "refused",
        "[dem]\ntime_step_safety = 0.9\n",
        Some((&program, &["--np", "2"])),
    );
    let out = dir.path().join("out");
    let run_id = unique_run_id("refuse");
    let finished = run_orchestrator(&config, &out, &run_id);
    assert_eq!(
        finished.code,
        Some(i32::from(exit_code::CONFIG)),
        "{}",
        finished.stderr
    );
    assert!(
        finished.stderr.contains("time_step_safety"),
        "{}",
        finished.stderr
    );
    assert!(protocol::resources::leftovers(&RunId::new(&run_id).expect("id")).is_empty());
}

/// Pids of the processes whose command line contains `needle` and the run id.
fn pids_with(needle: &str, run_id: &str) -> Vec<i32> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|e| {
            let pid: i32 = e.file_name().to_str()?.parse().ok()?;
            let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
            let text = String::from_utf8_lossy(&cmd).replace('\0', " ");
            (text.contains(needle) && text.contains(run_id)).then_some(pid)
        })
        .collect()
}

/// The MPI rank of a process, from its environment (hydra sets PMI_RANK).
fn rank_of(pid: i32) -> Option<u32> {
    let env = std::fs::read(format!("/proc/{pid}/environ")).ok()?;
    env.split(|&b| b == 0)
        .find_map(|kv| kv.strip_prefix(b"PMI_RANK="))
        .and_then(|v| std::str::from_utf8(v).ok()?.parse().ok())
}

/// Starts a long two-rank run, kills the process `victim` picks once 3 steps are on disk, and
/// checks the clean end: exit 7 naming dem-proc, complete steps kept, no shared memory and no
/// process of the run left.
fn kill_during_run(tag: &str, victim: impl Fn(&str) -> Option<i32>) {
    let program = lammps();
    let dir = tempfile::tempdir().expect("tempdir");
    let config = mono100(
        dir.path(),
        tag,
        // One jump: three steps on disk quickly, what this test waits for.
        "[dem]\nstrength_scale = 1e-3\nfirst_load_increments = 1\n",
        Some((&program, &["--np", "2"])),
    );
    let out = dir.path().join("out");
    let run_id = unique_run_id(tag);
    let child = Command::new(workspace_binary("orchestrator"))
        .args(["run", &config.display().to_string(), "--out"])
        .arg(&out)
        .args(["--run-id", &run_id])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("orchestrator");
    let started = Instant::now();
    let pid = loop {
        assert!(
            started.elapsed() < Duration::from_secs(180),
            "{tag}: no 3 steps"
        );
        let lines = std::fs::read_to_string(out.join("steps.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if lines > 3 {
            if let Some(pid) = victim(&run_id) {
                break pid;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let victim_pid = rustix::process::Pid::from_raw(pid).expect("a process id is positive");
    rustix::process::kill_process(victim_pid, rustix::process::Signal::KILL)
        .expect("the victim is alive");
    let output = child.wait_with_output().expect("orchestrator");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.code(),
        Some(i32::from(exit_code::PEER_FAILED)),
        "{tag}: {stderr}"
    );
    assert!(stderr.contains("dem-proc (pid"), "{tag}: {stderr}");
    let steps = completed_steps(&out);
    assert!(steps.len() >= 3, "{tag}: {} steps kept", steps.len());
    assert_eq!(steps, (0..steps.len() as u64).collect::<Vec<_>>());
    let run: serde_json::Value = serde_json::from_str(&read(&out.join("run.json"))).expect("json");
    assert_eq!(run["status"], "failed");
    let left = protocol::resources::leftovers(&RunId::new(&run_id).expect("id"));
    assert!(left.is_empty(), "{tag} left {left:?}");
    // Every rank is gone (hydra ends the others; rank 0 also watches the orchestrator).
    let deadline = Instant::now() + Duration::from_secs(10);
    while !pids_with("drysim_lammps.py", &run_id).is_empty() {
        assert!(Instant::now() < deadline, "{tag}: ranks still running");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn killing_a_rank_or_mpirun_stops_the_run_cleanly() {
    let rank = |k: u32| {
        move |run_id: &str| {
            pids_with("drysim_lammps.py", run_id)
                .into_iter()
                .find(|&p| rank_of(p) == Some(k) && !is_mpirun(p))
        }
    };
    kill_during_run("kill-rank1", rank(1));
    kill_during_run("kill-rank0", rank(0));
    kill_during_run("kill-mpirun", |run_id| {
        pids_with("drysim_lammps.py", run_id)
            .into_iter()
            .find(|&p| is_mpirun(p))
    });
}

fn is_mpirun(pid: i32) -> bool {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|c| {
            c.split(|&b| b == 0)
                .next()
                .is_some_and(|a| a.ends_with(b"mpirun"))
        })
        .unwrap_or(false)
}

#[test]
fn a_results_directory_that_holds_a_run_is_refused_with_its_own_exit_code() {
    let fixture = Fixture::new(10);
    let config = fixture.config(&Setup {
        max_steps: 2,
        ..Setup::default()
    });
    let first = run_orchestrator(&config, &fixture.out(), &unique_run_id("exists"));
    assert_eq!(first.code, Some(0), "{}", first.stderr);
    let before = read(&fixture.out().join("run.json"));
    let second = run_orchestrator(&config, &fixture.out(), &unique_run_id("exists"));
    assert_eq!(
        second.code,
        Some(i32::from(exit_code::RESULTS_EXIST)),
        "{}",
        second.stderr
    );
    assert!(
        second.stderr.contains("already holds a run"),
        "{}",
        second.stderr
    );
    assert_eq!(
        read(&fixture.out().join("run.json")),
        before,
        "nothing rewritten"
    );
}

/// One row of `adapters/lammps/check_kernel.py pairs`: a pair's kinematics, stiffnesses, state
/// and strengths (see its docstring for the columns).
struct LawCase {
    row: Vec<f64>,
}

impl LawCase {
    fn v(&self, at: usize) -> dem::nalgebra::Vector3<f64> {
        dem::nalgebra::Vector3::new(self.row[at], self.row[at + 1], self.row[at + 2])
    }

    /// dem-proc's result for this pair under `rule`: the kinematics of its contact loop
    /// (dem/src/engine/contact_loop.rs), then its pair law (dem::contact::PairState::update),
    /// as check_kernel.py's output columns.
    fn dem_proc(
        &self,
        friction_tan: f64,
        dt: f64,
        rule: run_config::ContactAfterBreak,
    ) -> Vec<f64> {
        use dem::contact::{Bond, BondId, BondStrength, PairInput, PairState};
        use dem::nalgebra::Vector3;
        use protocol::messages::BreakMode;
        let (xi, xj, vi, vj, wi, wj) = (
            self.v(0),
            self.v(3),
            self.v(6),
            self.v(9),
            self.v(12),
            self.v(15),
        );
        let r = &self.row;
        let (ri, rj, kn, ks, reference) = (r[18], r[19], r[20], r[21], r[22]);
        let bond = (r[26] > 0.5).then_some(Bond {
            id: BondId(0),
            strength: BondStrength {
                tensile: r[27],
                cohesion: r[28],
            },
        });
        let mut state = PairState {
            shear: self.v(23),
            reference_overlap: reference,
            bond,
        };
        let d = xj - xi;
        let dist2 = d.norm_squared();
        let reach = ri + rj - reference;
        let mut out = vec![0.0; 8];
        let mut mode = 0.0;
        if bond.is_some() || dist2 < reach * reach {
            let dist = dist2.sqrt();
            let n = d * (1.0 / dist);
            let ci = vi + wi.cross(&(n * ri));
            let cj = vj - wj.cross(&(n * rj));
            let vrel = cj - ci;
            let vt = vrel - n * vrel.dot(&n);
            let input = PairInput {
                normal: n,
                overlap: (ri + rj) - dist,
                shear_increment: vt * dt,
            };
            let res = state.update(&input, kn, ks, friction_tan, rule);
            if res.active {
                let f = n * res.normal_force + res.shear_force;
                let arm = n.cross(&res.shear_force);
                out = vec![f.x, f.y, f.z, arm.x, arm.y, arm.z, res.normal_force, 1.0];
            }
            mode = match res.broken.map(|b| b.mode) {
                Some(BreakMode::Tension) => 1.0,
                Some(BreakMode::Shear) => 2.0,
                _ => 0.0,
            };
        } else {
            state.shear = Vector3::zeros();
            state.follow_opening(ri + rj - dist2.sqrt(), rule);
        }
        out.push(mode);
        out.extend([state.shear.x, state.shear.y, state.shear.z]);
        out.push(if state.bond.is_some() { 1.0 } else { 0.0 });
        out.push(state.reference_overlap);
        out
    }
}

/// Random pairs around contact: both sides of the bonding distance, intact and broken, small
/// and large shear forces and strengths, so that every branch of the law is taken.
fn random_law_cases(n: usize, seed: u64) -> Vec<LawCase> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let young = 30e9;
    (0..n)
        .map(|_| {
            let mut g = |lo: f64, hi: f64| rng.random_range(lo..hi);
            let (ri, rj) = (g(0.1e-3, 0.3e-3), g(0.1e-3, 0.3e-3));
            let xi = [g(-1e-3, 1e-3), g(-1e-3, 1e-3), g(-1e-3, 1e-3)];
            let mut dir = [g(-1.0, 1.0), g(-1.0, 1.0), g(-1.0, 1.0)];
            let len = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
            dir.iter_mut().for_each(|c| *c /= len.max(1e-3));
            let reference = if g(0.0, 1.0) < 0.5 { 0.0 } else { g(0.0, 2e-9) };
            let dist = ri + rj - reference + g(-1e-8, 1e-8);
            let kn = 2.0 * young * ri * rj / (ri + rj);
            let shear_scale = kn * 10f64.powf(g(-12.0, -8.0));
            let area = std::f64::consts::PI * ri.min(rj).powi(2);
            let strength = 10f64.powf(g(-3.0, 1.0));
            let mut row = Vec::with_capacity(29);
            row.extend(xi);
            row.extend((0..3).map(|k| xi[k] + dir[k] * dist));
            for scale in [1e-3, 1e-3, 10.0, 10.0] {
                row.extend((0..3).map(|_| g(-scale, scale)));
            }
            row.extend([ri, rj, kn, 0.2 * kn, reference]);
            row.extend((0..3).map(|_| g(-shear_scale, shear_scale)));
            row.push(if g(0.0, 1.0) < 0.7 { 1.0 } else { 0.0 });
            row.extend([4e6 * area * strength, 40e6 * area * strength]);
            LawCase { row }
        })
        .collect()
}

#[test]
fn the_lammps_bond_kernel_and_pair_law_py_equal_dem_procs_pair_law_bit_for_bit() {
    use run_config::ContactAfterBreak;
    lammps();
    let python = repo().join("target/lammps-venv/bin/python");
    let check = repo().join("adapters/lammps/check_kernel.py");
    // The C kernel against pair_law.py on many random pairs (all branches, or it fails).
    succeeded(
        Command::new(&python)
            .arg(&check)
            .args(["random", "20000", "14"]),
    );
    // pair_law.py (and the kernel again) against dem-proc's law on pairs drawn here, under
    // both rules for a broken bond's contact.
    let cases = random_law_cases(2000, 7);
    let (friction_tan, dt) = (30f64.to_radians().tan(), 7.6e-8);
    let dir = tempfile::tempdir().expect("tempdir");
    let input = dir.path().join("pairs.csv");
    let text: Vec<String> = cases
        .iter()
        .map(|c| {
            let cells: Vec<String> = c.row.iter().map(|x| format!("{x:?}")).collect();
            cells.join(",")
        })
        .collect();
    std::fs::write(&input, text.join("\n") + "\n").expect("write pairs");
    for (rule, name) in [
        (ContactAfterBreak::BondingOverlap, "bonding-overlap"),
        (ContactAfterBreak::Reformed, "reformed"),
    ] {
        let output = dir.path().join(format!("out-{name}.csv"));
        succeeded(
            Command::new(&python)
                .arg(&check)
                .arg("pairs")
                .args([&input, &output])
                .args([format!("{friction_tan:?}"), format!("{dt:?}"), name.into()]),
        );
        let rows: Vec<Vec<f64>> = read(&output)
            .lines()
            .map(|l| l.split(',').map(|x| x.parse().expect("number")).collect())
            .collect();
        assert_eq!(rows.len(), cases.len());
        let (mut modes, mut re_formed) = ([0usize; 3], 0);
        for (k, (case, python)) in cases.iter().zip(&rows).enumerate() {
            let rust = case.dem_proc(friction_tan, dt, rule);
            assert_eq!(rust.len(), python.len(), "pair {k}: columns");
            modes[rust[8] as usize] += 1;
            re_formed += usize::from(rust[13] != case.row[22]);
            for (c, (a, b)) in rust.iter().zip(python).enumerate() {
                // Bits, except the sign of a zero (-0.0 == 0.0 adds the same to any sum).
                assert!(
                    a.to_bits() == b.to_bits() || (*a == 0.0 && *b == 0.0),
                    "{name}: pair {k}, column {c}: dem-proc {a:?}, pair_law.py {b:?}"
                );
            }
        }
        assert!(
            modes.iter().all(|&m| m > 0),
            "{name}: modes taken: {modes:?}"
        );
        match rule {
            ContactAfterBreak::BondingOverlap => assert_eq!(re_formed, 0),
            ContactAfterBreak::Reformed => assert!(re_formed > 0, "no reference re-formed"),
        }
    }
}
