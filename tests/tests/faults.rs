//! Supervision: a dead, hanging or lying peer, and bad input, each end the run with a clear
//! message, a meaningful exit code, intact partial results and no shared memory left behind.

use integration_tests::*;
use protocol::exit_code;
use protocol::services::RunId;
use rand::{Rng, SeedableRng};
use std::time::Duration;

fn no_leftovers(run_id: &str) {
    let files = protocol::resources::leftovers(&RunId::new(run_id).expect("run id"));
    assert!(
        files.is_empty(),
        "iceoryx2 files of run {run_id} left: {files:?}"
    );
}

/// A step chosen at random (seed printed, so a failure can be replayed).
fn random_step(max: u64) -> u64 {
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(7);
    let step = rand_chacha::ChaCha8Rng::seed_from_u64(seed).random_range(1..max);
    eprintln!("seed {seed}: peer dies at step {step}");
    step
}

fn sigkill_at_random_step(victim: &str) {
    let step = random_step(300);
    let flag = vec!["--die-at-step".to_string(), step.to_string()];
    let (pnm_args, dem_args) = if victim == "pnm-proc" {
        (flag, vec![])
    } else {
        (vec![], flag)
    };
    let fixture = Fixture::new(2_000);
    let config = fixture.config(&Setup {
        max_steps: 1_000,
        pnm_args,
        dem_args,
        ..Setup::default()
    });
    let run_id = unique_run_id("kill");
    let finished = run_orchestrator(&config, &fixture.out(), &run_id);
    assert_eq!(
        finished.code,
        Some(i32::from(exit_code::PEER_FAILED)),
        "{}",
        finished.stderr
    );
    let killed = kill_time(&fixture.out().join(victim)).expect("the peer recorded its kill");
    let reaction = finished
        .ended_at
        .duration_since(killed)
        .expect("exit after kill");
    assert!(
        reaction < Duration::from_secs(2),
        "orchestrator took {reaction:?} to stop"
    );
    let message = format!("{victim} (pid");
    assert!(finished.stderr.contains(&message), "{}", finished.stderr);
    assert!(finished.stderr.contains("SIGKILL"), "{}", finished.stderr);
    assert!(
        finished
            .stderr
            .contains(&format!("during coupling step {step}")),
        "{}",
        finished.stderr
    );
    // Everything up to the failing step is on disk, complete.
    assert_eq!(
        completed_steps(&fixture.out()),
        (0..step).collect::<Vec<_>>()
    );
    let run = std::fs::read_to_string(fixture.out().join("run.json")).expect("run.json");
    assert!(run.contains("\"status\": \"failed\""), "{run}");
    no_leftovers(&run_id);
}

#[test]
fn sigkill_of_the_pnm_stops_the_run() {
    sigkill_at_random_step("pnm-proc");
}

#[test]
fn sigkill_of_the_dem_stops_the_run() {
    sigkill_at_random_step("dem-proc");
}

fn expect_failure(setup: Setup, code: u8, needles: &[&str]) -> Fixture {
    let fixture = Fixture::new(10);
    let config = fixture.config(&setup);
    let run_id = unique_run_id("fault");
    let finished = run_orchestrator(&config, &fixture.out(), &run_id);
    assert_eq!(finished.code, Some(i32::from(code)), "{}", finished.stderr);
    for needle in needles {
        assert!(
            finished.stderr.contains(needle),
            "missing {needle:?} in:\n{}",
            finished.stderr
        );
    }
    no_leftovers(&run_id);
    fixture
}

#[test]
fn a_hanging_dem_is_a_timeout() {
    let setup = Setup {
        step_timeout_s: 1.0,
        dem_args: vec!["--hang-at-step".into(), "3".into()],
        ..Setup::default()
    };
    let fixture = expect_failure(
        setup,
        exit_code::TIMEOUT,
        &["timed out after 1s waiting for the dem-proc report of coupling step 3"],
    );
    assert_eq!(completed_steps(&fixture.out()), vec![0, 1, 2]);
}

