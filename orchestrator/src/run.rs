//! One coupled run, stage by stage: config -> results directory -> peers -> handshake ->
//! coupling loop -> stop -> cleanup. Every way out goes through the same shutdown, so peers are
//! stopped, iceoryx2 resources removed and `run.json` written whatever happened.

use crate::damage::DamageSummary;
use crate::error::{RunError, Stage};
use crate::exchange::Exchange;
use crate::results::{Results, RunSummary, Timings, Versions};
use crate::supervisor::{default_program, Peer};
use indicatif::{ProgressBar, ProgressStyle};
use protocol::config::{ProcessCommand, RunConfig};
use protocol::messages::{coupling_mode_to_wire, PROTOCOL_VERSION};
use protocol::packing::Packing;
use protocol::services::RunId;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Everything `orchestrator run` was asked to do.
pub struct RunRequest {
    /// The configuration.
    pub config: RunConfig,
    /// Directory relative paths in the config are taken from.
    pub config_dir: PathBuf,
    /// Files `(path relative to config_dir, contents)` written before the run: the embedded
    /// inputs of the built-in default config.
    pub inputs: Vec<(&'static str, &'static str)>,
    /// Results directory.
    pub out: PathBuf,
    /// Run id (names the shared-memory resources).
    pub run_id: RunId,
}

/// How the run ended, for the exit code and the user.
pub struct RunOutcome {
    /// Steps completed.
    pub steps: u64,
    /// The error, if the run did not complete.
    pub error: Option<RunError>,
}

fn resolve(dir: &Path, path: &str) -> PathBuf {
    let p = Path::new(path);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        dir.join(p)
    }
}

fn program_of(cmd: &ProcessCommand, default_name: &str, config_dir: &Path) -> PathBuf {
    if cmd.program.is_empty() {
        default_program(default_name)
    } else if cmd.program.contains('/') {
        resolve(config_dir, &cmd.program)
    } else {
        // A bare name is looked up on PATH, like a shell would.
        PathBuf::from(&cmd.program)
    }
}

