//! Test double of `dem-proc serve`: verified forces, deterministic positions and bond reports.
//!
//! With `--echo-packing` it is the DEM of a prescribed displacement field for the real
//! `pnm-proc` in two-way mode: it sends the packing's centres, each `--move`d particle shifted
//! by its vector (reached linearly over `--move-ramp-steps` coupling steps from
//! `--move-from-step` on), and does not check the forces (they are physical, not the test
//! payload). Without `--move` that is a DEM whose particles never move.
//!
//! With `--checkpoints` it announces the checkpoint capability: its state is its coupling step
//! (everything it sends is a function of the step), written as a state file without payload,
//! and `serve --resume FILE` starts from the file's step.

use clap::Parser;
use integration_tests::*;
use protocol::checkpoint::{self, StateHeader};
use protocol::messages::{BondBreak, BreakMode, DemReportHeader, Role, CAPABILITY_CHECKPOINT};
use protocol::peer::{DemEvent, DemPeer};
use protocol::ProtocolError;
use std::process::ExitCode;
use std::str::FromStr;

/// Every this many steps the double reports one broken bond, to exercise bonds.csv.
const BREAK_EVERY: u64 = 1000;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    faults: FaultFlags,
    /// Send the packing's centres (moved by `--move`) and leave the forces unchecked.
    #[arg(long)]
    echo_packing: bool,
    /// With `--echo-packing`: `I:DX,DY,DZ` moves particle I by (DX, DY, DZ) m. Repeatable.
    #[arg(long = "move")]
    moves: Vec<Move>,
    /// The first coupling step whose positions carry a part of the moves.
    #[arg(long, default_value_t = 0)]
    move_from_step: u64,
    /// Coupling steps over which the moves grow linearly to their full vectors (1: at once).
    #[arg(long, default_value_t = 1)]
    move_ramp_steps: u64,
    /// Announce the checkpoint capability (write state files, accept `serve --resume`).
    #[arg(long)]
    checkpoints: bool,
    #[command(subcommand)]
    serve: Serve,
}

/// One prescribed particle displacement, `I:DX,DY,DZ` (m).
#[derive(Clone, Copy, Debug)]
struct Move {
    particle: usize,
    by: [f64; 3],
}

impl FromStr for Move {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("--move {s:?}: expected I:DX,DY,DZ (particle id, metres)");
        let (i, v) = s.split_once(':').ok_or_else(bad)?;
        let particle = i.trim().parse().map_err(|_| bad())?;
        let parts: Vec<f64> = v
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| bad())?;
        let by: [f64; 3] = parts.try_into().map_err(|_| bad())?;
        if by.iter().any(|x| !x.is_finite()) {
            return Err(bad());
        }
        Ok(Self { particle, by })
    }
}

impl Cli {
    /// The positions sent after coupling step `step`: the packing's centres with the moves.
    fn prescribed(&self, centres: &[[f64; 3]], step: u64, out: &mut Vec<f64>) {
        let ramp = self.move_ramp_steps.max(1);
        let part = if step < self.move_from_step {
            0.0
        } else {
            ((step - self.move_from_step + 1).min(ramp)) as f64 / ramp as f64
        };
        out.clear();
        out.extend(centres.iter().flatten());
        for m in &self.moves {
            for (k, d) in m.by.iter().enumerate() {
                if let Some(x) = out.get_mut(3 * m.particle + k) {
                    *x += part * d;
                }
            }
        }
    }
}

fn main() -> ExitCode {
    output::logging::init();
    exit_with(run(&Cli::parse()))
}

fn run(cli: &Cli) -> Result<(), DoubleError> {
    let Serve::Serve(args) = &cli.serve;
    // The double announces one bond per particle.
    let mut setup = match cli.faults.start(args, Role::Dem, |n| n)? {
        Start::Connect(setup) => setup,
        Start::Refused => return Ok(()),
    };
    // The digests a state file of this run carries (config bytes, packing).
    let digests = if cli.checkpoints {
        let config =
            std::fs::read(&args.config).map_err(checkpoint::CheckpointError::io(&args.config))?;
        let packing = args.load_peer_inputs()?.packing.digest();
        setup.capabilities = CAPABILITY_CHECKPOINT;
        Some((checkpoint::digest(&config), packing))
    } else {
        None
    };
    if let (Some(path), Some((config, packing))) = (&args.resume, digests) {
        let (header, _) = checkpoint::read(path)?;
        header.check(Role::Dem as u32, header.coupling_step, config, packing)?;
        header.check_build()?;
        setup.first_step = header.coupling_step;
    }
    let n = setup.particle_count.max(1);
    let centres: Vec<[f64; 3]> = if cli.echo_packing {
        args.load_peer_inputs()?
            .packing
            .spheres()
            .iter()
            .map(|s| s.centre)
            .collect()
    } else {
        Vec::new()
    };
    let mut dem = DemPeer::connect(setup)?;
    let (mut checked, mut steps) = (0u64, 0u64);
    let mut positions = Vec::new();
    loop {
        let forces = match dem.next_forces()? {
            DemEvent::Forces(forces) => forces,
            DemEvent::Checkpoint(k) => {
                let Some((config, packing)) = digests else {
                    return Err(ProtocolError::OutOfTurn("a checkpoint was not announced").into());
                };
                let header = StateHeader::new(Role::Dem as u32, k, config, packing);
                checkpoint::write(
                    &args.work_dir.join(checkpoint::peer_file_name(k)),
                    &header,
                    &[],
                )?;
                dem.checkpoint_written()?;
                continue;
            }
            DemEvent::Stop => break,
        };
        let step = forces.header().coupling_step;
        cli.faults.act_at(step, &args.work_dir);
        if !cli.echo_packing {
            if let Some(i) = first_mismatch(Payload::Forces, step, forces.values()) {
                let reason = format!("value {i} differs from what pnm-proc wrote");
                return Err(ProtocolError::refused("forces", step, reason).into());
            }
            checked += forces.values().len() as u64;
        }
        drop(forces);
        if dem.two_way() && cli.echo_packing {
            cli.prescribed(&centres, step, &mut positions);
            dem.send_positions(&positions)?;
        } else if dem.two_way() {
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
