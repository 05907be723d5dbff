//! `rust-dem`: a minimal DEM peer in Rust, the starting point for a DEM of your own.
//!
//! It speaks the whole protocol (PROTOCOL.md) through [`protocol::peer::DemPeer`] and does the
//! least a DEM must: per coupling step it takes the capillary forces, relaxes the particles
//! under them, sends the positions back (two-way coupling) and reports. Its "DEM" is a
//! skeleton ([`springs`]): each particle hangs on a linear spring at its starting position,
//! so it moves by F / k and nothing else; there are no contacts and no bonds (it announces 0
//! bonds and never reports a broken one). Replace [`springs`] with your contact model and
//! keep the rest.
//!
//! Run it in a coupled run with `[processes.dem] program = "rust-dem"` (see
//! `configs/mono100-rust-dem.toml`); its own parameters go before `serve` in
//! `[processes.dem] args`. The orchestrator starts it as
//!
//! ```text
//! rust-dem [--stiffness N/m] [--step-fraction A] [--tolerance XI] [--max-iterations N] \
//!     serve --run-id ID --config FILE --packing FILE --work-dir DIR
//! ```

mod springs;

use clap::Parser;
use protocol::cli::ServeArgs;
use protocol::messages::DemReportHeader;
use protocol::peer::{DemEvent, DemPeer};
use protocol::{InputError, ProtocolError};
use springs::{SpringParameters, Springs};
use std::process::ExitCode;

#[derive(Parser)]
#[command(about = "Minimal DEM peer: particles on springs at their starting positions")]
struct Cli {
    /// Spring stiffness k (N/m): a particle moves by F / k.
    #[arg(long, default_value_t = 1e3)]
    stiffness: f64,
    /// Euler step dt k / gamma of the overdamped relaxation (-), in (0, 2); 1 jumps straight
    /// to equilibrium.
    #[arg(long, default_value_t = 0.5)]
    step_fraction: f64,
    /// Relaxed when the unbalanced force ratio falls below this (-).
    #[arg(long, default_value_t = 1e-10)]
    tolerance: f64,
    /// Euler steps per coupling step at most.
    #[arg(long, default_value_t = 10_000)]
    max_iterations: u64,
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Serve one coupled run (PROTOCOL.md section 1).
    Serve(ServeArgs),
}

/// Why the peer stopped: the two kinds of error a DEM of your own meets besides its own.
#[derive(Debug, thiserror::Error)]
enum PeerError {
    /// Bad `--stiffness`, `--step-fraction` or `--tolerance`.
    #[error("--{name} = {value}: {allowed}")]
    Parameter {
        name: &'static str,
        value: f64,
        allowed: &'static str,
    },
    /// The config or the packing was refused.
    #[error(transparent)]
    Input(#[from] InputError),
    /// The exchange failed.
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
}

impl PeerError {
    fn exit_code(&self) -> u8 {
        match self {
            Self::Parameter { .. } => protocol::exit_code::USAGE,
            Self::Input(e) => e.exit_code(),
            Self::Protocol(e) => e.exit_code(),
        }
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    let cli = Cli::parse();
    match serve(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line on standard error: the orchestrator quotes it (PROTOCOL.md section 1).
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}

fn parameters(cli: &Cli) -> Result<SpringParameters, PeerError> {
    let check = |name, value: f64, ok: bool, allowed| {
        if ok {
            Ok(())
        } else {
            Err(PeerError::Parameter {
                name,
                value,
                allowed,
            })
        }
    };
    let (k, a, tol) = (cli.stiffness, cli.step_fraction, cli.tolerance);
    check(
        "stiffness",
        k,
        k.is_finite() && k > 0.0,
        "must be finite and > 0",
    )?;
    check("step-fraction", a, a > 0.0 && a < 2.0, "must be in (0, 2)")?;
    check(
        "tolerance",
        tol,
        tol.is_finite() && tol > 0.0,
        "must be finite and > 0",
    )?;
    Ok(SpringParameters {
        stiffness: k,
        step_fraction: a,
        tolerance: tol,
        max_iterations: cli.max_iterations,
    })
}

fn serve(cli: &Cli) -> Result<(), PeerError> {
    let Command::Serve(args) = &cli.command;
    let params = parameters(cli)?;
    // 1. Inputs: the protocol's sections of the config and the packing (section 9, step 1).
    let inputs = args.load_peer_inputs()?;
    let rest: Vec<f64> = inputs
        .packing
        .spheres()
        .iter()
        .flat_map(|s| s.centre)
        .collect();
    let mut springs = Springs::new(rest, params);
    // 2.-3. Hello with no bonds, wait for Start, open the data ports, Ready.
    let setup = args.peer_setup(&inputs.config.coupling, &inputs.packing, 0)?;
    let mut dem = DemPeer::connect(setup)?;
    tracing::info!(
        particles = dem.particle_count(),
        two_way = dem.two_way(),
        "connected"
    );
    // 4. One relaxation per coupling step until Stop.
    let (mut steps, mut unconverged) = (0u64, 0u64);
    while let DemEvent::Forces(forces) = dem.next_forces()? {
        // The forces are checked (step, length 3N, finite) before they are handed out.
        springs.set_forces(forces.values());
        // Release the shared-memory sample before the relaxation (section 5).
        drop(forces);
        let relaxation = springs.relax();
        unconverged += u64::from(!relaxation.converged);
        if dem.two_way() {
            dem.send_positions(springs.positions())?;
        }
        let report = DemReportHeader {
            iterations: relaxation.iterations,
            converged: u32::from(relaxation.converged),
            unbalanced_force_ratio: relaxation.unbalanced_force_ratio,
            // No bonds: nothing is utilised, nothing breaks, the weakest bond is +inf.
            max_bond_utilisation: 0.0,
            intact_bonds: 0,
            weakest_bond_strength_n: f64::INFINITY,
            ..DemReportHeader::default()
        };
        dem.send_report(report, &[])?;
        steps += 1;
    }
    tracing::info!(steps, unconverged, "stopped by the orchestrator");
    Ok(())
}
