//! One coupled run as a pipeline of stages, each a function below, in the order [`run`] calls
//! them:
//!
//! 1. [`read_given_packing`]: a packing named in the config is checked before anything is
//!    written;
//! 2. [`open_results`]: the results directory, the built-in inputs, `config.toml`;
//! 3. [`generate_packing`] (stage `packing`) when the config names no packing;
//! 4. `run.json` says "running": from here on every ending is recorded in it;
//! 5. [`couple`]: the control plane, [`start_peers`] and the handshake (stage `startup`), the
//!    coupling loop [`drive`] (stages `pnm`, `dem`, `write`), [`shut_down`] (stage
//!    `shutdown`), whatever ended the loop;
//! 6. [`write_outputs`] (stage `output`): `damage.json`, the peers' files, the plots;
//! 7. `run.json` again, with the status, the exit code and the [`Timings`].
//!
//! Every stage's wall time goes through one [`Counters`].

use crate::damage::DamageTotals;
use crate::error::{RunError, Stage};
use crate::exchange::{Coupling, Exchange, Expected};
use crate::results_dir::{Results, RunSummary, Timings, Versions};
use crate::supervisor::{default_program, Ending, Peer};
use indicatif::{ProgressBar, ProgressStyle};
use output::Counters;
use protocol::handshake::Accepted;
use protocol::messages::{coupling_mode_to_wire, PROTOCOL_VERSION};
use protocol::packing::Packing;
use protocol::services::RunId;
use run_config::{ProcessCommand, RunConfig};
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
    /// `--resume`: continue the run in `out` from its newest checkpoint; `config` is then
    /// the config given on the command line (checked against the checkpoint's) or the run's
    /// own `config.toml`.
    pub resume: bool,
    /// Whether `config` was given on the command line (else the built-in default, or with
    /// `resume` the run's own).
    pub config_given: bool,
}

/// How the run ended, for the exit code and the user.
pub struct RunOutcome {
    /// Steps completed.
    pub steps: u64,
    /// The error, if the run did not complete.
    pub error: Option<RunError>,
}

/// What the coupled part of the run works with, once the results directory is open.
struct Run<'a> {
    id: &'a RunId,
    /// The configuration as the peers read it (`config.toml`, paths absolute).
    cfg: RunConfig,
    /// Its text, as written to `config.toml` (serialised once, also for `run.json`).
    config_text: String,
    /// `config.toml` in the results directory.
    config_path: PathBuf,
    /// Where relative program paths of `[processes]` are taken from (absolute).
    config_dir: PathBuf,
    /// Digest of `config.toml`'s bytes (checkpoints).
    config_digest: u64,
    /// A resumed run: the checkpoint it continues from.
    resumed: Option<crate::checkpoint::Accepted>,
}

/// Runs the coupled simulation. Errors before `run.json` exists are returned as `Err`;
/// everything after is recorded in `run.json` and returned in the outcome.
pub fn run(request: RunRequest) -> Result<RunOutcome, RunError> {
    let started = Instant::now();
    let mut timings = Counters::default();
    let (mut results, run, packing_path, packing) = if request.resume {
        reopen_results(&request)?
    } else {
        let given = read_given_packing(&request)?;
        let (results, run) = open_results(&request)?;
        let (packing_path, packing) = match given {
            Some(given) => given,
            None => timings.time("packing", || {
                generate_packing(&run.config_path, results.dir())
            })?,
        };
        (results, run, packing_path, packing)
    };
    let mut summary = RunSummary {
        status: "running".into(),
        error: None,
        exit_code: 0,
        run_id: request.run_id.as_str().to_string(),
        seed: run.cfg.run.seed,
        steps_completed: 0,
        versions: Versions {
            drysim: env!("CARGO_PKG_VERSION"),
            protocol: PROTOCOL_VERSION,
            iceoryx2: None,
        },
        timings: Timings::default(),
        commands: Vec::new(),
        peer_timings: serde_json::Map::new(),
        network_updates: None,
        config: toml::from_str(&run.config_text).unwrap_or_default(),
        resumed_from_step: run.resumed.as_ref().map(|r| r.state.steps),
        started_unix_s: SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
    };
    results
        .write_summary(&summary)
        .map_err(|e| RunError::io("run.json", e))?;

    let mut peers = Vec::new();
    let coupled = couple(
        &run,
        (&packing_path, &packing),
        &mut peers,
        &mut results,
        &mut timings,
        &mut summary,
    );
    drop(peers);
    // iceoryx2 removed what it knew about; anything of this run still on disk goes now.
    let removed = protocol::resources::remove_leftovers(run.id);
    if !removed.is_empty() {
        tracing::debug!(
            files = removed.len(),
            "removed leftover iceoryx2 files of the run"
        );
    }
    let network_updates = read_network_updates(results.dir());
    if let Some(v) = &network_updates {
        results.damage.network_following = crate::damage::NetworkFollowing::from_json(v);
    }
    let written = timings.time("output", || write_outputs(&run.cfg, &results));
    // A results file that cannot be written fails a run that had succeeded; an earlier error
    // stays the one reported.
    let error = coupled.and(written).err();

    summary.peer_timings = read_peer_timings(results.dir());
    summary.network_updates = network_updates;
    summary.timings = Timings {
        exchange: exchange_overhead(&timings, &summary.peer_timings),
        stages: timings,
        total: started.elapsed().as_secs_f64(),
    };
    summary.steps_completed = results.steps_completed();
    summary.status = match &error {
        None => "completed",
        Some(RunError::Interrupted(_)) => "interrupted",
        Some(_) => "failed",
    }
    .into();
    summary.error = error.as_ref().map(|e| e.to_string());
    summary.exit_code = error.as_ref().map_or(0, |e| e.exit_code());
    results
        .write_summary(&summary)
        .map_err(|e| RunError::io("run.json", e))?;
    Ok(RunOutcome {
        steps: results.steps_completed(),
        error,
    })
}

