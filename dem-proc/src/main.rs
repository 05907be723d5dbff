//! `dem-proc`: generates packings and serves the DEM side of a coupled run.

mod error;
mod generate;
mod serve;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "dem-proc",
    version,
    about = "Bonded DEM of a particle aggregate"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate a packing (thesis 4.1) and write packing.csv and packing.json.
    Generate(generate::GenerateArgs),
    /// Serve the DEM side of a coupled run (started by the orchestrator; see PROTOCOL.md).
    Serve(protocol::cli::ServeArgs),
}

fn main() -> ExitCode {
    output::logging::init();
    let result = match Cli::parse().command {
        Command::Generate(args) => generate::run(&args),
        Command::Serve(args) => serve::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{}", output::logging::report(&e));
            ExitCode::from(e.exit_code())
        }
    }
}
