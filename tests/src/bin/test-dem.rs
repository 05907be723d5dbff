//! Test double of `dem-proc serve`: verified forces, deterministic positions and bond reports.

use clap::Parser;
use integration_tests::{first_mismatch, payload_value, Payload};
use protocol::messages::{BondBreak, BreakMode, DemReportHeader};
use protocol::peer::{DemEvent, DemPeer};
use protocol::ProtocolError;
use std::process::ExitCode;
use std::time::Duration;

/// Every this many steps the double reports one broken bond, to exercise bonds.csv.
const BREAK_EVERY: u64 = 1000;

#[derive(Parser)]
struct Cli {
    /// SIGKILL itself when the forces of this step arrive.
    #[arg(long)]
    die_at_step: Option<u64>,
    /// Stop answering at this step.
    #[arg(long)]
    hang_at_step: Option<u64>,
    /// Announce this protocol version.
    #[arg(long)]
    protocol_version: Option<u32>,
    /// Announce this many particles more than the packing has.
    #[arg(long, default_value_t = 0)]
    particle_offset: i64,
    #[command(subcommand)]
    serve: Serve,
}

#[derive(clap::Subcommand)]
enum Serve {
    Serve(protocol::cli::ServeArgs),
}

fn main() -> ExitCode {
    protocol::logging::init();
    let cli = Cli::parse();
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}

fn run(cli: &Cli) -> Result<(), ProtocolError> {
    let Serve::Serve(args) = &cli.serve;
    let inputs = args
        .load()
        .map_err(|e| ProtocolError::Unexpected(e.to_string()))?;
    let n = inputs.packing.len() as u64;
    let mut setup = args.peer_setup(&inputs, inputs.packing.len() as u64)?;
    setup.particle_count = (n as i64 + cli.particle_offset) as u64;
    setup.protocol_version = cli.protocol_version.unwrap_or(setup.protocol_version);
    let mut dem = DemPeer::connect(setup)?;
    let (mut checked, mut steps) = (0u64, 0u64);
    while let DemEvent::Forces(forces) = dem.next_forces()? {
        let step = forces.header().coupling_step;
        if cli.die_at_step == Some(step) {
            integration_tests::record_kill_time(&args.work_dir);
            // SAFETY: sending a signal to ourselves has no memory-safety implications.
            unsafe { libc::kill(libc::getpid(), libc::SIGKILL) };
        }
        if cli.hang_at_step == Some(step) {
            loop {
                std::thread::sleep(Duration::from_secs(3600));
            }
        }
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