/// Stage 1: the packing the config names, read and checked; `None` if it names none (it is
/// generated in stage 3). Also refuses a results directory that already holds a run.
fn read_given_packing(request: &RunRequest) -> Result<Option<(PathBuf, Packing)>, RunError> {
    let given = if request.config.run.packing.is_empty() {
        None
    } else {
        let path = resolve(&request.config_dir, &request.config.run.packing);
        let packing = Packing::read(&path)?;
        Some((path, packing))
    };
    if request.out.join("run.json").exists() {
        return Err(RunError::ResultsTaken(request.out.clone()));
    }
    Ok(given)
}

/// Stage 2: the results directory with its tables, the built-in inputs, and `config.toml` as
/// the peers read it (paths relative to the original config's directory made absolute).
fn open_results(request: &RunRequest) -> Result<(Results, Run<'_>), RunError> {
    let results = Results::create(&request.out, DamageTotals::new(&request.config.dem))?;
    for (name, text) in &request.inputs {
        let path = request.config_dir.join(name);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| RunError::io(dir.display(), e))?;
        }
        std::fs::write(&path, text).map_err(|e| RunError::io(path.display(), e))?;
    }
    let cfg = with_absolute_paths(&request.config, &request.config_dir)?;
    let config_path = request.out.join("config.toml");
    let config_text = cfg.to_toml_string();
    std::fs::write(&config_path, &config_text)
        .map_err(|e| RunError::io(config_path.display(), e))?;
    let run = Run {
        id: &request.run_id,
        cfg,
        config_digest: protocol::checkpoint::digest(config_text.as_bytes()),
        config_text,
        config_path,
        config_dir: std::fs::canonicalize(&request.config_dir)
            .unwrap_or_else(|_| request.config_dir.clone()),
        resumed: None,
    };
    Ok((results, run))
}

/// `--resume`, instead of stages 1 to 3: the newest checkpoint of the results directory,
/// checked against the run's `config.toml` (and the config given, if any), the packing and
/// the program version; the results directory put back to the checkpoint's step and its
/// tables reopened there.
fn reopen_results(request: &RunRequest) -> Result<(Results, Run<'_>, PathBuf, Packing), RunError> {
    let dir = &request.out;
    let config_path = dir.join("config.toml");
    let config_text =
        std::fs::read_to_string(&config_path).map_err(|source| RunError::CheckpointRefused {
            path: config_path.clone(),
            source: protocol::checkpoint::CheckpointError::Io {
                path: config_path.clone(),
                source,
            },
        })?;
    let config_digest = protocol::checkpoint::digest(config_text.as_bytes());
    let accepted = crate::checkpoint::load(dir, config_digest)?;
    let cfg = RunConfig::from_toml_str(&config_text).map_err(|e| RunError::ConfigChanged {
        what: format!("{} no longer reads: {e}", config_path.display()),
    })?;
    if request.config_given {
        let config_dir = std::fs::canonicalize(&request.config_dir)
            .unwrap_or_else(|_| request.config_dir.clone());
        let given = with_absolute_paths(&request.config, &request.config_dir)?.to_toml_string();
        if given != config_text || config_dir != accepted.state.config_dir {
            return Err(RunError::ConfigChanged {
                what: format!(
                    "the config given is not the one in {}",
                    config_path.display()
                ),
            });
        }
    }
    let steps = accepted.state.steps;
    crate::checkpoint::rewind(dir, steps).map_err(|e| RunError::io(dir.display(), e))?;
    let results = Results::reopen(dir, &accepted.state.tables, accepted.state.damage.clone())?;
    let packing_path = accepted.state.packing.clone();
    let packing = Packing::read(&packing_path)?;
    tracing::info!(
        steps,
        checkpoint = %accepted.dir.display(),
        "resuming from the checkpoint"
    );
    let run = Run {
        id: &request.run_id,
        cfg,
        config_text,
        config_path,
        config_dir: accepted.state.config_dir.clone(),
        config_digest,
        resumed: Some(accepted),
    };
    Ok((results, run, packing_path, packing))
}

