//! Errors of the exchange, each naming what went wrong, and the exit codes they map to.

use std::time::Duration;

/// Exit codes shared by every drysim process (see PROTOCOL.md and README).
pub mod exit_code {
    /// Finished normally.
    pub const SUCCESS: u8 = 0;
    /// Internal error (a bug or an unexpected system failure).
    pub const FAILURE: u8 = 1;
    /// Bad command line (clap's own code).
    pub const USAGE: u8 = 2;
    /// Configuration refused: malformed TOML, unknown key, value out of range, missing file.
    pub const CONFIG: u8 = 3;
    /// Input data refused: packing or network file malformed, NaN, spheres outside the box.
    pub const INPUT: u8 = 4;
    /// Protocol violation: handshake mismatch, wrong payload shape, NaN in a payload, step out
    /// of order.
    pub const PROTOCOL: u8 = 5;
    /// A peer stayed silent beyond the configured timeout.
    pub const TIMEOUT: u8 = 6;
    /// A peer process died or exited with an error (orchestrator only).
    pub const PEER_FAILED: u8 = 7;
    /// The requested feature is not implemented yet.
    pub const NOT_IMPLEMENTED: u8 = 8;
    /// The results directory already holds a run (`run.json` exists); nothing was written
    /// (orchestrator only).
    pub const RESULTS_EXIST: u8 = 9;
    /// Stopped by SIGINT/SIGTERM (Ctrl-C) after an orderly shutdown.
    pub const INTERRUPTED: u8 = 130;
}

/// Everything that can go wrong in the exchange.
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    /// The run id has characters or a length that cannot name shared-memory files.
    #[error("invalid run id {0:?}: use 1..=40 ASCII letters, digits, '-' or '_'")]
    InvalidRunId(String),
    /// iceoryx2 refused to create or open something.
    #[error("shared-memory transport: {what}: {reason}")]
    Transport {
        /// What was being created or used.
        what: String,
        /// iceoryx2's error.
        reason: String,
    },
    /// Nothing arrived in time.
    #[error("timed out after {after:?} waiting for {waiting_for}")]
    Timeout {
        /// What was awaited.
        waiting_for: String,
        /// The timeout that expired.
        after: Duration,
    },
    /// The peer implements another protocol version.
    #[error(
        "protocol version mismatch: {process} speaks version {theirs}, this build speaks {ours}"
    )]
    VersionMismatch {
        /// Offending process.
        process: String,
        /// Its version.
        theirs: u32,
        /// Ours.
        ours: u32,
    },
    /// The two peers loaded packings of different sizes.
    #[error("particle count mismatch: pnm-proc has {pnm} particles, dem-proc has {dem}")]
    ParticleCountMismatch {
        /// PNM count.
        pnm: u64,
        /// DEM count.
        dem: u64,
    },
    /// Same count, different particles.
    #[error("packing digest mismatch: pnm-proc {pnm:#018x}, dem-proc {dem:#018x}: the peers loaded different packings")]
    DigestMismatch {
        /// PNM digest.
        pnm: u64,
        /// DEM digest.
        dem: u64,
    },
    /// A peer was configured for another coupling mode or unit system.
    #[error("{process} announced {field} = {theirs}, the run uses {ours}")]
    HandshakeField {
        /// Offending process.
        process: String,
        /// Field name.
        field: &'static str,
        /// Its value.
        theirs: u64,
        /// Expected value.
        ours: u64,
    },
    /// A payload has the wrong number of values.
    #[error("{channel} of coupling step {step}: payload has {found} values, handshake announced {expected} ({particles} particles x 3)")]
    PayloadLength {
        /// Channel name.
        channel: &'static str,
        /// Coupling step.
        step: u64,
        /// Expected length.
        expected: usize,
        /// Found length.
        found: usize,
        /// Particle count.
        particles: u64,
    },
    /// A header field disagrees with the handshake.
    #[error("{channel} of coupling step {step}: {field} = {found}, expected {expected}")]
    HeaderField {
        /// Channel name.
        channel: &'static str,
        /// Coupling step.
        step: u64,
        /// Field name.
        field: &'static str,
        /// Found value.
        found: u64,
        /// Expected value.
        expected: u64,
    },
    /// A value is NaN or infinite.
    #[error("{channel} of coupling step {step}: particle {particle} component {component} is {value} (not finite)")]
    NonFinite {
        /// Channel name.
        channel: &'static str,
        /// Coupling step.
        step: u64,
        /// Particle id.
        particle: usize,
        /// 0 = x, 1 = y, 2 = z.
        component: usize,
        /// The value.
        value: f64,
    },
    /// A message arrived for another step than expected: a step was lost, repeated or
    /// reordered.
    #[error("{channel}: expected coupling step {expected}, received step {found} (lost, repeated or reordered)")]
    StepOutOfOrder {
        /// Channel name.
        channel: &'static str,
        /// Expected step.
        expected: u64,
        /// Received step.
        found: u64,
    },
    /// A message that makes no sense at this point of the exchange.
    #[error("unexpected message: {0}")]
    Unexpected(String),
    /// The orchestrator (our parent) is gone.
    #[error("the orchestrator (parent process) is gone")]
    OrchestratorGone,
    /// SIGINT or SIGTERM was received.
    #[error("interrupted by a termination signal")]
    Interrupted,
}

impl ProtocolError {
    /// The process exit code this error maps to.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::InvalidRunId(_) => exit_code::USAGE,
            Self::Transport { .. } | Self::OrchestratorGone => exit_code::FAILURE,
            Self::Timeout { .. } => exit_code::TIMEOUT,
            Self::Interrupted => exit_code::INTERRUPTED,
            _ => exit_code::PROTOCOL,
        }
    }

    /// Shorthand for a transport error.
    pub fn transport(what: impl Into<String>, reason: impl std::fmt::Debug) -> Self {
        Self::Transport {
            what: what.into(),
            reason: format!("{reason:?}"),
        }
    }
}