#[test]
fn a_hanging_pnm_is_a_timeout() {
    let setup = Setup {
        step_timeout_s: 1.0,
        pnm_args: vec!["--hang-at-step".into(), "2".into()],
        ..Setup::default()
    };
    expect_failure(
        setup,
        exit_code::TIMEOUT,
        &["waiting for the pnm-proc report of coupling step 2"],
    );
}

#[test]
fn a_first_step_longer_than_the_idle_timeout_is_waited_for() {
    // The orchestrator gives step 0 `[dem] first_load_increments` step timeouts (the DEM
    // relaxes the first load in that many increments); pnm-proc used to give up after 4 step
    // timeouts while a slow DEM was still on that step. Here: step timeout 0.5 s, so 2 s of
    // idle wait, and a DEM that takes 3 s over step 0 (the default 300 increments allow 150 s).
    let dir = tempfile::tempdir().expect("temporary directory");
    let dem = workspace_binary("test-dem").display().to_string();
    let overrides = format!(
        "[coupling]\nmode = \"one-way\"\nmax_steps = 2\nstep_timeout_s = 0.5\n\
         [processes.dem]\nprogram = {dem:?}\nargs = [\"--echo-packing\", \"--pause-at-steps=0\", \"--pause-s=3\"]\n\
         [output]\nvtk = false\n"
    );
    let config = mono37_config(dir.path(), "slow-first-step", &overrides);
    let run_id = unique_run_id("first-step");
    let finished = run_orchestrator(&config, &dir.path().join("out"), &run_id);
    assert_eq!(finished.code, Some(0), "{}", finished.stderr);
    assert_eq!(completed_steps(&dir.path().join("out")), vec![0, 1]);
    no_leftovers(&run_id);
}

#[test]
fn protocol_version_mismatch_is_named() {
    let setup = Setup {
        dem_args: vec!["--protocol-version".into(), "99".into()],
        ..Setup::default()
    };
    expect_failure(
        setup,
        exit_code::PROTOCOL,
        &[&format!(
            "protocol version mismatch: dem-proc speaks version 99, this build speaks {}",
            protocol::messages::PROTOCOL_VERSION
        )],
    );
}

#[test]
fn particle_count_mismatch_in_the_handshake_is_named() {
    let setup = Setup {
        pnm_args: vec!["--particle-offset".into(), "1".into()],
        ..Setup::default()
    };
    expect_failure(
        setup,
        exit_code::PROTOCOL,
        &["particle count mismatch: pnm-proc has 11 particles, dem-proc has 10"],
    );
}

#[test]
fn a_payload_shorter_than_the_handshake_is_refused_by_the_receiver() {
    let setup = Setup {
        pnm_args: vec!["--short-at-step".into(), "4".into()],
        ..Setup::default()
    };
    let fixture = expect_failure(
        setup,
        exit_code::PROTOCOL,
        &[
            "dem-proc (pid",
            "forces of coupling step 4: payload has 29 values, handshake announced 30 (10 particles x 3)",
        ],
    );
    assert_eq!(completed_steps(&fixture.out()), vec![0, 1, 2, 3]);
}

#[test]
fn a_nan_force_is_refused_by_the_receiver() {
    let setup = Setup {
        pnm_args: vec!["--nan-at-step".into(), "1".into()],
        ..Setup::default()
    };
    expect_failure(
        setup,
        exit_code::PROTOCOL,
        &["forces of coupling step 1: particle 5 component 0 is NaN (not finite)"],
    );
}

