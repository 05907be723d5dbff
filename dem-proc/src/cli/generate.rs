//! `dem-proc generate` (being written).

use std::process::ExitCode;

/// Arguments of `dem-proc generate`.
#[derive(clap::Args)]
pub struct GenerateArgs {}

/// Runs the subcommand.
pub fn run(_args: GenerateArgs) -> ExitCode {
    tracing::error!("dem-proc generate is not implemented yet");
    ExitCode::from(1)
}
