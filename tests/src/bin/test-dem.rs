//! Test double of `dem-proc serve`: verified forces, deterministic positions and bond reports.

use clap::Parser;
use integration_tests::*;
use protocol::messages::{BondBreak, BreakMode, DemReportHeader, Role};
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
    output::logging::init();
    exit_with(run(&Cli::parse()))
}

fn run(cli: &Cli) -> Result<(), DoubleError> {
    let Serve::Serve(args) = &cli.serve;
    // The double announces one bond per particle.
    let setup = match cli.faults.start(args, Role::Dem, |n| n)? {
        Start::Connect(setup) => setup,
        Start::Refused => return Ok(()),
    };
    let n = setup.particle_count.max(1);
    let mut dem = DemPeer::connect(setup)?;
    let (mut checked, mut steps) = (0u64, 0u64);
    let mut positions = Vec::new();
    while let DemEvent::Forces(forces) = dem.next_forces()? {
        let step = forces.header().coupling_step;
        cli.faults.act_at(step, &args.work_dir);
        if let Some(i) = first_mismatch(Payload::Forces, step, forces.values()) {
            let reason = format!("value {i} differs from what pnm-proc wrote");
            return Err(ProtocolError::refused("forces", step, reason).into());
        }
        checked += forces.values().len() as u64;
        drop(forces);
        if dem.two_way() {
            fill_payload(
                &mut positions,
                Payload::Positions,
                step,
                dem.particle_count(),
            );
            dem.send_positions(&positions)?;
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