/// Runs the coupled simulation. Errors before the results directory exists are returned as
/// `Err`; everything after is recorded in `run.json` and returned in the outcome.
pub fn run(request: RunRequest) -> Result<RunOutcome, RunError> {
    let t0 = Instant::now();
    let cfg = &request.config;
    // A given packing is checked before anything is written; a missing one is generated.
    let given = if cfg.run.packing.is_empty() {
        None
    } else {
        let path = resolve(&request.config_dir, &cfg.run.packing);
        let packing = Packing::read(&path).map_err(|e| RunError::Input(e.to_string()))?;
        Some((path, packing))
    };
    if request.out.join("run.json").exists() {
        return Err(RunError::ResultsExist(format!(
            "results directory {} already holds a run; choose another --out or move it away",
            request.out.display()
        )));
    }
    let mut results = Results::create(&request.out, DamageSummary::new(&cfg.dem))
        .map_err(|e| RunError::io(request.out.display(), e))?;
    for (name, text) in &request.inputs {
        let path = request.config_dir.join(name);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| RunError::io(dir.display(), e))?;
        }
        std::fs::write(&path, text).map_err(|e| RunError::io(path.display(), e))?;
    }
    // The peers read the copy in the results directory, so paths relative to the original
    // config's directory are made absolute in it.
    let cfg = &with_absolute_paths(cfg, &request.config_dir)?;
    let config_path = request.out.join("config.toml");
    let config_text = cfg.to_toml_string();
    std::fs::write(&config_path, &config_text)
        .map_err(|e| RunError::io(config_path.display(), e))?;
    let generate_started = Instant::now();
    let (packing_path, packing) = match given {
        Some(given) => given,
        None => generate_packing(&config_path, results.dir())?,
    };
    let generate_s = generate_started.elapsed().as_secs_f64();
    let config_table: toml::Table = toml::from_str(&config_text).unwrap_or_default();
    let started_unix_s = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let mut summary = RunSummary {
        status: "running".into(),
        error: None,
        exit_code: 0,
        run_id: request.run_id.as_str().to_string(),
        seed: cfg.run.seed,
        steps_completed: 0,
        versions: Versions {
            drysim: env!("CARGO_PKG_VERSION"),
            protocol: PROTOCOL_VERSION,
            iceoryx2: "0.10.0",
        },
        timings: Timings::default(),
        commands: Vec::new(),
        peer_timings: serde_json::Map::new(),
        config: config_table,
        started_unix_s,
    };
    results
        .write_summary(&summary)
        .map_err(|e| RunError::io("run.json", e))?;

    let mut timings = Timings {
        packing_s: generate_s,
        ..Timings::default()
    };
    let mut peers: Vec<Peer> = Vec::new();
    let mut steps_done = 0u64;
    let exchange = Exchange::open(&request.run_id);
    let outcome = match exchange {
        Err(e) => Err(e),
        Ok(mut exchange) => {
            let result = (|| {
                let abs_packing =
                    std::fs::canonicalize(&packing_path).unwrap_or(packing_path.clone());
                let abs_config = std::fs::canonicalize(&config_path).unwrap_or(config_path.clone());
                for (name, cmd) in [
                    ("pnm-proc", &cfg.processes.pnm),
                    ("dem-proc", &cfg.processes.dem),
                ] {
                    let program = program_of(cmd, name, &request.config_dir);
                    let work_dir = std::fs::canonicalize(results.dir())
                        .unwrap_or_else(|_| results.dir().to_path_buf())
                        .join(name);
                    std::fs::create_dir_all(&work_dir)
                        .map_err(|e| RunError::io(work_dir.display(), e))?;
                    let mut args = cmd.args.clone();
                    args.extend([
                        "serve".to_string(),
                        "--run-id".into(),
                        request.run_id.as_str().into(),
                        "--config".into(),
                        abs_config.display().to_string(),
                        "--packing".into(),
                        abs_packing.display().to_string(),
                        "--work-dir".into(),
                        work_dir.display().to_string(),
                    ]);
                    let log = results.dir().join("logs").join(format!("{name}.log"));
                    let peer =
                        Peer::spawn(name, &program, &args, &log).map_err(|e| RunError::Spawn {
                            process: name,
                            program: program.display().to_string(),
                            reason: e.to_string(),
                        })?;
                    tracing::info!(process = name, pid = peer.pid(), "started");
                    peers.push(peer);
                }
                summary.commands = peers.iter().map(|p| p.command_line.clone()).collect();
                let accepted = exchange.handshake(
                    &mut peers,
                    Duration::from_secs_f64(cfg.coupling.startup_timeout_s),
                    coupling_mode_to_wire(cfg.coupling.mode),
                    packing.digest(),
                )?;
                timings.startup_s = t0.elapsed().as_secs_f64();
                results.damage.bonds_initiated = accepted.bond_count;
                tracing::info!(
                    particles = accepted.particle_count,
                    bonds = accepted.bond_count,
                    mode = ?cfg.coupling.mode,
                    "handshake accepted"
                );
                let bar = progress_bar(cfg.coupling.max_steps);
                let step_timeout = Duration::from_secs_f64(cfg.coupling.step_timeout_s);
                while steps_done < cfg.coupling.max_steps {
                    let (reports, pnm_t, dem_t) =
                        exchange.step(&mut peers, steps_done, step_timeout)?;
                    timings.pnm_s += pnm_t.as_secs_f64();
                    timings.dem_s += dem_t.as_secs_f64();
                    let w = Instant::now();
                    results
                        .record_step(&reports.pnm, &reports.dem, &reports.broken)
                        .map_err(|e| RunError::io("steps.csv", e))?;
                    timings.write_s += w.elapsed().as_secs_f64();
                    steps_done += 1;
                    bar.inc(1);
                    bar.set_message(format!("S = {:.4}", reports.pnm.saturation));
                    if reports.pnm.finished != 0 {
                        break;
                    }
                }
                bar.finish_and_clear();
                Ok(())
            })();
            let shutdown = Instant::now();
            // Ctrl-C is an orderly stop too: the peers get the Stop command and the grace period.
            let clean_exit = matches!(result, Ok(()) | Err(RunError::Interrupted(_)));
            exchange.stop(steps_done);
            let grace = Duration::from_secs_f64(cfg.coupling.shutdown_timeout_s);
            let mut result = result;
            for peer in peers.iter_mut() {
                // After an error the other peer is stopped at once; after success it gets
                // the grace period to exit by itself.
                let ending = if clean_exit {
                    peer.finish(grace)
                } else {
                    peer.kill()
                };
                if clean_exit && ending != crate::supervisor::Ending::Exited(0) && result.is_ok() {
                    result = Err(RunError::PeerDied {
                        process: peer.name,
                        pid: peer.pid(),
                        ending,
                        stage: Stage::Shutdown,
                        last_line: peer.last_error_line(),
                    });
                }
            }
            exchange.transport().node().try_cleanup_dead_nodes();
            drop(exchange);
            timings.shutdown_s = shutdown.elapsed().as_secs_f64();
            result
        }
    };
    drop(peers);
    // iceoryx2 removed what it knew about; anything of this run still on disk goes now.
    let removed = protocol::resources::remove_leftovers(&request.run_id);
    if !removed.is_empty() {
        tracing::debug!(
            files = removed.len(),
            "removed leftover iceoryx2 files of the run"
        );
    }
    // Whatever ended the run: damage totals, the peers' outputs, the plots.
    let finishing = Instant::now();
    let mut outcome = outcome;
    // A results file that cannot be written fails a run that had succeeded; an earlier error
    // stays the one reported.
    let mut note_failure = |e: RunError| {
        tracing::error!("{e}");
        if outcome.is_ok() {
            outcome = Err(e);
        }
    };
    if let Err(e) = results.write_damage() {
        note_failure(RunError::io("damage.json", e));
    }
    match crate::collect::gather(results.dir(), &results.history) {
        Ok(c) => tracing::debug!(moved = c.moved, frames = ?c.frames, "peer outputs gathered"),
        Err(e) => note_failure(RunError::io("the peers' outputs (drying.csv, vtk/)", e)),
    }
    if cfg.output.plots {
        if let Err(e) = crate::plots::write_all(results.dir(), &results.history) {
            tracing::warn!("plots not written: {e}");
        }
    }
    for name in ["pnm-proc", "dem-proc"] {
        let path = results.dir().join(name).join("timings.json");
        if let Some(value) = std::fs::read_to_string(path)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
        {
            summary.peer_timings.insert(name.into(), value);
        }
    }
    timings.exchange_s = exchange_overhead(&timings, &summary.peer_timings);
    timings.output_s = finishing.elapsed().as_secs_f64();
    timings.total_s = t0.elapsed().as_secs_f64();
    summary.timings = timings;
    summary.steps_completed = steps_done;
    let error = outcome.err();
    match &error {
        None => summary.status = "completed".into(),
        Some(RunError::Interrupted(_)) => summary.status = "interrupted".into(),
        Some(_) => summary.status = "failed".into(),
    }
    summary.error = error.as_ref().map(|e| e.to_string());
    summary.exit_code = error.as_ref().map(|e| e.exit_code()).unwrap_or(0);
    results
        .write_summary(&summary)
        .map_err(|e| RunError::io("run.json", e))?;
    Ok(RunOutcome {
        steps: steps_done,
        error,
    })
}

