//! The one error type of `pnm-proc`: every way a subcommand can fail, each with its source, and
//! the one mapping to the exit codes of `protocol::exit_code`.

use pnm::coupling::CouplingError;
use pnm::drying::DryingError;
use pnm::network::update::UpdateError;
use pnm::network::NetworkError;
use protocol::exit_code;
use protocol::packing::PackingError;
use std::path::PathBuf;

/// Why a subcommand failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The run configuration was refused (the error names the file and key).
    #[error(transparent)]
    Config(#[from] protocol::config::ConfigError),
    /// A packing file was refused.
    #[error("{what} {}{}", path.display(), row.map(|r| format!(" row {r}")).unwrap_or_default())]
    Packing {
        /// `packing` or `boundary-layer packing`.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The file row (header = row 1) where the error names only the particle.
        row: Option<usize>,
        /// What was wrong.
        #[source]
        source: PackingError,
    },
    /// `[network] boundary_layer_packing` names a file that does not exist.
    #[error("[network] boundary_layer_packing = {given:?}: {} not found{hint}", path.display())]
    BoundaryLayerPackingMissing {
        /// The value in the config.
        given: String,
        /// Where it was looked for.
        path: PathBuf,
        /// How relative paths are resolved, for a relative value.
        hint: String,
    },
    /// The config or packing named on `serve`'s command line was refused.
    #[error(transparent)]
    ServeInputs(#[from] run_config::InputError),
    /// The pore network could not be built.
    #[error("pore network")]
    Network(#[source] NetworkError),
    /// The network file given as input was refused.
    #[error("input network")]
    ReadNetwork(#[source] NetworkError),
    /// The network file could not be written.
    #[error("network file")]
    WriteNetwork(#[source] NetworkError),
    /// The network does not hold one main sphere per particle of the packing.
    #[error("pore network has {network} main spheres for a packing of {packing}")]
    SphereCount {
        /// Main spheres of the network.
        network: u32,
        /// Particles of the packing.
        packing: usize,
    },
    /// The dryer could not be set up.
    #[error("drying")]
    Drying(#[from] DryingError),
    /// The network file given to `dry` was read, but the dryer refuses the network (or the
    /// `[drying]` section for it).
    #[error("{}: cannot dry this network", path.display())]
    UndryableNetwork {
        /// The network file.
        path: PathBuf,
        /// The dryer's reason (names the pore or throat).
        #[source]
        source: DryingError,
    },
    /// A coupling step (drain, forces, positions) failed.
    #[error(transparent)]
    Coupling(#[from] CouplingError),
    /// A checkpoint state file was refused or could not be written (docs/restart.md).
    #[error("checkpoint {}", path.display())]
    Checkpoint {
        /// The state file.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: protocol::checkpoint::CheckpointError,
    },
    /// The exchange with the orchestrator and the DEM failed.
    #[error(transparent)]
    Protocol(#[from] protocol::ProtocolError),
    /// A results table could not be written.
    #[error(transparent)]
    Table(#[from] output::TableError),
    /// A results file could not be written.
    #[error("cannot write {}", path.display())]
    Write {
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A JSON document could not be formed.
    #[error("JSON")]
    Json(#[from] serde_json::Error),
}

impl Error {
    /// The packing error of `path`, with the file row where the error names only the particle
    /// (ids run 0, 1, ... from row 2, so the row is id + 2).
    pub fn packing(what: &'static str, path: PathBuf, source: PackingError) -> Self {
        let row = match source {
            PackingError::NotFinite { id, .. } | PackingError::NonPositiveRadius { id, .. } => {
                Some(id + 2)
            }
            _ => None,
        };
        Self::Packing {
            what,
            path,
            row,
            source,
        }
    }

    /// A failed write of `path`.
    pub fn write(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| Self::Write { path, source }
    }

    /// The process exit code (`protocol::exit_code`).
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(_) | Self::BoundaryLayerPackingMissing { .. } => exit_code::CONFIG,
            Self::Packing { .. } | Self::ReadNetwork(_) => exit_code::INPUT,
            Self::ServeInputs(e) => e.exit_code(),
            Self::Network(e) => match e {
                NetworkError::SphereOutsideBox { .. } | NetworkError::EmptyBox { .. } => {
                    exit_code::INPUT
                }
                _ => exit_code::FAILURE,
            },
            Self::Drying(e) | Self::UndryableNetwork { source: e, .. } => drying_exit_code(e),
            Self::Coupling(e) => match e {
                CouplingError::Drying { source, .. } => drying_exit_code(source),
                CouplingError::Forces(_) => exit_code::FAILURE,
                CouplingError::PositionCount { .. } => exit_code::PROTOCOL,
                CouplingError::Update(u) => match u {
                    // What the DEM sent is not a set of centres of this packing.
                    UpdateError::PositionCount { .. } | UpdateError::NotFinite { .. } => {
                        exit_code::PROTOCOL
                    }
                    _ => exit_code::FAILURE,
                },
                CouplingError::Transfer(source) => drying_exit_code(source),
                // The checkpoint does not describe this network and config.
                CouplingError::ResumeDiverged { .. } | CouplingError::RestoredState(_) => {
                    exit_code::INPUT
                }
            },
            Self::Checkpoint {
                source: protocol::checkpoint::CheckpointError::Io { .. },
                ..
            } => exit_code::FAILURE,
            Self::Checkpoint { .. } => exit_code::INPUT,
            Self::Protocol(e) => e.exit_code(),
            Self::WriteNetwork(_)
            | Self::SphereCount { .. }
            | Self::Table(_)
            | Self::Write { .. }
            | Self::Json(_) => exit_code::FAILURE,
        }
    }
}

fn drying_exit_code(e: &DryingError) -> u8 {
    match e {
        DryingError::Network(_) => exit_code::INPUT,
        DryingError::Config(_) => exit_code::CONFIG,
        DryingError::Diffusion(_) => exit_code::FAILURE,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_names_every_source_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = Error::ReadNetwork(NetworkError::Io {
            path: "run/network.bin".into(),
            source: io,
        });
        assert_eq!(
            output::logging::report(&e),
            "input network: run/network.bin: cannot read or write the network file: no such file"
        );
        assert_eq!(e.exit_code(), exit_code::INPUT);
        let table = output::TableError::Io {
            path: "out/drying.csv".into(),
            source: std::io::Error::other("disk full"),
        };
        // The table error prints its source itself.
        assert_eq!(
            output::logging::report(&Error::Table(table)),
            "out/drying.csv: disk full"
        );
    }
}
