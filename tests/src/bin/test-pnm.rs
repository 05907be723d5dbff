//! Test double of `pnm-proc serve`: deterministic forces, verified positions.

use clap::Parser;
use integration_tests::{first_mismatch, payload_value, Payload};
use protocol::messages::PnmReport;
use protocol::peer::{PnmCommand, PnmPeer};
use protocol::ProtocolError;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser)]
struct Cli {
    /// SIGKILL itself when asked for this step.
    #[arg(long)]
    die_at_step: Option<u64>,
    /// Stop answering at this step.
    #[arg(long)]
    hang_at_step: Option<u64>,
    /// Put a NaN into the forces of this step.
    #[arg(long)]
    nan_at_step: Option<u64>,
    /// Send one force value too few at this step.
    #[arg(long)]
    short_at_step: Option<u64>,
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
    let mut setup = args.peer_setup(&inputs, 0)?;
    setup.particle_count = (n as i64 + cli.particle_offset) as u64;
    setup.protocol_version = cli.protocol_version.unwrap_or(setup.protocol_version);
    let mut pnm = PnmPeer::connect(setup)?;
    let mut checked = 0u64;
    loop {
        let step = match pnm.next_command()? {
            PnmCommand::Stop => break,
            PnmCommand::Step(step) => step,
        };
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
