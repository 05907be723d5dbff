//! Everything that can end `dem-proc`, each with its source, and the one mapping to exit codes.

use protocol::config::ConfigError;
use protocol::exit_code;
use protocol::ProtocolError;
use std::path::PathBuf;

/// Why a `dem-proc` subcommand failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The run configuration was refused (`generate`).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The config or the packing named on the `serve` command line was refused.
    #[error(transparent)]
    Inputs(#[from] run_config::InputError),
    /// No packing could be generated from the configuration.
    #[error("{}: cannot generate a packing", config.display())]
    Generation {
        /// The configuration file.
        config: PathBuf,
        /// Why.
        #[source]
        source: dem::GenerationError,
    },
    /// The packing could not be bonded.
    #[error("cannot bond the packing")]
    Bonding(#[source] dem::DemError),
    /// The DEM refused the forces of a coupling step, or could not hand back its positions.
    #[error("coupling step {step}: the DEM refused the exchange")]
    Exchange {
        /// Coupling step.
        step: u64,
        /// Why.
        #[source]
        source: dem::DemError,
    },
    /// The exchange with the other processes failed.
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    /// A checkpoint state file was refused or could not be written (docs/restart.md).
    #[error("checkpoint {}", path.display())]
    Checkpoint {
        /// The state file.
        path: PathBuf,
        /// Why.
        #[source]
        source: protocol::checkpoint::CheckpointError,
    },
    /// A checkpoint state file of another dem-proc payload format (docs/restart.md).
    #[error(
        "checkpoint {}: dem-proc state format {}, this program reads {supported}",
        path.display(),
        found.map_or_else(|| "1 (no format header)".to_string(), |v| v.to_string())
    )]
    StateFormat {
        /// The state file.
        path: PathBuf,
        /// The format found; `None` for format 1, which had no header.
        found: Option<u32>,
        /// The format this program reads.
        supported: u32,
    },
    /// A result file could not be written.
    #[error("cannot write {}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

impl Error {
    /// The exit code of the process ([`protocol::exit_code`]).
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(_) | Self::Generation { .. } => exit_code::CONFIG,
            Self::Inputs(e) => e.exit_code(),
            Self::Bonding(dem::DemError::Config(_)) => exit_code::CONFIG,
            Self::Bonding(_) => exit_code::INPUT,
            Self::Exchange { .. } => exit_code::PROTOCOL,
            Self::Protocol(e) => e.exit_code(),
            Self::Checkpoint {
                source: protocol::checkpoint::CheckpointError::Io { .. },
                ..
            }
            | Self::Write { .. } => exit_code::FAILURE,
            Self::Checkpoint { .. } | Self::StateFormat { .. } => exit_code::INPUT,
        }
    }
}