/// Stage 3: `dem-proc generate` writes `packing/packing.csv` (and `packing.json`) into the
/// results directory from the config's `[packing]` section.
pub(crate) fn generate_packing(
    config: &Path,
    results: &Path,
) -> Result<(PathBuf, Packing), RunError> {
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
        .map_err(|source| RunError::Spawn {
            process: "dem-proc",
            program: program.clone(),
            source,
        })?;
    if !status.success() {
        let text = std::fs::read_to_string(&log_path).unwrap_or_default();
        return Err(RunError::Generate {
            status,
            last_line: text.lines().last().unwrap_or("no message").to_string(),
        });
    }
    let path = out.join("packing.csv");
    let packing = Packing::read(&path)?;
    Ok((path, packing))
}

/// Stage 5: the coupled part. Whatever ends it, the peers are stopped (or killed) and
/// iceoryx2 cleans up; the first error is returned.
fn couple(
    run: &Run,
    (packing_path, packing): (&Path, &Packing),
    peers: &mut Vec<Peer>,
    results: &mut Results,
    timings: &mut Counters,
    summary: &mut RunSummary,
) -> Result<(), RunError> {
    let exchange = Exchange::open(run.id)?;
    summary.versions.iceoryx2 = exchange.iceoryx2_version();
    let first_step = run.resumed.as_ref().map_or(0, |r| r.state.steps);
    let expected = Expected {
        coupling_mode: coupling_mode_to_wire(run.cfg.coupling.mode),
        packing_digest: packing.digest(),
        first_step,
    };
    let startup_timeout = Duration::from_secs_f64(run.cfg.coupling.startup_timeout_s);
    let mut accepted = None;
    let coupled = timings
        .time("startup", || {
            start_peers(run, packing_path, results.dir(), peers)?;
            summary.commands = peers.iter().map(|p| p.command_line.clone()).collect();
            exchange.handshake(peers, startup_timeout, expected)
        })
        .and_then(|coupling| {
            accepted = Some(*coupling.accepted());
            let packing = (packing_path, packing.digest());
            drive(&coupling, peers, run, packing, results, timings)
        });
    let grace = Duration::from_secs_f64(run.cfg.coupling.shutdown_timeout_s);
    let steps = results.steps_completed();
    timings.time("shutdown", || {
        shut_down(&exchange, peers, coupled, accepted.as_ref(), steps, grace)
    })
}

/// Starts `pnm-proc` and `dem-proc` (or the programs of `[processes]`) with the protocol's
/// command line (PROTOCOL.md section 1), each with its work directory and log.
fn start_peers(
    run: &Run,
    packing: &Path,
    results: &Path,
    peers: &mut Vec<Peer>,
) -> Result<(), RunError> {
    let absolute = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let (packing, config, results_dir) = (
        absolute(packing),
        absolute(&run.config_path),
        absolute(results),
    );
    for (name, cmd) in [
        ("pnm-proc", &run.cfg.processes.pnm),
        ("dem-proc", &run.cfg.processes.dem),
    ] {
        let program = program_of(cmd, name, &run.config_dir);
        let work_dir = results_dir.join(name);
        std::fs::create_dir_all(&work_dir).map_err(|e| RunError::io(work_dir.display(), e))?;
        let mut args = cmd.args.clone();
        args.extend([
            "serve".to_string(),
            "--run-id".into(),
            run.id.as_str().into(),
            "--config".into(),
            config.display().to_string(),
            "--packing".into(),
            packing.display().to_string(),
            "--work-dir".into(),
            work_dir.display().to_string(),
        ]);
        if let Some(resumed) = &run.resumed {
            args.extend([
                "--resume".into(),
                absolute(&resumed.peer_file(name)).display().to_string(),
            ]);
        }
        let log = results.join("logs").join(format!("{name}.log"));
        let peer = Peer::spawn(name, &program, &args, &log).map_err(|source| RunError::Spawn {
            process: name,
            program,
            source,
        })?;
        tracing::info!(process = name, pid = peer.pid(), "started");
        peers.push(peer);
    }
    Ok(())
}

