//! `pnm-proc`: builds pore networks, dries them, and serves the PNM side of a coupled run.

mod cli;
mod serve;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "pnm-proc",
    version,
    about = "Pore network model of a drying particle aggregate"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build the pore network of a packing.
    Network(cli::network::NetworkArgs),
    /// Dry a pore network (TPNM) and write kinetics and profiles.
    Dry(cli::dry::DryArgs),
    /// Serve the PNM side of a coupled run (started by the orchestrator; see PROTOCOL.md).
    Serve(protocol::cli::ServeArgs),
}

fn main() -> ExitCode {
    results::logging::init();
    let cli = Cli::parse();
    match cli.command {
        Command::Network(args) => cli::network::run(args),
        Command::Dry(args) => cli::dry::run(args),
        Command::Serve(args) => serve::run(args),
    }
}
