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
