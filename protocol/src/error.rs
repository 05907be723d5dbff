//! Errors of the exchange and of a peer's inputs, each naming what went wrong, and the exit
//! codes they map to.
//!
//! Each error type maps itself to an exit code once ([`ProtocolError::exit_code`],
//! [`InputError::exit_code`], and for their parts [`ConfigError::exit_code`] and
//! [`PackingError::exit_code`]); error types of the binaries wrap these and delegate.

use crate::config::ConfigError;
use crate::packing::PackingError;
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
    /// The requested feature is not implemented (for peers of your own: e.g. a DEM that
    /// supports only one-way coupling). No drysim process uses it today.
    pub const NOT_IMPLEMENTED: u8 = 8;
    /// The results directory already holds a run (`run.json` exists); nothing was written
    /// (orchestrator only).
    pub const RESULTS_EXIST: u8 = 9;
    /// Stopped by SIGINT/SIGTERM (Ctrl-C) after an orderly shutdown.
    pub const INTERRUPTED: u8 = 130;

    /// The codes a peer exits with that the orchestrator passes on as its own: the peer
    /// refused its configuration, its input or the exchange, waited in vain, or lacks a
    /// feature (PROTOCOL.md section 1).
    pub const PASSED_ON: [u8; 5] = [CONFIG, INPUT, PROTOCOL, TIMEOUT, NOT_IMPLEMENTED];

    /// The orchestrator's exit code for a peer that exited with `code`: the same code when it
    /// is one of [`PASSED_ON`], else [`PEER_FAILED`] (a crash or an internal error).
    ///
    /// ```
    /// use protocol::exit_code::{for_peer_exit, INPUT, PEER_FAILED};
    /// assert_eq!(for_peer_exit(4), INPUT);
    /// assert_eq!(for_peer_exit(1), PEER_FAILED);
    /// assert_eq!(for_peer_exit(-1), PEER_FAILED);
    /// ```
    pub fn for_peer_exit(code: i32) -> u8 {
        PASSED_ON
            .into_iter()
            .find(|&c| i32::from(c) == code)
            .unwrap_or(PEER_FAILED)
    }
}

