//! `pnm-proc network` (being written).

use std::process::ExitCode;

/// Arguments of `pnm-proc network`.
#[derive(clap::Args)]
pub struct NetworkArgs {}

/// Runs the subcommand.
pub fn run(_args: NetworkArgs) -> ExitCode {
    tracing::error!("pnm-proc network is not implemented yet");
    ExitCode::from(1)
}
