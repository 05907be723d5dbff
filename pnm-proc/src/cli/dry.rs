//! `pnm-proc dry` (being written).

use std::process::ExitCode;

/// Arguments of `pnm-proc dry`.
#[derive(clap::Args)]
pub struct DryArgs {}

/// Runs the subcommand.
pub fn run(_args: DryArgs) -> ExitCode {
    tracing::error!("pnm-proc dry is not implemented yet");
    ExitCode::from(1)
}
