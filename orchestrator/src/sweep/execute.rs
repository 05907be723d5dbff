//! Running the cases of a sweep: which are finished, and the others as child processes
//! (`orchestrator run case.toml --out DIR`), at most `jobs` at a time.

use super::definition::{Case, SharedPacking, Sweep};
use super::SweepError;
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::VecDeque;
use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::Instant;

/// The case's config in its directory.
pub const CASE_CONFIG: &str = "case.toml";
/// The case run's standard output and error.
pub const CASE_LOG: &str = "orchestrator.log";

/// Whether the results directory `dir` holds a completed run (`run.json` says so).
pub fn is_completed(dir: &Path) -> bool {
    run_status(dir).as_deref() == Some("completed")
}

/// `status` of `dir/run.json`, if it can be read.
pub fn run_status(dir: &Path) -> Option<String> {
    let text = std::fs::read_to_string(dir.join("run.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["status"].as_str().map(str::to_string)
}

/// Runs every case of `sweep` that has not completed in `out`; returns how many it started.
/// Stops starting cases once one was interrupted.
pub fn run_cases(sweep: &Sweep, out: &Path, jobs: NonZeroUsize) -> Result<usize, SweepError> {
    let mut queue = VecDeque::new();
    for (index, case) in sweep.cases.iter().enumerate() {
        let dir = out.join(&case.dir);
        if is_completed(&dir) {
            let recorded = std::fs::read_to_string(dir.join(CASE_CONFIG)).unwrap_or_default();
            if recorded != case.config_text {
                return Err(SweepError::CaseChanged(dir));
            }
            tracing::debug!(case = %case.dir.display(), "completed before: skipped");
        } else {
            if dir.exists() {
                move_aside(&dir)?;
            }
            queue.push_back(index);
        }
    }
    let total = queue.len();
    tracing::info!(
        cases = sweep.cases.len(),
        to_run = total,
        jobs = jobs.get(),
        "sweep"
    );
    if total == 0 {
        return Ok(0);
    }
    let program = std::env::current_exe()
        .map_err(|e| SweepError::io("cannot find the orchestrator's own executable", e))?;
    let queue = Mutex::new(queue);
    let stop = AtomicBool::new(false);
    let started = AtomicUsize::new(0);
    let first_error: Mutex<Option<SweepError>> = Mutex::new(None);
    // Generated once, by the first case of its seed to start; the others wait for it.
    let packings: Vec<OnceLock<bool>> = sweep.packings.iter().map(|_| OnceLock::new()).collect();
    let bar = progress_bar(total as u64);
    std::thread::scope(|scope| {
        for _ in 0..jobs.get().min(total) {
            scope.spawn(|| loop {
                if stop.load(Ordering::SeqCst) {
                    break;
                }
                let Some(index) = queue.lock().ok().and_then(|mut q| q.pop_front()) else {
                    break;
                };
                let case = &sweep.cases[index];
                started.fetch_add(1, Ordering::SeqCst);
                let ready = case.packing.is_none_or(|p| {
                    *packings[p].get_or_init(|| match ensure_packing(&sweep.packings[p], out) {
                        Ok(()) => true,
                        Err(e) => {
                            if let Ok(mut first) = first_error.lock() {
                                first.get_or_insert(e);
                            }
                            false
                        }
                    })
                });
                if !ready {
                    // Its seed's packing failed: the error is recorded, the sweep stops.
                    stop.store(true, Ordering::SeqCst);
                    continue;
                }
                let result = run_case(&program, case, &out.join(&case.dir), index);
                match result {
                    Ok(code) => {
                        if code == Some(i32::from(protocol::exit_code::INTERRUPTED)) {
                            stop.store(true, Ordering::SeqCst);
                        }
                    }
                    Err(e) => {
                        stop.store(true, Ordering::SeqCst);
                        if let Ok(mut first) = first_error.lock() {
                            first.get_or_insert(e);
                        }
                    }
                }
                bar.inc(1);
                bar.set_message(case.dir.display().to_string());
            });
        }
    });
    bar.finish_and_clear();
    if let Some(e) = first_error.into_inner().ok().flatten() {
        return Err(e);
    }
    Ok(started.into_inner())
}

/// Generates `packing` in the sweep directory `out` unless it is there complete (its
/// `packing.toml` is written last, and only when it equals the config now).
fn ensure_packing(packing: &SharedPacking, out: &Path) -> Result<(), SweepError> {
    let dir = out.join(&packing.dir);
    let marker = dir.join(SharedPacking::CONFIG);
    let complete = std::fs::read_to_string(&marker).is_ok_and(|t| t == packing.config_text)
        && dir.join("packing").join("packing.csv").is_file();
    if complete {
        tracing::debug!(dir = %dir.display(), "packing generated before: kept");
        return Ok(());
    }
    let io = |what: String| move |e| SweepError::io(what, e);
    let _ = std::fs::remove_file(&marker);
    if dir.join("packing").exists() {
        std::fs::remove_dir_all(dir.join("packing"))
            .map_err(io(format!("cannot remove {}/packing", dir.display())))?;
    }
    std::fs::create_dir_all(dir.join("logs"))
        .map_err(io(format!("cannot create {}/logs", dir.display())))?;
    let config = dir.join("generate.toml");
    std::fs::write(&config, &packing.config_text)
        .map_err(io(format!("cannot write {}", config.display())))?;
    tracing::info!(dir = %dir.display(), "generating the packing of this seed");
    let started = Instant::now();
    crate::run::generate_packing(&config, &dir).map_err(|e| SweepError::Packing {
        dir: dir.clone(),
        source: Box::new(e),
    })?;
    let seconds = started.elapsed().as_secs_f64();
    let timing = dir.join(SharedPacking::TIMING);
    crate::results_dir::write_json_atomic(&timing, &serde_json::json!({ "wall_s": seconds }))
        .map_err(io(format!("cannot write {}", timing.display())))?;
    std::fs::rename(&config, &marker).map_err(io(format!("cannot write {}", marker.display())))?;
    tracing::info!(dir = %dir.display(), seconds, "packing generated");
    Ok(())
}

/// Runs one case to its end: `case.toml` written into `dir`, then `orchestrator run` with its
/// output in `orchestrator.log`. Returns the run's exit code (`None`: killed by a signal).
fn run_case(
    program: &Path,
    case: &Case,
    dir: &Path,
    index: usize,
) -> Result<Option<i32>, SweepError> {
    std::fs::create_dir_all(dir)
        .map_err(|e| SweepError::io(format!("cannot create {}", dir.display()), e))?;
    let config = dir.join(CASE_CONFIG);
    std::fs::write(&config, &case.config_text)
        .map_err(|e| SweepError::io(format!("cannot write {}", config.display()), e))?;
    let log_path = dir.join(CASE_LOG);
    let log = std::fs::File::create(&log_path)
        .map_err(|e| SweepError::io(format!("cannot write {}", log_path.display()), e))?;
    let log_err = log
        .try_clone()
        .map_err(|e| SweepError::io(format!("cannot write {}", log_path.display()), e))?;
    // Unique among the sweeps running on this machine: the sweep's pid and the case.
    let run_id = format!("sweep{}-{index}", std::process::id());
    tracing::info!(case = %case.dir.display(), "started");
    let started = Instant::now();
    let status = std::process::Command::new(program)
        .arg("run")
        .arg(&config)
        .arg("--out")
        .arg(dir)
        .arg("--run-id")
        .arg(&run_id)
        .stdin(std::process::Stdio::null())
        .stdout(log)
        .stderr(log_err)
        .status()
        .map_err(|e| SweepError::io(format!("cannot start {}", program.display()), e))?;
    let seconds = started.elapsed().as_secs_f64();
    if status.success() {
        tracing::info!(case = %case.dir.display(), seconds, "completed");
    } else {
        tracing::warn!(case = %case.dir.display(), %status, log = %log_path.display(), "did not complete");
    }
    Ok(status.code())
}

/// Renames the unfinished case directory `dir` to the first free `<dir>.attempt-<k>`.
fn move_aside(dir: &Path) -> Result<(), SweepError> {
    let aside = (1u32..)
        .map(|k| {
            let mut name = dir.as_os_str().to_owned();
            name.push(format!(".attempt-{k}"));
            PathBuf::from(name)
        })
        .find(|p| !p.exists())
        .unwrap_or_else(|| dir.with_extension("attempt"));
    tracing::warn!(
        case = %dir.display(),
        status = run_status(dir).as_deref().unwrap_or("no run.json"),
        moved_to = %aside.display(),
        "did not complete before: run again"
    );
    std::fs::rename(dir, &aside)
        .map_err(|e| SweepError::io(format!("cannot move {} aside", dir.display()), e))
}

fn progress_bar(cases: u64) -> ProgressBar {
    let bar = ProgressBar::new(cases);
    bar.set_style(
        ProgressStyle::with_template("{spinner} case {pos}/{len} [{elapsed_precise}] {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    bar
}
