//! Coordinated checkpoints of a run and what `run --resume` checks (docs/restart.md,
//! PROTOCOL.md section 12).
//!
//! `<results>/checkpoints/<step:09>/` holds one complete checkpoint after `step` coupling
//! steps: `pnm-proc.state`, `dem-proc.state` (written by the peers, moved in) and
//! `orchestrator.state` (this module: step, time, table lengths, damage totals,
//! packing, digests of the peers' files). A checkpoint is assembled in `<step:09>.tmp/`, every
//! file synced, and renamed into place; only then is the previous one removed. A directory
//! without `.tmp` is therefore always complete, whatever moment a kill hit, and the newest of
//! them is the one `--resume` takes.

use crate::damage::DamageTotals;
use crate::error::RunError;
use crate::results_dir::TableOffsets;
use protocol::checkpoint::{self, CheckpointError, StateHeader};
use protocol::frames::{parse_frame_file_name, FRAME_KINDS};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The directory of the checkpoints in a results directory.
pub const DIR: &str = "checkpoints";

/// The peers, in the order their files are listed.
pub const PEERS: [&str; 2] = ["pnm-proc", "dem-proc"];

/// The orchestrator's own part of a checkpoint (bincode: f64 bits kept exactly).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct OrchestratorState {
    /// Coupling steps completed.
    pub steps: u64,
    /// Drying time after the last of them, s.
    pub time_s: f64,
    /// Lengths of steps.csv, forces.csv, bonds.csv.
    pub tables: TableOffsets,
    /// `damage.json` so far.
    pub damage: DamageTotals,
    /// The packing both peers loaded: relative to the results directory when it lies in it
    /// (a generated packing; the directory may be moved), else absolute. [`load`] gives it
    /// resolved.
    pub packing: PathBuf,
    /// Digest of the packing.
    pub packing_digest: u64,
    /// Digest of each peer's state file, in [`PEERS`] order.
    pub peer_digests: [u64; 2],
    /// The directory relative program paths of `[processes]` are taken from (absolute).
    pub config_dir: PathBuf,
}

/// When the next checkpoint is due: every `every_steps` steps, and at the first step boundary
/// `every` after the previous one (either may be off).
pub struct Schedule {
    every_steps: u64,
    every: Option<Duration>,
    last: Instant,
}

impl Schedule {
    /// From `[output] checkpoint_every_steps` and `checkpoint_every_s`.
    pub fn new(cfg: &protocol::config::OutputConfig) -> Self {
        Self {
            every_steps: cfg.checkpoint_every_steps,
            every: (cfg.checkpoint_every_s > 0.0)
                .then(|| Duration::from_secs_f64(cfg.checkpoint_every_s)),
            last: Instant::now(),
        }
    }

    /// Whether a checkpoint is due after `steps` completed steps.
    pub fn due(&self, steps: u64) -> bool {
        let by_steps = self.every_steps > 0 && steps.is_multiple_of(self.every_steps);
        let by_time = self.every.is_some_and(|e| self.last.elapsed() >= e);
        by_steps || by_time
    }

    /// A checkpoint was taken now.
    pub fn taken(&mut self) {
        self.last = Instant::now();
    }
}

/// `checkpoints/<step:09>`.
fn step_dir(results: &Path, steps: u64) -> PathBuf {
    results.join(DIR).join(format!("{steps:09}"))
}

/// Assembles and commits the checkpoint after `state.steps` steps: the peers' files (already
/// written and synced in their work directories) are moved into `<step>.tmp/` beside the
/// orchestrator's own, the directory is synced and renamed into place, then older
/// checkpoints go.
pub fn commit(
    results: &Path,
    config_digest: u64,
    state: &mut OrchestratorState,
) -> std::io::Result<PathBuf> {
    let root = results.join(DIR);
    std::fs::create_dir_all(&root)?;
    if let Ok(base) = std::fs::canonicalize(results) {
        if let Ok(inside) = state.packing.strip_prefix(&base) {
            state.packing = inside.to_path_buf();
        }
    }
    let done = step_dir(results, state.steps);
    let staging = root.join(format!("{:09}.tmp", state.steps));
    if staging.exists() {
        std::fs::remove_dir_all(&staging)?;
    }
    std::fs::create_dir(&staging)?;
    for (i, peer) in PEERS.iter().enumerate() {
        let from = results
            .join(peer)
            .join(checkpoint::peer_file_name(state.steps));
        let to = staging.join(format!("{peer}.state"));
        std::fs::rename(&from, &to)?;
        state.peer_digests[i] = checkpoint::digest(&std::fs::read(&to)?);
    }
    let payload = checkpoint::encode_payload(&*state).map_err(std::io::Error::other)?;
    let header = StateHeader::new(0, state.steps, config_digest, state.packing_digest);
    checkpoint::write_durable(
        &staging.join("orchestrator.state"),
        &checkpoint::encode(&header, &payload),
    )?;
    checkpoint::sync_dir(&staging)?;
    if done.exists() {
        std::fs::remove_dir_all(&done)?;
    }
    std::fs::rename(&staging, &done)?;
    checkpoint::sync_dir(&root)?;
    for entry in std::fs::read_dir(&root)?.flatten() {
        let path = entry.path();
        if path != done {
            std::fs::remove_dir_all(&path)?;
        }
    }
    Ok(done)
}

