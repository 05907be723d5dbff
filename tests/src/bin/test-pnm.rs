//! Test double of `pnm-proc serve`: deterministic forces, verified positions.

use clap::Parser;
use integration_tests::*;
use protocol::messages::{PnmReport, Role};
use protocol::peer::{PnmCommand, PnmPeer};
use protocol::ProtocolError;
use std::process::ExitCode;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    faults: FaultFlags,
    /// Put a NaN into the forces of this step.
    #[arg(long)]
    nan_at_step: Option<u64>,
    /// Send one force value too few at this step.
    #[arg(long)]
    short_at_step: Option<u64>,
    #[command(subcommand)]
    serve: Serve,
}

fn main() -> ExitCode {
    output::logging::init();
    exit_with(run(&Cli::parse()))
}

fn run(cli: &Cli) -> Result<(), DoubleError> {
    let Serve::Serve(args) = &cli.serve;
    let setup = match cli.faults.start(args, Role::Pnm, |_| 0)? {
        Start::Connect(setup) => setup,
        Start::Refused => return Ok(()),
    };
    let mut pnm = PnmPeer::connect(setup)?;
    let mut checked = 0u64;
    let mut forces = Vec::new();
    loop {
        let step = match pnm.next_command()? {
            PnmCommand::Stop => break,
            PnmCommand::Step(step) => step,
            // No checkpoint capability announced: the orchestrator must not ask.
            PnmCommand::Checkpoint(_) => {
                return Err(ProtocolError::UnexpectedCommand {
                    expected: "Step or Stop (no checkpoint capability)",
                    found: protocol::messages::Command::Checkpoint as u32,
                }
                .into())
            }
        };
        cli.faults.act_at(step, &args.work_dir);
        if pnm.two_way() && step > 0 {
            let positions = pnm.receive_positions()?;
            if let Some(i) = first_mismatch(Payload::Positions, step - 1, positions.values()) {
                let reason = format!("value {i} differs from what dem-proc wrote");
                return Err(ProtocolError::refused("positions", step - 1, reason).into());
            }
            checked += positions.values().len() as u64;
        }
        fill_payload(&mut forces, Payload::Forces, step, pnm.particle_count());
        if cli.nan_at_step == Some(step) {
            let middle = forces.len() / 2;
            forces[middle] = f64::NAN;
        }
        let sent = if cli.short_at_step == Some(step) {
            &forces[..forces.len() - 1]
        } else {
            &forces[..]
        };
        let saturation = 1.0 / (1.0 + step as f64);
        pnm.send_forces(step, step as f64, saturation, sent)?;
        pnm.send_report(PnmReport {
            drying_step: step,
            time_s: step as f64,
            saturation,
            ..Default::default()
        })?;
    }
    tracing::info!("verified {checked} position values");
    Ok(())
}
