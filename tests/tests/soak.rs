//! Soak: many coupling steps of the test peers (one-way) with no growth of open files, of the
//! run's /dev/shm entries or of any process's memory — the orchestrator's included: it keeps
//! nothing per step (the plots and `.pvd` series read the step history back from the tables at
//! the end). Measured at 20 % and at 90 % of the run and printed; the assertions are on
//! growth, never on time.
//! `DRYSIM_SOAK_STEPS` sets the length (default 20 000 here; 1e6 for the long soak:
//! `DRYSIM_SOAK_STEPS=1000000 cargo test --release -p integration-tests --test soak`).

use integration_tests::*;
use std::path::Path;
use std::time::{Duration, Instant};

#[derive(Clone, Copy, Debug)]
struct Sample {
    /// Resident memory of each process, bytes: orchestrator, pnm, dem.
    rss: [u64; 3],
    /// Open file descriptors of each.
    fds: [usize; 3],
    /// /dev/shm entries of the run.
    shm: usize,
}

fn rss(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

fn fds(pid: u32) -> usize {
    std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, |d| d.count())
}

/// Children of `parent` named `name`.
fn child(parent: u32, name: &str) -> Option<u32> {
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: u32 = e.file_name().to_string_lossy().parse().ok()?;
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
        let (open, close) = (stat.find('(')?, stat.rfind(')')?);
        let ppid: u32 = stat[close + 2..].split(' ').nth(1)?.parse().ok()?;
        (stat[open + 1..close] == *name && ppid == parent).then_some(pid)
    })
}

fn shm_entries(run_id: &str) -> usize {
    let prefix = format!("ds_{run_id}_");
    std::fs::read_dir("/dev/shm").map_or(0, |d| {
        d.flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .count()
    })
}

fn steps_written(out: &Path) -> usize {
    std::fs::read_to_string(out.join("steps.csv"))
        .map_or(0, |t| t.lines().count().saturating_sub(1))
}

#[test]
fn many_coupling_steps_grow_no_files_no_shared_memory_and_no_peer_memory() {
    let steps: u64 = std::env::var("DRYSIM_SOAK_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_000);
    let fixture = Fixture::new(64);
    // The samples are taken while test-dem pauses at 20 % and 90 % of the run: a fast run
    // would otherwise be over before the sampler sees it there.
    let sample_at = [steps / 5, steps * 9 / 10];
    const PAUSE_S: f64 = 3.0;
    let config = fixture.config(&Setup {
        mode: "one-way",
        max_steps: steps,
        dem_args: vec![
            format!("--pause-at-steps={},{}", sample_at[0], sample_at[1]),
            format!("--pause-s={PAUSE_S}"),
        ],
        ..Setup::default()
    });
    let out = fixture.out();
    let run_id = unique_run_id("soak");
    let mut orchestrator = orchestrator_run(&config, &out, &run_id)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start orchestrator");
    let pid = orchestrator.id();
    let deadline = Instant::now() + Duration::from_secs(3600);
    let mut samples = Vec::new();
    for target in sample_at {
        let target = target as usize;
        while steps_written(&out) < target {
            assert!(Instant::now() < deadline, "no progress");
            assert!(
                orchestrator.try_wait().expect("wait").is_none(),
                "the run ended early"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        let pnm = child(pid, "test-pnm").expect("test-pnm");
        let dem = child(pid, "test-dem").expect("test-dem");
        let s = Sample {
            rss: [rss(pid), rss(pnm), rss(dem)],
            fds: [fds(pid), fds(pnm), fds(dem)],
            shm: shm_entries(&run_id),
        };
        let n = steps_written(&out);
        assert_eq!(n, target, "sampled while test-dem pauses at step {target}");
        println!("after {n} steps: {s:?}");
        samples.push((n, s));
    }
    let status = orchestrator.wait().expect("wait");
    assert!(status.success(), "{status}");
    assert_eq!(
        shm_entries(&run_id),
        0,
        "the run's shared memory is removed"
    );
    let ((n0, a), (n1, b)) = (samples[0], samples[1]);
    assert_eq!(a.fds, b.fds, "open files");
    assert_eq!(a.shm, b.shm, "/dev/shm entries");
    const MIB: u64 = 1 << 20;
    for (i, name) in [(0, "orchestrator"), (1, "test-pnm"), (2, "test-dem")] {
        assert!(
            b.rss[i] <= a.rss[i] + MIB,
            "{name} grew from {} to {} bytes over {} steps",
            a.rss[i],
            b.rss[i],
            n1 - n0
        );
    }
    println!(
        "orchestrator growth {} bytes over {} steps ({:.1} B/step)",
        b.rss[0].saturating_sub(a.rss[0]),
        n1 - n0,
        b.rss[0].saturating_sub(a.rss[0]) as f64 / (n1 - n0) as f64
    );
}