/// An error kept as the source of another: iceoryx2's in [`ProtocolError::Transport`], a peer's own
/// in [`ProtocolError::Refused`].
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Everything that can go wrong in the exchange.
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    /// The run id has characters or a length that cannot name shared-memory files.
    #[error("invalid run id {0:?}: use 1..=40 ASCII letters, digits, '-' or '_'")]
    InvalidRunId(String),
    /// iceoryx2 refused to create or open something.
    #[error("shared-memory transport: {what}: {source}")]
    Transport {
        /// What was being created or used.
        what: String,
        /// iceoryx2's error.
        #[source]
        source: BoxError,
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
    /// Both peers loaded the same packing, but not the run's packing file.
    #[error("pnm-proc and dem-proc loaded packing {peers:#018x}, the run's packing file is {file:#018x}")]
    PackingFileMismatch {
        /// Digest both peers announced.
        peers: u64,
        /// Digest of the run's packing file.
        file: u64,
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
    /// A message names a role that does not exist.
    #[error("{channel}: unknown role {role} (1 = PNM, 2 = DEM)")]
    UnknownRole {
        /// Channel name.
        channel: &'static str,
        /// The role on the wire.
        role: u32,
    },
    /// A control command that does not fit this point of the exchange.
    #[error("control: expected {expected}, got command {found}")]
    UnexpectedCommand {
        /// What was expected at this point.
        expected: &'static str,
        /// The command on the wire.
        found: u32,
    },
    /// The orchestrator sent Stop instead of Start: it refused the handshake.
    #[error("the orchestrator stopped the run during the handshake (see its log)")]
    StoppedDuringHandshake,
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
    /// A broken bond in a DEM report that cannot be (PROTOCOL.md section 6).
    #[error("dem-report of coupling step {step}: broken bond {bond_id}: {problem}")]
    InvalidBondBreak {
        /// Coupling step.
        step: u64,
        /// The bond id on the wire.
        bond_id: u64,
        /// What is wrong with it.
        problem: &'static str,
    },
    /// A report whose values cannot be (PROTOCOL.md section 6).
    #[error("{channel} of coupling step {step}: {problem}")]
    InvalidReport {
        /// Channel name.
        channel: &'static str,
        /// Coupling step.
        step: u64,
        /// What is wrong with it.
        problem: &'static str,
    },
    /// A call that does not fit this point of the exchange or this coupling mode (a bug in
    /// the calling peer).
    #[error("{0} (PROTOCOL.md section 5)")]
    OutOfTurn(&'static str),
    /// A payload passed the protocol's checks but the receiving peer cannot use it.
    #[error("{channel} of coupling step {step} refused: {source}")]
    Refused {
        /// Channel name.
        channel: &'static str,
        /// Coupling step.
        step: u64,
        /// The receiver's own reason.
        #[source]
        source: BoxError,
    },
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
            Self::Transport { .. } | Self::OrchestratorGone | Self::OutOfTurn(_) => {
                exit_code::FAILURE
            }
            Self::Timeout { .. } => exit_code::TIMEOUT,
            Self::Interrupted => exit_code::INTERRUPTED,
            Self::VersionMismatch { .. }
            | Self::ParticleCountMismatch { .. }
            | Self::DigestMismatch { .. }
            | Self::PackingFileMismatch { .. }
            | Self::HandshakeField { .. }
            | Self::UnknownRole { .. }
            | Self::UnexpectedCommand { .. }
            | Self::StoppedDuringHandshake
            | Self::PayloadLength { .. }
            | Self::HeaderField { .. }
            | Self::NonFinite { .. }
            | Self::StepOutOfOrder { .. }
            | Self::InvalidBondBreak { .. }
            | Self::InvalidReport { .. }
            | Self::Refused { .. } => exit_code::PROTOCOL,
        }
    }

    /// Shorthand for [`ProtocolError::Transport`].
    pub fn transport(what: impl Into<String>, source: impl Into<BoxError>) -> Self {
        Self::Transport {
            what: what.into(),
            source: source.into(),
        }
    }

    /// Shorthand for [`ProtocolError::Refused`]: the payload of `channel` in coupling step
    /// `step` is well-formed, but the receiver cannot use it for `reason`.
    pub fn refused(channel: &'static str, step: u64, reason: impl Into<BoxError>) -> Self {
        Self::Refused {
            channel,
            step,
            source: reason.into(),
        }
    }
}

/// Why a peer could not load its inputs (the config and the packing of its `serve` command
/// line).
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// Config refused.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Packing refused.
    #[error(transparent)]
    Packing(#[from] PackingError),
}

impl InputError {
    /// [`exit_code::CONFIG`] or [`exit_code::INPUT`].
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(e) => e.exit_code(),
            Self::Packing(e) => e.exit_code(),
        }
    }
}

impl ConfigError {
    /// [`exit_code::CONFIG`]: every config problem, a missing file included.
    pub fn exit_code(&self) -> u8 {
        exit_code::CONFIG
    }
}

impl PackingError {
    /// [`exit_code::INPUT`]: every packing problem, a missing file included.
    pub fn exit_code(&self) -> u8 {
        exit_code::INPUT
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transport_errors_keep_their_source() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such segment");
        let e = ProtocolError::transport("open forces", io);
        let source = std::error::Error::source(&e).expect("source kept");
        assert_eq!(source.to_string(), "no such segment");
        assert_eq!(
            e.to_string(),
            "shared-memory transport: open forces: no such segment"
        );
        assert_eq!(e.exit_code(), exit_code::FAILURE);
    }

    #[test]
    fn refusals_are_passed_on_and_everything_else_is_a_peer_failure() {
        for code in [3, 4, 5, 6, 8] {
            assert_eq!(i32::from(exit_code::for_peer_exit(code)), code);
        }
        // A peer that exits 0 mid-run, crashes (1), is killed (no code) or was interrupted.
        for code in [0, 1, 2, 7, 130, -1] {
            assert_eq!(exit_code::for_peer_exit(code), exit_code::PEER_FAILED);
        }
    }
}
