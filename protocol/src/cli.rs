//! The command line the orchestrator gives a peer process.
//!
//! The orchestrator runs `<program> <args from [processes]> serve --run-id ID --config FILE
//! --packing FILE --work-dir DIR`. A peer in another language parses the same four options.

use std::path::PathBuf;

/// Options of the `serve` subcommand of a peer.
#[derive(clap::Args, Clone, Debug)]
pub struct ServeArgs {
    /// Run identifier; every iceoryx2 resource of the run is named from it.
    #[arg(long)]
    pub run_id: String,
    /// The run configuration (TOML).
    #[arg(long)]
    pub config: PathBuf,
    /// The packing both peers start from (`id,x,y,z,radius`).
    #[arg(long)]
    pub packing: PathBuf,
    /// Directory for this peer's own files (logs, intermediate results).
    #[arg(long)]
    pub work_dir: PathBuf,
}

/// What every peer loads before it connects.
pub struct ServeInputs {
    /// The run configuration.
    pub config: crate::config::RunConfig,
    /// The packing.
    pub packing: crate::packing::Packing,
}

/// Why the inputs could not be loaded, with the exit code it maps to.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// Config refused.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// Packing refused.
    #[error(transparent)]
    Packing(#[from] crate::packing::PackingError),
}

impl InputError {
    /// [`crate::exit_code::CONFIG`] or [`crate::exit_code::INPUT`].
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(_) => crate::exit_code::CONFIG,
            Self::Packing(_) => crate::exit_code::INPUT,
        }
    }
}

impl ServeArgs {
    /// Reads and validates the config and the packing.
    pub fn load(&self) -> Result<ServeInputs, InputError> {
        let config = crate::config::RunConfig::read(&self.config)?;
        let packing = crate::packing::Packing::read(&self.packing)?;
        Ok(ServeInputs { config, packing })
    }

    /// The connection settings for a peer with `bond_count` bonds, from the loaded inputs.
    pub fn peer_setup(
        &self,
        inputs: &ServeInputs,
        bond_count: u64,
    ) -> Result<crate::peer::PeerSetup, crate::ProtocolError> {
        let coupling = &inputs.config.coupling;
        Ok(crate::peer::PeerSetup {
            run: crate::services::RunId::new(&self.run_id)?,
            particle_count: inputs.packing.len() as u64,
            packing_digest: inputs.packing.digest(),
            bond_count,
            coupling_mode: coupling.mode,
            startup_timeout: std::time::Duration::from_secs_f64(coupling.startup_timeout_s),
            // The orchestrator enforces the step timeout; a peer only gives up when the whole
            // run has clearly stalled.
            idle_timeout: std::time::Duration::from_secs_f64(coupling.step_timeout_s * IDLE_FACTOR),
            protocol_version: crate::messages::PROTOCOL_VERSION,
        })
    }
}

/// A peer waits this many step timeouts for a message before it gives up by itself.
pub const IDLE_FACTOR: f64 = 4.0;