/// The coupling loop: Step after Step until `max_steps` or the PNM reports the network dry;
/// every completed step goes into the tables at once.
fn drive(
    coupling: &Coupling,
    peers: &mut [Peer],
    run: &Run,
    (packing, packing_digest): (&Path, u64),
    results: &mut Results,
    timings: &mut Counters,
) -> Result<(), RunError> {
    let cfg = &run.cfg;
    let accepted = coupling.accepted();
    results.damage.bonds_initiated = accepted.bond_count;
    tracing::info!(
        particles = accepted.particle_count,
        bonds = accepted.bond_count,
        mode = ?cfg.coupling.mode,
        "handshake accepted"
    );
    let bar = progress_bar(cfg.coupling.max_steps);
    let step_timeout = Duration::from_secs_f64(cfg.coupling.step_timeout_s);
    let first_step = results.steps_completed();
    bar.set_position(first_step);
    let mut schedule = crate::checkpoint::Schedule::new(&cfg.output);
    if !accepted.checkpoints()
        && (cfg.output.checkpoint_every_steps > 0 || cfg.output.checkpoint_every_s > 0.0)
    {
        if let Some(role) = accepted.without_checkpoints() {
            tracing::info!(
                process = role.process_name(),
                "no checkpoints: a peer does not support them (PROTOCOL.md section 12)"
            );
        }
    }
    for step in first_step..cfg.coupling.max_steps {
        // The DEM relaxes the first load `first_load_increments` times (docs/dem.md, "The
        // first load"): that step gets as many step timeouts.
        let timeout = if step == 0 {
            step_timeout * cfg.dem.first_load_increments
        } else {
            step_timeout
        };
        let reports = coupling.step(peers, step, timeout, timings)?;
        timings.time("write", || results.record_step(&reports))?;
        bar.inc(1);
        bar.set_message(format!("S = {:.4}", reports.pnm.saturation));
        if reports.pnm.finished != 0 {
            break;
        }
        let steps = step + 1;
        if accepted.checkpoints() && steps < cfg.coupling.max_steps && schedule.due(steps) {
            timings.time("checkpoint", || -> Result<(), RunError> {
                coupling.checkpoint(peers, steps, step_timeout)?;
                let mut state = crate::checkpoint::OrchestratorState {
                    steps,
                    time_s: reports.pnm.time_s,
                    tables: results.sync_tables()?,
                    damage: results.damage.clone(),
                    packing: std::fs::canonicalize(packing)
                        .unwrap_or_else(|_| packing.to_path_buf()),
                    packing_digest,
                    peer_digests: [0; 2],
                    config_dir: run.config_dir.clone(),
                };
                match crate::checkpoint::commit(results.dir(), run.config_digest, &mut state) {
                    Ok(dir) => tracing::debug!(steps, dir = %dir.display(), "checkpoint written"),
                    // A full disk must not end a long run: the previous checkpoint stays.
                    Err(source) => tracing::error!(
                        "{}",
                        RunError::CheckpointWrite {
                            step: steps,
                            source
                        }
                    ),
                }
                Ok(())
            })?;
            schedule.taken();
        }
    }
    bar.finish_and_clear();
    Ok(())
}

/// Stop for both peers after `steps` steps. After a clean run (or Ctrl-C, an orderly stop too)
/// each peer gets `grace` to exit by itself and must exit 0; after an error both are killed at
/// once. Returns `coupled`, or the failure of a peer at its exit if the run was clean.
fn shut_down(
    exchange: &Exchange,
    peers: &mut [Peer],
    coupled: Result<(), RunError>,
    accepted: Option<&Accepted>,
    steps: u64,
    grace: Duration,
) -> Result<(), RunError> {
    let orderly = matches!(coupled, Ok(()) | Err(RunError::Interrupted(_)));
    exchange.stop(steps, accepted);
    let mut result = coupled;
    for peer in peers.iter_mut() {
        let ending = if orderly {
            peer.finish(grace)
        } else {
            peer.kill()
        };
        if orderly && ending != Ending::Exited(0) && result.is_ok() {
            result = Err(RunError::PeerDied {
                process: peer.name,
                pid: peer.pid(),
                ending,
                stage: Stage::Shutdown,
                last_line: peer.last_error_line(),
            });
        }
    }
    exchange.cleanup_dead_nodes();
    result
}

