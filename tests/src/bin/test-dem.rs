//! Test double of `dem-proc serve`: verified forces, deterministic positions and bond reports.

use clap::Parser;
use integration_tests::{exit_with, first_mismatch, payload_value, FaultFlags, Payload, Serve};
use protocol::messages::{BondBreak, BreakMode, DemReportHeader};
use protocol::peer::{DemEvent, DemPeer};
use protocol::ProtocolError;
use std::process::ExitCode;

/// Every this many steps the double reports one broken bond, to exercise bonds.csv.
const BREAK_EVERY: u64 = 1000;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    faults: FaultFlags,
    #[command(subcommand)]
    serve: Serve,
}

fn main() -> ExitCode {
    results::logging::init();
    exit_with(run(&Cli::parse()))
}

fn run(cli: &Cli) -> Result<(), ProtocolError> {
    let Serve::Serve(args) = &cli.serve;
    // The double announces one bond per particle.
    let setup = cli.faults.connect_setup(args, |n| n)?;
    let n = setup.particle_count.max(1);
    let mut dem = DemPeer::connect(setup)?;
    let (mut checked, mut steps) = (0u64, 0u64);
    while let DemEvent::Forces(forces) = dem.next_forces()? {
        let step = forces.header().coupling_step;
        cli.faults.act_at(step, &args.work_dir);
        if let Some(i) = first_mismatch(Payload::Forces, step, forces.values()) {
            return Err(ProtocolError::Unexpected(format!(
                "forces of step {step} differ from what pnm-proc wrote at value {i}"
            )));
        }
        checked += forces.values().len() as u64;
        drop(forces);
        if dem.two_way() {
            dem.send_positions(|values| {
                for (i, v) in values.iter_mut().enumerate() {
                    *v = payload_value(Payload::Positions, step, i);
                }
            })?;
        }
        let broken: Vec<BondBreak> = if step % BREAK_EVERY == BREAK_EVERY - 1 {
            let bond = (step / BREAK_EVERY) % n;
            vec![BondBreak::new(
                bond,
                [bond, (bond + 1) % n],
                BreakMode::Shear,
                [0.0, 0.0, step as f64],
            )]
        } else {
            Vec::new()
        };
        dem.send_report(
            DemReportHeader {
                iterations: step,
                converged: 1,
                intact_bonds: n,
                ..Default::default()
            },
            &broken,
        )?;
        steps += 1;
    }
    tracing::info!("verified {checked} force values in {steps} steps");
    Ok(())
}
