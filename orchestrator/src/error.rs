//! Why a run stopped early, and the exit code each reason maps to.

use crate::supervisor::Ending;
use protocol::config::ConfigError;
use protocol::{exit_code, ProtocolError};

/// Where in the run something happened, for messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Spawning, hello, handshake, ready.
    Startup,
    /// Inside the coupling loop.
    Step(u64),
    /// After the loop.
    Shutdown,
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Startup => write!(f, "start-up"),
            Self::Step(k) => write!(f, "coupling step {k}"),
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
    /// The packing or another input file was refused.
    #[error("{0}")]
    Input(String),
    /// The results directory already holds a run; it is left untouched.
    #[error("{0}")]
    ResultsExist(String),
    /// The results directory could not be written.
    #[error("cannot write {what}: {reason}")]
    Io {
        /// File or directory.
        what: String,
        /// OS error.
        reason: String,
    },
    /// A peer program could not be started.
    #[error("cannot start {process} ({program}): {reason}")]
    Spawn {
        /// Role name.
        process: &'static str,
        /// Program path.
        program: String,
        /// OS error.
        reason: String,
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
        error: ProtocolError,
        /// When.
        stage: Stage,
    },
    /// Ctrl-C or SIGTERM.
    #[error("interrupted during {0}")]
    Interrupted(Stage),
}

impl RunError {
    /// The exit code of the orchestrator for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(_) | Self::Spawn { .. } => exit_code::CONFIG,
            Self::Input(_) => exit_code::INPUT,
            Self::ResultsExist(_) => exit_code::RESULTS_EXIST,
            Self::Io { .. } => exit_code::FAILURE,
            // A peer that refused its input or the exchange passes its reason on; a crash, a
            // kill or an internal error is a peer failure.
            Self::PeerDied {
                ending: Ending::Exited(code),
                ..
            } if [
                exit_code::CONFIG,
                exit_code::INPUT,
                exit_code::PROTOCOL,
                exit_code::TIMEOUT,
                exit_code::NOT_IMPLEMENTED,
            ]
            .iter()
            .any(|&c| i32::from(c) == *code) =>
            {
                *code as u8
            }
            Self::PeerDied { .. } => exit_code::PEER_FAILED,
            Self::Protocol { error, .. } => error.exit_code(),
            Self::Interrupted(_) => exit_code::INTERRUPTED,
        }
    }

    /// Wraps a protocol error, turning a termination signal into [`RunError::Interrupted`].
    pub fn protocol(error: ProtocolError, stage: Stage) -> Self {
        match error {
            ProtocolError::Interrupted => Self::Interrupted(stage),
            error => Self::Protocol { error, stage },
        }
    }

    /// Shorthand for an I/O error.
    pub fn io(what: impl std::fmt::Display, error: std::io::Error) -> Self {
        Self::Io {
            what: what.to_string(),
            reason: error.to_string(),
        }
    }
}
