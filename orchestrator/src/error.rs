//! Why a run stopped early, and the exit code each reason maps to.

use crate::supervisor::Ending;
use output::TableError;
use protocol::config::ConfigError;
use protocol::packing::PackingError;
use protocol::{exit_code, ProtocolError};
use std::path::PathBuf;

/// Where in the run something happened, for messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Spawning, hello, handshake, ready.
    Startup,
    /// Inside the coupling loop.
    Step(u64),
    /// Writing the checkpoint after this many steps.
    Checkpoint(u64),
    /// After the loop.
    Shutdown,
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Startup => write!(f, "start-up"),
            Self::Step(k) => write!(f, "coupling step {k}"),
            Self::Checkpoint(k) => write!(f, "the checkpoint after {k} steps"),
            Self::Shutdown => write!(f, "shutdown"),
        }
    }
}

/// Everything that ends a run before it completes.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The configuration was refused.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The built-in default configuration was refused (a bug in this build).
    #[error("built-in default config: {0}")]
    BuiltinConfig(#[source] ConfigError),
    /// The run id of the command line cannot name shared-memory files.
    #[error(transparent)]
    RunId(ProtocolError),
    /// The packing file was refused.
    #[error(transparent)]
    Packing(#[from] PackingError),
    /// `[network] boundary_layer_packing` names no file.
    #[error("[network] boundary_layer_packing = {value:?}: {}: {source}", path.display())]
    BoundaryLayerPacking {
        /// The value in the config.
        value: String,
        /// The path it resolves to.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The results directory already holds a run.
    #[error("results directory {} already holds a run; choose another --out or move it away", .0.display())]
    ResultsTaken(PathBuf),
    /// `dem-proc generate` failed.
    #[error("packing generation failed ({status}): {last_line}")]
    Generate {
        /// How the generator ended.
        status: std::process::ExitStatus,
        /// The last line of its log.
        last_line: String,
    },
    /// A file or directory of the results could not be written.
    #[error("cannot write {what}: {source}")]
    Io {
        /// File or directory.
        what: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A table of the results could not be written.
    #[error("cannot write {0}")]
    Table(#[from] TableError),
    /// The tables could not be read back for the plots and the `.pvd` times.
    #[error("cannot read the step history back from the tables: {0}")]
    History(#[from] crate::history::HistoryError),
    /// A peer program could not be started.
    #[error("cannot start {process} ({}): {source}", program.display())]
    Spawn {
        /// Role name.
        process: &'static str,
        /// Program path.
        program: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A peer exited or was killed while the run needed it.
    #[error("{process} (pid {pid}) {ending} during {stage}{}", last_line.as_ref().map(|l| format!("; its last message: {l}")).unwrap_or_default())]
    PeerDied {
        /// Role name.
        process: &'static str,
        /// Its pid.
        pid: u32,
        /// How it ended.
        ending: Ending,
        /// When.
        stage: Stage,
        /// Last error line on its stderr.
        last_line: Option<String>,
    },
    /// The exchange failed: timeout, handshake mismatch, malformed message.
    #[error("{error} (during {stage})")]
    Protocol {
        /// What went wrong.
        #[source]
        error: ProtocolError,
        /// When.
        stage: Stage,
    },
    /// Ctrl-C or SIGTERM.
    #[error("interrupted during {0}")]
    Interrupted(Stage),
    /// `--resume DIR`: the results directory has no complete checkpoint.
    #[error("--resume {}: no complete checkpoint in {}/checkpoints (checkpoints need [output] checkpoint_every_steps or checkpoint_every_s and peers that support them)", .0.display(), .0.display())]
    NoCheckpoint(PathBuf),
    /// `--resume`: a checkpoint file was refused (truncated, corrupted, another version, not
    /// of this run).
    #[error("--resume: checkpoint file {} refused: {source}", path.display())]
    CheckpointRefused {
        /// The state file.
        path: PathBuf,
        /// Why.
        #[source]
        source: protocol::checkpoint::CheckpointError,
    },
    /// `--resume`: the configuration is not the one the checkpoint was taken with.
    #[error("--resume: the configuration differs from the checkpoint's ({what}); a run continues only with the config it started with")]
    ConfigChanged {
        /// What differs.
        what: String,
    },
    /// `--resume`: the packing file is not the one the checkpoint was taken with.
    #[error("--resume: packing {} has digest {now:#018x}, the checkpoint was taken with {then:#018x}", path.display())]
    PackingChanged {
        /// The packing file.
        path: PathBuf,
        /// Its digest now.
        now: u64,
        /// The checkpoint's.
        then: u64,
    },
    /// `--resume`: a peer of the run does not announce the checkpoint capability.
    #[error("--resume: {process} does not support checkpoints (no checkpoint capability in its Hello); this run cannot be resumed")]
    NoCheckpointSupport {
        /// Which peer.
        process: &'static str,
    },
    /// A checkpoint could not be written (the run goes on without it).
    #[error("checkpoint after {step} steps not written: {source}")]
    CheckpointWrite {
        /// Steps completed.
        step: u64,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

impl RunError {
    /// The exit code of the orchestrator for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(e) => e.exit_code(),
            Self::RunId(e) | Self::Protocol { error: e, .. } => e.exit_code(),
            Self::Packing(e) => e.exit_code(),
            // A program that cannot be started is a configuration refused (PROTOCOL.md).
            Self::Spawn { .. } => exit_code::CONFIG,
            // A config value naming no file, as pnm-proc refuses the same value.
            Self::BoundaryLayerPacking { .. } => exit_code::CONFIG,
            // dem-proc generate refusing its config (3) or input is passed on, as for a peer;
            // a crash is a peer failure.
            Self::Generate { status, .. } => status
                .code()
                .map_or(exit_code::PEER_FAILED, exit_code::for_peer_exit),
            Self::ResultsTaken(_) => exit_code::RESULTS_EXIST,
            Self::BuiltinConfig(_) | Self::Io { .. } | Self::Table(_) | Self::History(_) => {
                exit_code::FAILURE
            }
            // A peer that refused its input or the exchange passes its reason on; a crash, a
            // kill or an internal error is a peer failure.
            Self::PeerDied {
                ending: Ending::Exited(code),
                ..
            } => exit_code::for_peer_exit(*code),
            Self::PeerDied { .. } => exit_code::PEER_FAILED,
            Self::Interrupted(_) => exit_code::INTERRUPTED,
            Self::ConfigChanged { .. } => exit_code::CONFIG,
            Self::NoCheckpoint(_)
            | Self::CheckpointRefused { .. }
            | Self::PackingChanged { .. } => exit_code::INPUT,
            Self::NoCheckpointSupport { .. } => exit_code::NOT_IMPLEMENTED,
            Self::CheckpointWrite { .. } => exit_code::FAILURE,
        }
    }

    /// Wraps a protocol error, turning a termination signal into [`RunError::Interrupted`].
    pub fn protocol(error: ProtocolError, stage: Stage) -> Self {
        match error {
            ProtocolError::Interrupted => Self::Interrupted(stage),
            error => Self::Protocol { error, stage },
        }
    }

    /// Shorthand for [`RunError::Io`].
    pub fn io(what: impl std::fmt::Display, source: std::io::Error) -> Self {
        Self::Io {
            what: what.to_string(),
            source,
        }
    }
}