/// The loop time neither peer spent working (see [`Timings::exchange_s`]).
fn exchange_overhead(
    timings: &Timings,
    peers: &serde_json::Map<String, serde_json::Value>,
) -> Option<f64> {
    let busy = |peer: &str, stages: &[&str]| -> Option<f64> {
        let t = peers.get(peer)?;
        stages.iter().map(|s| t.get(*s)?.as_f64()).sum()
    };
    // pnm-proc writes its frames after its report, while the DEM relaxes: not in the loop time.
    let pnm = busy("pnm-proc", &["drying", "forces"])?;
    let dem = busy("dem-proc", &["relax", "output"])?;
    Some((timings.pnm_s + timings.dem_s - pnm - dem).max(0.0))
}

/// `cfg` with `[network] boundary_layer_packing` resolved against `config_dir` and made
/// absolute; a missing file is an input error named by its key.
fn with_absolute_paths(cfg: &RunConfig, config_dir: &Path) -> Result<RunConfig, RunError> {
    let mut cfg = cfg.clone();
    let enabled = cfg.network.boundary_layer;
    let bl = &mut cfg.network.boundary_layer_packing;
    if enabled && !bl.is_empty() {
        let path = resolve(config_dir, bl);
        let absolute = std::fs::canonicalize(&path).map_err(|e| {
            RunError::Input(format!(
                "[network] boundary_layer_packing = {bl:?}: {}: {e}",
                path.display()
            ))
        })?;
        *bl = absolute.display().to_string();
    }
    Ok(cfg)
}

/// Stage 0: `dem-proc generate` writes `packing/packing.csv` (and `packing.json`) into the
/// results directory from the config's `[packing]` section.
fn generate_packing(config: &Path, results: &Path) -> Result<(PathBuf, Packing), RunError> {
    let out = results.join("packing");
    let program = default_program("dem-proc");
    let log_path = results.join("logs").join("generate.log");
    let log = std::fs::File::create(&log_path).map_err(|e| RunError::io(log_path.display(), e))?;
    tracing::info!("generating the packing ([packing] of the config)");
    let status = std::process::Command::new(&program)
        .arg("generate")
        .arg(config)
        .arg("--out")
        .arg(&out)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(log)
        .status()
        .map_err(|e| RunError::Spawn {
            process: "dem-proc",
            program: program.display().to_string(),
            reason: e.to_string(),
        })?;
    if !status.success() {
        let text = std::fs::read_to_string(&log_path).unwrap_or_default();
        return Err(RunError::Input(format!(
            "packing generation failed ({status}): {}",
            text.lines().last().unwrap_or("no message")
        )));
    }
    let path = out.join("packing.csv");
    let packing = Packing::read(&path).map_err(|e| RunError::Input(e.to_string()))?;
    Ok((path, packing))
}

fn progress_bar(max_steps: u64) -> ProgressBar {
    let bar = ProgressBar::new(max_steps);
    bar.set_style(
        ProgressStyle::with_template("{spinner} step {pos} {msg} [{elapsed_precise}] {per_sec}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    bar
}