fn orchestrator_with(config_text: Option<&str>, extra: &[&str]) -> (Option<i32>, String) {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("run.toml");
    if let Some(text) = config_text {
        std::fs::write(&config, text).expect("write config");
    }
    let output = std::process::Command::new(workspace_binary("orchestrator"))
        .arg("run")
        .arg(&config)
        .args(["--out"])
        .arg(dir.path().join("out"))
        .args(extra)
        .output()
        .expect("run orchestrator");
    (
        output.status.code(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn malformed_config_is_refused() {
    let (code, stderr) = orchestrator_with(Some("[run\nname = 1"), &[]);
    assert_eq!(code, Some(i32::from(exit_code::CONFIG)), "{stderr}");
    assert!(
        stderr.contains("invalid config") && stderr.contains("run.toml"),
        "{stderr}"
    );
}

#[test]
fn unknown_config_key_is_named() {
    let (code, stderr) = orchestrator_with(Some("[coupling]\nmax_stepz = 3\n"), &[]);
    assert_eq!(code, Some(i32::from(exit_code::CONFIG)), "{stderr}");
    assert!(stderr.contains("max_stepz"), "{stderr}");
}

#[test]
fn out_of_range_config_value_is_named() {
    let (code, stderr) = orchestrator_with(Some("[coupling]\nstep_timeout_s = -1.0\n"), &[]);
    assert_eq!(code, Some(i32::from(exit_code::CONFIG)), "{stderr}");
    assert!(stderr.contains("coupling.step_timeout_s"), "{stderr}");
}

#[test]
fn missing_config_file_is_named() {
    let (code, stderr) = orchestrator_with(None, &[]);
    assert_eq!(code, Some(i32::from(exit_code::CONFIG)), "{stderr}");
    assert!(stderr.contains("cannot read config file"), "{stderr}");
}

#[test]
fn missing_packing_file_is_named() {
    let (code, stderr) = orchestrator_with(Some("[run]\npacking = \"nowhere.csv\"\n"), &[]);
    assert_eq!(code, Some(i32::from(exit_code::INPUT)), "{stderr}");
    assert!(
        stderr.contains("cannot read packing file") && stderr.contains("nowhere.csv"),
        "{stderr}"
    );
}

#[test]
fn missing_peer_program_is_named() {
    let fixture = Fixture::new(10);
    let config = fixture.config(&Setup::default());
    let text = std::fs::read_to_string(&config).expect("config");
    let text = text.replacen(
        &workspace_binary("test-dem").display().to_string(),
        "/nonexistent/dem",
        1,
    );
    std::fs::write(&config, text).expect("config");
    let run_id = unique_run_id("spawn");
    let finished = run_orchestrator(&config, &fixture.out(), &run_id);
    assert_eq!(
        finished.code,
        Some(i32::from(exit_code::CONFIG)),
        "{}",
        finished.stderr
    );
    assert!(
        finished
            .stderr
            .contains("cannot start dem-proc (/nonexistent/dem)"),
        "{}",
        finished.stderr
    );
    no_leftovers(&run_id);
}

#[test]
fn ctrl_c_stops_in_order_and_keeps_results() {
    let fixture = Fixture::new(100);
    let config = fixture.config(&Setup {
        max_steps: 100_000_000,
        ..Setup::default()
    });
    let run_id = unique_run_id("sigint");
    let child = std::process::Command::new(workspace_binary("orchestrator"))
        .arg("run")
        .arg(&config)
        .arg("--out")
        .arg(fixture.out())
        .arg("--run-id")
        .arg(&run_id)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start orchestrator");
    // Let it run some steps, then interrupt it as a terminal Ctrl-C would.
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while std::fs::read_to_string(fixture.out().join("steps.csv")).map_or(0, |t| t.lines().count())
        < 50
    {
        assert!(std::time::Instant::now() < deadline, "run made no progress");
        std::thread::sleep(Duration::from_millis(20));
    }
    rustix::process::kill_process(
        rustix::process::Pid::from_child(&child),
        rustix::process::Signal::INT,
    )
    .expect("interrupt the orchestrator");
    let output = child.wait_with_output().expect("orchestrator exit");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.code(),
        Some(i32::from(exit_code::INTERRUPTED)),
        "{stderr}"
    );
    let steps = completed_steps(&fixture.out());
    assert!(steps.len() >= 49);
    assert_eq!(steps, (0..steps.len() as u64).collect::<Vec<_>>());
    let run = std::fs::read_to_string(fixture.out().join("run.json")).expect("run.json");
    assert!(run.contains("\"status\": \"interrupted\""), "{run}");
    // Both peers exited by themselves on the Stop command.
    assert!(
        peer_log(&fixture.out(), "dem-proc").contains("verified"),
        "dem-proc did not stop in order"
    );
    no_leftovers(&run_id);
}
