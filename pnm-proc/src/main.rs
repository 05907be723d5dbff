//! `pnm-proc`: builds pore networks, dries them, and serves the PNM side of a coupled run.
//!
//! Each subcommand is a list of stages over the `pnm` library (`cli::network`, `cli::dry`,
//! `serve`) returning one [`error::Error`]; `main` logs it with its sources
//! (`output::logging::report`) and exits with its `exit_code()`.

mod cli;
mod error;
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
    output::logging::init();
    let cli = Cli::parse();
    let (name, result) = match &cli.command {
        Command::Network(args) => ("network", cli::network::run(args)),
        Command::Dry(args) => ("dry", cli::dry::run(args)),
        Command::Serve(args) => ("serve", serve::run(args)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("pnm-proc {name}: {}", output::logging::report(&e));
            ExitCode::from(e.exit_code())
        }
    }
}
