//! The command line the orchestrator gives a peer process.
//!
//! The orchestrator runs `<program> <args from [processes]> serve --run-id ID --config FILE
//! --packing FILE --work-dir DIR`. A peer in another language parses the same four options.

use crate::config::{CouplingConfig, PeerConfig};
use crate::error::{InputError, ProtocolError};
use crate::packing::Packing;
use crate::peer::PeerSetup;
use crate::services::RunId;
use std::path::PathBuf;
use std::time::Duration;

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
    /// Continue a run from this checkpoint state file (PROTOCOL.md section 12); only given to
    /// a peer that announced the checkpoint capability.
    #[arg(long)]
    pub resume: Option<PathBuf>,
}

/// What a peer of your own loads before it connects: the protocol's sections of the config
/// and the packing.
#[derive(Clone, Debug)]
pub struct PeerInputs {
    /// `[run]`, `[coupling]`, `[processes]`, `[output]`; other sections are ignored.
    pub config: PeerConfig,
    /// The packing both peers start from.
    pub packing: Packing,
}

impl ServeArgs {
    /// Reads and checks the config (the protocol's sections, [`PeerConfig`]) and the packing.
    pub fn load_peer_inputs(&self) -> Result<PeerInputs, InputError> {
        Ok(PeerInputs {
            config: PeerConfig::read(&self.config)?,
            packing: Packing::read(&self.packing)?,
        })
    }

    /// The connection settings for a peer with `bond_count` bonds that loaded `packing` and
    /// the `[coupling]` section `coupling`: no capabilities, first step 0 (set
    /// [`PeerSetup::capabilities`] and [`PeerSetup::first_step`] for checkpoints).
    pub fn peer_setup(
        &self,
        coupling: &CouplingConfig,
        packing: &Packing,
        bond_count: u64,
    ) -> Result<PeerSetup, ProtocolError> {
        Ok(PeerSetup {
            run: RunId::new(&self.run_id)?,
            particle_count: packing.len() as u64,
            packing_digest: packing.digest(),
            bond_count,
            coupling_mode: coupling.mode,
            startup_timeout: Duration::from_secs_f64(coupling.startup_timeout_s),
            // The orchestrator enforces the step timeout; a peer only gives up when the whole
            // run has clearly stalled.
            idle_timeout: Duration::from_secs_f64(coupling.step_timeout_s * IDLE_FACTOR),
            first_step_idle_timeout: Duration::from_secs_f64(coupling.step_timeout_s * IDLE_FACTOR),
            capabilities: 0,
            first_step: 0,
        })
    }
}

/// A peer waits this many step timeouts for a message before it gives up by itself.
pub const IDLE_FACTOR: f64 = 4.0;
