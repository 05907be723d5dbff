//! Test double of `pnm-proc serve`: deterministic forces, verified positions.

use clap::Parser;
use integration_tests::{exit_with, first_mismatch, payload_value, FaultFlags, Payload, Serve};
use protocol::messages::PnmReport;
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
    results::logging::init();
    exit_with(run(&Cli::parse()))
}

fn run(cli: &Cli) -> Result<(), ProtocolError> {
    let Serve::Serve(args) = &cli.serve;
    let setup = cli.faults.connect_setup(args, |_| 0)?;
    let mut pnm = PnmPeer::connect(setup)?;
    let mut checked = 0u64;
    loop {
        let step = match pnm.next_command()? {
            PnmCommand::Stop => break,
            PnmCommand::Step(step) => step,
        };
        cli.faults.act_at(step, &args.work_dir);
        if pnm.two_way() && step > 0 {
            let positions = pnm.receive_positions()?;
            if let Some(i) = first_mismatch(Payload::Positions, step - 1, positions.values()) {
                return Err(ProtocolError::Unexpected(format!(
                    "positions of step {} differ from what dem-proc wrote at value {i}",
                    step - 1
                )));
            }
            checked += positions.values().len() as u64;
        }
        let nan = cli.nan_at_step == Some(step);
        let fill = |values: &mut [f64]| {
            for (i, v) in values.iter_mut().enumerate() {
                *v = payload_value(Payload::Forces, step, i);
            }
            if nan {
                values[values.len() / 2] = f64::NAN;
            }
        };
        let saturation = 1.0 / (1.0 + step as f64);
        if cli.short_at_step == Some(step) {
            let len = pnm.particle_count() as usize * 3 - 1;
            pnm.send_forces_with_len(len, step, step as f64, saturation, fill)?;
        } else {
            pnm.send_forces(step, step as f64, saturation, fill)?;
        }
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