/// A checkpoint `--resume` accepted: its directory and the orchestrator's state.
pub struct Accepted {
    /// `checkpoints/<step>`.
    pub dir: PathBuf,
    /// The orchestrator's part.
    pub state: OrchestratorState,
}

impl Accepted {
    /// The state file of `peer` ("pnm-proc" or "dem-proc").
    pub fn peer_file(&self, peer: &str) -> PathBuf {
        self.dir.join(format!("{peer}.state"))
    }
}

/// The newest complete checkpoint of `results`, checked in this order: the orchestrator's
/// file (format, truncation, corruption, program version), the config (`config_digest` of
/// `config.toml` now), the packing (read again), each peer's file (present, intact, of the
/// same step, version and run).
pub fn load(results: &Path, config_digest: u64) -> Result<Accepted, RunError> {
    let root = results.join(DIR);
    let newest = std::fs::read_dir(&root)
        .ok()
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let steps = name.parse::<u64>().ok()?;
            (name.len() == 9 && e.path().is_dir()).then_some((steps, e.path()))
        })
        .max();
    let Some((steps, dir)) = newest else {
        return Err(RunError::NoCheckpoint(results.to_path_buf()));
    };
    let own = dir.join("orchestrator.state");
    let refused = |path: &Path| {
        let path = path.to_path_buf();
        move |source| RunError::CheckpointRefused { path, source }
    };
    let (header, payload) = checkpoint::read(&own).map_err(refused(&own))?;
    header
        .check(0, steps, header.config_digest, header.packing_digest)
        .and_then(|()| header.check_build())
        .map_err(refused(&own))?;
    if header.config_digest != config_digest {
        return Err(RunError::ConfigChanged {
            what: format!(
                "config.toml digest {config_digest:#018x}, the checkpoint's {:#018x}",
                header.config_digest
            ),
        });
    }
    let mut state: OrchestratorState =
        checkpoint::decode_payload(&payload).map_err(refused(&own))?;
    if state.packing.is_relative() {
        state.packing = results.join(&state.packing);
    }
    let packing = protocol::packing::Packing::read(&state.packing)?;
    if packing.digest() != state.packing_digest {
        return Err(RunError::PackingChanged {
            path: state.packing.clone(),
            now: packing.digest(),
            then: state.packing_digest,
        });
    }
    for (i, (peer, role)) in PEERS.iter().zip([1, 2]).enumerate() {
        let path = dir.join(format!("{peer}.state"));
        let bytes = std::fs::read(&path)
            .map_err(CheckpointError::io(&path))
            .map_err(refused(&path))?;
        let (h, _) = checkpoint::decode(&bytes).map_err(refused(&path))?;
        h.check(role, steps, config_digest, state.packing_digest)
            .map_err(refused(&path))?;
        let digest = checkpoint::digest(&bytes);
        if digest != state.peer_digests[i] {
            return Err(refused(&path)(CheckpointError::Corrupted {
                stored: state.peer_digests[i],
                computed: digest,
            }));
        }
    }
    Ok(Accepted { dir, state })
}

/// Puts the results directory back as it was after `steps` steps, before the peers start
/// again: what the end of the interrupted run gathered goes back into the peers' directories
/// (frames of earlier steps) or away (frames of later steps, `.pvd` series, `profiles.csv`,
/// plots, `damage.json`: all written again at the end); leftovers of an unfinished step
/// (temporary files, state files not moved into a checkpoint) are removed. The tables are cut
/// back by [`crate::results_dir::Results::reopen`]; `drying.csv` is written again by the PNM.
pub fn rewind(results: &Path, steps: u64) -> std::io::Result<()> {
    let io = |r: std::io::Result<()>| match r {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    };
    io(std::fs::remove_dir_all(results.join("plots")))?;
    for name in ["profiles.csv", "damage.json", "drying.csv"] {
        io(std::fs::remove_file(results.join(name)))?;
    }
    let gathered = results.join("vtk");
    for (kind, process) in FRAME_KINDS {
        let work = results.join(process).join("vtk");
        std::fs::create_dir_all(&work)?;
        io(std::fs::remove_file(gathered.join(format!("{kind}.pvd"))))?;
        for dir in [&gathered, &work] {
            let Ok(entries) = std::fs::read_dir(dir) else {
                continue;
            };
            for entry in entries.flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                match parse_frame_file_name(&name) {
                    // An earlier frame in the peer's directory stays where it is.
                    Some((k, step)) if k == kind && step < steps && dir == &gathered => {
                        std::fs::rename(entry.path(), work.join(&name))?;
                    }
                    Some((k, step)) if k == kind && step < steps => {}
                    Some((k, _)) if k == kind => std::fs::remove_file(entry.path())?,
                    _ if name.starts_with(kind) && name.ends_with(".tmp") => {
                        std::fs::remove_file(entry.path())?
                    }
                    _ => {}
                }
            }
        }
    }
    // Gone if it is empty now; anything else in it stays.
    let _ = std::fs::remove_dir(&gathered);
    for process in PEERS {
        let Ok(entries) = std::fs::read_dir(results.join(process)) else {
            continue;
        };
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with("checkpoint_") {
                std::fs::remove_file(entry.path())?;
            }
        }
    }
    let root = results.join(DIR);
    if let Ok(entries) = std::fs::read_dir(&root) {
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().ends_with(".tmp") {
                std::fs::remove_dir_all(entry.path())?;
            }
        }
    }
    Ok(())
}
