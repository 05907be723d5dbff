//! Checkpoint and restart of a coupled run (docs/restart.md) with the real processes on
//! Mono 37: a SIGKILL of the orchestrator, pnm-proc or the DEM at a random coupling step, then
//! `run --resume`, gives the results directory of an uninterrupted run byte for byte, one-way
//! (real dem-proc) and two-way (real pnm-proc following the particles that `test-dem` moves,
//! with flips); `--resume` refuses a changed config, another packing, a checkpoint of another
//! version, a truncated or a corrupted one, each with its own message; a checkpoint cut while
//! being written leaves the previous one usable.

use integration_tests::*;
use protocol::checkpoint;
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Checkpoints every this many steps in these tests (Mono 37 runs ~150 steps).
const EVERY: u64 = 7;

fn config(dir: &Path, name: &str, every: u64) -> PathBuf {
    mono37_config(
        dir,
        name,
        &format!("[output]\ncheckpoint_every_steps = {every}\ncheckpoint_every_s = 0.0\n"),
    )
}

fn resume(out: &Path, config: Option<&Path>) -> (Option<i32>, String) {
    let mut cmd = std::process::Command::new(workspace_binary("orchestrator"));
    cmd.arg("run");
    if let Some(c) = config {
        cmd.arg(c);
    }
    let output = cmd
        .arg("--resume")
        .arg(out)
        .arg("--run-id")
        .arg(unique_run_id("resume"))
        .env("DRYSIM_LOG", "info")
        .output()
        .expect("start orchestrator");
    (
        output.status.code(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

fn assert_same_results(a: &Path, b: &Path, what: &str) {
    let (fa, fb) = (results_files(a), results_files(b));
    assert_eq!(
        fa.iter().map(|f| &f.0).collect::<Vec<_>>(),
        fb.iter().map(|f| &f.0).collect::<Vec<_>>(),
        "{what}"
    );
    for ((name, x), (_, y)) in fa.iter().zip(&fb) {
        assert!(x == y, "{name} differs: {what}");
    }
}

/// The pid of the child of `parent` whose command name is `name`.
fn child_named(parent: u32, name: &str) -> Option<u32> {
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // pid (comm) state ppid ...
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let comm = &stat[open + 1..close];
        let ppid = stat[close + 2..].split(' ').nth(1);
        if comm == name && ppid.and_then(|p| p.parse::<u32>().ok()) == Some(parent) {
            return Some(pid);
        }
    }
    None
}

fn lines(path: &Path) -> usize {
    std::fs::read_to_string(path).map_or(0, |t| t.lines().count())
}

/// Starts a run, kills `victim` with SIGKILL once at least `step` steps are in steps.csv and
/// a checkpoint exists, and waits until the orchestrator is gone.
fn kill_during_run(config: &Path, out: &Path, victim: &str, step: u64) {
    let run_id = unique_run_id("kill");
    let mut child = orchestrator_run(config, out, &run_id)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start orchestrator");
    let deadline = Instant::now() + Duration::from_secs(600);
    loop {
        assert!(
            Instant::now() < deadline,
            "the run did not reach step {step}"
        );
        if let Ok(Some(status)) = child.try_wait() {
            panic!("the run ended ({status}) before step {step}");
        }
        if lines(&out.join("steps.csv")) > step as usize {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let pid = if victim == "orchestrator" {
        child.id()
    } else {
        child_named(child.id(), victim).expect("the peer is a child of the orchestrator")
    };
    let pid = rustix::process::Pid::from_raw(pid as i32).expect("pid");
    rustix::process::kill_process(pid, rustix::process::Signal::KILL).expect("kill");
    let status = child.wait().expect("wait");
    assert!(!status.success(), "{victim} killed: the run must fail");
    // Peers of a killed orchestrator see their parent change and exit by themselves.
    std::thread::sleep(Duration::from_millis(500));
    let run = protocol::services::RunId::new(&run_id).expect("run id");
    protocol::resources::remove_leftovers(&run);
}

/// The seed the kill steps are drawn with: `DRYSIM_KILL_SEED` when set (to repeat a run),
/// else the clock.
fn kill_seed() -> u64 {
    std::env::var("DRYSIM_KILL_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(1, |d| d.as_nanos() as u64)
        })
}

/// Kills each of `victims` once in its own run of `cfg` (SIGKILL at a step drawn from the seed
/// of [`kill_seed`], after the first checkpoint, `every` steps, and before the last two of the
/// `total` steps of `reference`), resumes, and asserts the results are `reference`'s byte for
/// byte. `label` prefixes the output directories and the messages. Returns the resumed
/// directories, in `victims` order.
fn kill_and_resume_each(
    cfg: &Path,
    reference: &Path,
    (dir, label): (&Path, &str),
    victims: &[&str],
    (every, total): (u64, u64),
) -> Vec<PathBuf> {
    let seed = kill_seed();
    println!("{label}kill steps drawn with seed {seed} (DRYSIM_KILL_SEED={seed} repeats them)");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    victims
        .iter()
        .map(|victim| {
            let step = rng.random_range(every + 1..total - 2);
            println!("{label}{victim}: SIGKILL once {step} steps are written");
            let out = dir.join(format!("{label}{victim}").replace(", ", "-"));
            kill_during_run(cfg, &out, victim, step);
            let (code, stderr) = resume(&out, None);
            assert_eq!(code, Some(0), "{victim} killed after step {step}: {stderr}");
            assert!(stderr.contains("resuming from the checkpoint"), "{stderr}");
            assert_same_results(
                reference,
                &out,
                &format!("{label}{victim} killed after {step} steps, resumed (seed {seed})"),
            );
            out
        })
        .collect()
}

#[test]
fn a_run_killed_at_a_random_step_resumes_to_the_uninterrupted_results_byte_for_byte() {
    let dir = tempfile::tempdir().expect("tempdir");
    let plain = mono37_config(dir.path(), "plain", "[output]\ncheckpoint_every_s = 0.0\n");
    let reference = dir.path().join("reference");
    let finished = run_orchestrator(&plain, &reference, &unique_run_id("ref"));
    assert_eq!(finished.code, Some(0), "{}", finished.stderr);
    assert!(
        !reference.join("checkpoints").exists(),
        "checkpoints off: none written"
    );
    let total = completed_steps(&reference).len() as u64;
    let cfg = config(dir.path(), "every", EVERY);
    kill_and_resume_each(
        &cfg,
        &reference,
        (dir.path(), ""),
        &["orchestrator", "pnm-proc", "dem-proc"],
        (EVERY, total),
    );
}

/// Mono 37 two-way with `test-dem` (checkpoint-capable) moving the five highest particles by
/// about 0.1 of a radius over coupling steps 5 to 24 (`tests/two_way.rs`): the network updates
/// at every ramp step and flips cells. Checkpoints every `every` steps.
fn two_way_config(dir: &Path, name: &str, every: u64) -> PathBuf {
    let mut args: Vec<String> = ["--checkpoints", "--echo-packing", "--move-from-step", "5"]
        .map(String::from)
        .to_vec();
    args.extend(["--move-ramp-steps".into(), "20".into()]);
    for m in [
        "35:4e-5,-3e-5,2e-5",
        "15:-4e-5,2e-5,3e-5",
        "28:3e-5,4e-5,-2e-5",
        "23:-2e-5,-4e-5,-3e-5",
        "18:3e-5,-2e-5,4e-5",
    ] {
        args.extend(["--move".into(), m.into()]);
    }
    let overrides = format!(
        "[coupling]\nmode = \"two-way\"\nmax_steps = 40\n\
         [network]\ndisplacement_threshold_m = 0.0\n\
         [processes.dem]\nprogram = {:?}\nargs = {args:?}\n\
         [output]\ncheckpoint_every_steps = {every}\ncheckpoint_every_s = 0.0\n",
        workspace_binary("test-dem").display().to_string(),
    );
    mono37_config(dir, name, &overrides)
}

/// Two-way: the network follows the DEM (flips, a booked ledger); a kill of any of the three
/// processes at a random step and `--resume` give the uninterrupted results byte for byte.
#[test]
fn a_two_way_run_killed_at_a_random_step_resumes_to_the_uninterrupted_results() {
    let dir = tempfile::tempdir().expect("tempdir");
    let reference = dir.path().join("reference");
    let plain = two_way_config(dir.path(), "plain", 0);
    let finished = run_orchestrator(&plain, &reference, &unique_run_id("ref2"));
    assert_eq!(finished.code, Some(0), "{}", finished.stderr);
    let updates: serde_json::Value =
        serde_json::from_str(&read(&reference.join("pnm-proc/network_updates.json")))
            .expect("network_updates.json");
    assert_eq!(updates["updates"], 20, "{updates}");
    assert!(updates["flips"].as_u64().expect("flips") > 0, "{updates}");
    let total = completed_steps(&reference).len() as u64;
    // Checkpoints every 3 steps: some fall inside the ramp (right after an update, with
    // drying steps since), some after it.
    let every = 3;
    let cfg = two_way_config(dir.path(), "every", every);
    let victims = ["orchestrator", "pnm-proc", "test-dem"];
    let resumed = kill_and_resume_each(
        &cfg,
        &reference,
        (dir.path(), "two-way, "),
        &victims,
        (every, total),
    );
    for out in &resumed {
        let log = peer_log(out, "pnm-proc");
        assert!(log.contains("resumed from a checkpoint"), "{log}");
    }
}

#[test]
fn a_two_way_run_of_the_real_dem_killed_at_a_random_step_resumes_to_the_uninterrupted_results() {
    // dem-proc itself in two-way mode (its positions followed at every step, threshold 0):
    // SIGKILL of dem-proc at a random step, `--resume`, the uninterrupted results byte for byte.
    let dir = tempfile::tempdir().expect("tempdir");
    let two_way = |name: &str, every: u64| {
        mono37_config(
            dir.path(),
            name,
            &format!(
                "[coupling]\nmode = \"two-way\"\nmax_steps = 30\n\
                 [network]\ndisplacement_threshold_m = 0.0\n\
                 [output]\ncheckpoint_every_steps = {every}\ncheckpoint_every_s = 0.0\n"
            ),
        )
    };
    let reference = dir.path().join("reference");
    let finished = run_orchestrator(&two_way("plain", 0), &reference, &unique_run_id("ref3"));
    assert_eq!(finished.code, Some(0), "{}", finished.stderr);
    let updates: serde_json::Value =
        serde_json::from_str(&read(&reference.join("pnm-proc/network_updates.json")))
            .expect("network_updates.json");
    assert!(
        updates["updates"].as_u64().expect("updates") > 0,
        "{updates}"
    );
    let total = completed_steps(&reference).len() as u64;
    let every = 3;
    kill_and_resume_each(
        &two_way("every", every),
        &reference,
        (dir.path(), "two-way, "),
        &["dem-proc"],
        (every, total),
    );
}

#[test]
fn a_run_of_the_implicit_relaxation_killed_at_a_random_step_resumes_to_the_uninterrupted_results() {
    // `[dem] relaxation = "implicit"`: dem-proc's state then holds the Newton solver (the
    // matrix of its factor, made again to the bit on resuming, and the low-rank corrections
    // kept with it). One-way (dem-proc and the orchestrator killed) and two-way (dem-proc
    // killed; positions followed at every step): the uninterrupted results byte for byte.
    let dir = tempfile::tempdir().expect("tempdir");
    let implicit = |name: &str, extra: &str, every: u64| {
        mono37_config(
            dir.path(),
            name,
            &format!(
                "{extra}[dem]\nrelaxation = \"implicit\"\n\
                 [output]\ncheckpoint_every_steps = {every}\ncheckpoint_every_s = 0.0\n"
            ),
        )
    };
    let two_way = "[coupling]\nmode = \"two-way\"\nmax_steps = 30\n\
                   [network]\ndisplacement_threshold_m = 0.0\n";
    for (label, extra, victims, every) in [
        ("implicit, ", "", &["dem-proc", "orchestrator"][..], EVERY),
        ("implicit two-way, ", two_way, &["dem-proc"][..], 3),
    ] {
        let reference = dir
            .path()
            .join(format!("{label}reference").replace(", ", "-"));
        let plain = implicit(&format!("{label}plain").replace(", ", "-"), extra, 0);
        let finished = run_orchestrator(&plain, &reference, &unique_run_id("ref-implicit"));
        assert_eq!(finished.code, Some(0), "{label}{}", finished.stderr);
        let total = completed_steps(&reference).len() as u64;
        let cfg = implicit(&format!("{label}every").replace(", ", "-"), extra, every);
        let resumed = kill_and_resume_each(
            &cfg,
            &reference,
            (dir.path(), label),
            victims,
            (every, total),
        );
        for out in &resumed {
            let log = peer_log(out, "dem-proc");
            assert!(log.contains("resumed from a checkpoint"), "{label}{log}");
        }
    }
}

/// A finished run with checkpoints, copied for each refusal case.
fn finished_run(dir: &Path) -> PathBuf {
    let cfg = config(dir, "every", EVERY);
    let out = dir.join("finished");
    let finished = run_orchestrator(&cfg, &out, &unique_run_id("ckpt"));
    assert_eq!(finished.code, Some(0), "{}", finished.stderr);
    out
}

fn copy_dir(from: &Path, to: &Path) {
    let status = std::process::Command::new("cp")
        .arg("-a")
        .arg(from)
        .arg(to)
        .status()
        .expect("cp");
    assert!(status.success());
}

/// Each refusal of `--resume` (changed config, other config, other packing, other version or
/// build, truncated or corrupted file, no checkpoint) is docs/errors.md E44-E54, run by
/// tests/tests/errors.rs against a finished run like this one; here, what a kill during a
/// checkpoint write leaves behind.
#[test]
fn a_kill_during_a_checkpoint_write_leaves_the_previous_one_usable() {
    let dir = tempfile::tempdir().expect("tempdir");
    let finished = finished_run(dir.path());
    let case = |name: &str| -> PathBuf {
        let out = dir.path().join(name);
        copy_dir(&finished, &out);
        out
    };

    // Exactly one complete checkpoint is kept, at a multiple of the interval.
    let entries: Vec<_> = std::fs::read_dir(finished.join("checkpoints"))
        .expect("checkpoints/")
        .flatten()
        .collect();
    assert_eq!(entries.len(), 1, "the older checkpoints were removed");
    let newest = newest_checkpoint(&finished);
    let steps: u64 = newest
        .file_name()
        .and_then(|n| n.to_str())
        .and_then(|n| n.parse().ok())
        .expect("step directory");
    assert_eq!(steps % EVERY, 0);

    // A kill while the next checkpoint was being written: its staging directory holds half a
    // peer file, the other peer's file is still in its work directory. The previous
    // checkpoint is taken, and the run ends as an uninterrupted one.
    let out = case("cut");
    let next = steps + EVERY;
    let half = std::fs::read(newest_checkpoint(&out).join("pnm-proc.state")).expect("read");
    let staging = out.join("checkpoints").join(format!("{next:09}.tmp"));
    std::fs::create_dir_all(&staging).expect("staging");
    std::fs::write(staging.join("pnm-proc.state"), &half[..half.len() / 3]).expect("half");
    std::fs::write(
        out.join("dem-proc").join(checkpoint::peer_file_name(next)),
        b"DRYSIMCK",
    )
    .expect("stray");
    let (code, stderr) = resume(&out, None);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(!staging.exists(), "the unfinished checkpoint is cleared");
    assert_same_results(&finished, &out, "resumed past a cut checkpoint");
}
