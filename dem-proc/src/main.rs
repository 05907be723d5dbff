//! `dem-proc`: generates packings and serves the DEM side of a coupled run.

mod cli;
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
    Generate(cli::generate::GenerateArgs),
    /// Serve the DEM side of a coupled run (started by the orchestrator; see PROTOCOL.md).
    Serve(protocol::cli::ServeArgs),
}

fn main() -> ExitCode {
    results::logging::init();
    let cli = Cli::parse();
    match cli.command {
        Command::Generate(args) => cli::generate::run(args),
        Command::Serve(args) => serve::run(args),
    }
}