/// Stage 6, whatever ended the run: `damage.json`, the peers' outputs gathered, the plots.
/// Every failure is logged; the first that loses a result is returned (a plot that cannot be
/// drawn is only a warning).
fn write_outputs(cfg: &RunConfig, results: &Results) -> Result<(), RunError> {
    let mut first = Ok(());
    let mut failed = |e: RunError| {
        tracing::error!("{e}");
        if first.is_ok() {
            first = Err(e);
        }
    };
    if let Err(e) = results.write_damage() {
        failed(RunError::io("damage.json", e));
    }
    // Read back from the tables: nothing per step is kept in memory during the run.
    let history = match crate::history::read(results.dir(), results.damage.bonds_initiated) {
        Ok(h) => h,
        Err(e) => {
            failed(RunError::History(e));
            Vec::new()
        }
    };
    match crate::collect::gather(results.dir(), &history) {
        Ok(c) => tracing::debug!(moved = c.moved, frames = ?c.frames, "peer outputs gathered"),
        Err(e) => failed(RunError::io("the peers' outputs (drying.csv, vtk/)", e)),
    }
    if cfg.output.plots {
        if let Err(e) = crate::plots::write_all(results.dir(), &history) {
            tracing::warn!("plots not written: {e}");
        }
        match crate::plots::write_aggregate_views(results.dir(), &history) {
            Ok(steps) if !steps.is_empty() => {
                tracing::debug!(
                    ?steps,
                    "plots/aggregate.png drawn from the frames of these steps"
                )
            }
            Ok(_) => tracing::debug!("no VTK frame at S <= 0.9: plots/aggregate.png not drawn"),
            Err(e) => tracing::warn!("plots/aggregate.png not written: {e}"),
        }
    }
    first
}

/// `pnm-proc/network_updates.json` (two-way coupling), where it was written.
fn read_network_updates(results: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(results.join("pnm-proc/network_updates.json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// Each peer's `timings.json` (PROTOCOL.md section 10), where it wrote one.
fn read_peer_timings(results: &Path) -> serde_json::Map<String, serde_json::Value> {
    ["pnm-proc", "dem-proc"]
        .into_iter()
        .filter_map(|name| {
            let text = std::fs::read_to_string(results.join(name).join("timings.json")).ok()?;
            Some((name.to_string(), serde_json::from_str(&text).ok()?))
        })
        .collect()
}

/// The loop time neither peer spent working (see [`Timings::exchange`]).
fn exchange_overhead(
    timings: &Counters,
    peers: &serde_json::Map<String, serde_json::Value>,
) -> Option<f64> {
    let busy = |peer: &str, stages: &[&str]| -> Option<f64> {
        let t = peers.get(peer)?;
        stages.iter().map(|s| t.get(*s)?.as_f64()).sum()
    };
    // pnm-proc writes its frames after its report, while the DEM relaxes: not in the loop time.
    let pnm = busy("pnm-proc", &["drying", "forces"])?;
    let dem = busy("dem-proc", &["relax", "output"])?;
    Some((timings.seconds("pnm") + timings.seconds("dem") - pnm - dem).max(0.0))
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
        // A bare name: a binary of that name beside the orchestrator's own (the workspace's
        // peers and examples), else looked up on PATH like a shell would.
        let beside = default_program(&cmd.program);
        if beside.is_file() {
            beside
        } else {
            PathBuf::from(&cmd.program)
        }
    }
}

/// `cfg` with `[network] boundary_layer_packing` resolved against `config_dir` and made
/// absolute; a missing file is an input error named by its key.
fn with_absolute_paths(cfg: &RunConfig, config_dir: &Path) -> Result<RunConfig, RunError> {
    let mut cfg = cfg.clone();
    let enabled = cfg.network.boundary_layer;
    let bl = &mut cfg.network.boundary_layer_packing;
    if enabled && !bl.is_empty() {
        let path = resolve(config_dir, bl);
        let absolute =
            std::fs::canonicalize(&path).map_err(|source| RunError::BoundaryLayerPacking {
                value: bl.clone(),
                path,
                source,
            })?;
        *bl = absolute.display().to_string();
    }
    Ok(cfg)
}

fn progress_bar(max_steps: u64) -> ProgressBar {
    let bar = ProgressBar::new(max_steps);
    bar.set_style(
        ProgressStyle::with_template("{spinner} step {pos} {msg} [{elapsed_precise}] {per_sec}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    bar
}
