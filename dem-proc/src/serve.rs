//! The DEM side of a coupled run: `dem-proc serve`, started by the orchestrator.
//!
//! Stages: load the config and the packing, bond the packing ([`BondedAggregate::new`]),
//! connect (the bond count goes into the handshake), then per coupling step: set the capillary
//! forces, relax to equilibrium, write the frame if due, send the positions back (two-way
//! coupling) and report the bonds broken in the step (PROTOCOL.md section 5). At the frame
//! steps of `[output]` ([`FrameSchedule`]) it writes `vtk/bonds_<step>.vtp` into its work
//! directory: every bond made, as a line between the current particle centres, with its state.
//! Time per stage goes to `timings.json` in the work directory (the orchestrator copies it
//! into `run.json`).

use crate::error::Error;
use dem::{BondedAggregate, RelaxOutcome};
use output::{Counters, DataArray, PolyData};
use protocol::cli::ServeArgs;
use protocol::frames::{frame_file_name, FrameSchedule};
use protocol::messages::{BondBreak, DemReportHeader, ForceHeader};
use protocol::peer::{DemEvent, DemPeer};
use std::path::PathBuf;

/// The stages of `timings.json`. `exchange` includes waiting for the PNM's forces; `relax`
/// includes setting them.
const STAGES: [&str; 4] = ["bonding", "relax", "exchange", "output"];

/// Serves one coupled run.
pub fn run(args: &ServeArgs) -> Result<(), Error> {
    let mut timings = Counters::new(&STAGES);
    let inputs = run_config::load_serve_inputs(args)?;
    let mut aggregate = timings
        .time("bonding", || {
            BondedAggregate::new(&inputs.packing, &inputs.config.dem)
        })
        .map_err(Error::Bonding)?;
    tracing::info!(
        particles = aggregate.particle_count(),
        bonds = aggregate.bond_count(),
        time_step_s = aggregate.time_step(),
        "bonded aggregate ready"
    );
    let setup = args.peer_setup(
        &inputs.config.coupling,
        &inputs.packing,
        aggregate.bond_count() as u64,
    )?;
    let mut peer = DemPeer::connect(setup)?;
    if peer.two_way() {
        // The positions feed back into the pores: unbonded particles in contact move.
        aggregate.release_touching();
    }
    let mut frames = BondFrames {
        schedule: FrameSchedule::new(&inputs.config.output),
        dir: args.work_dir.clone(),
    };
    let mut steps = 0u64;
    loop {
        let DemEvent::Forces(forces) = timings.time("exchange", || peer.next_forces())? else {
            break;
        };
        let step = timings.time("relax", || set_forces(&mut aggregate, forces))?;
        let outcome = timings.time("relax", || aggregate.relax());
        timings.time("output", || frames.write_if_due(&step, &aggregate));
        timings.time("exchange", || send_results(&mut peer, &aggregate, &outcome))?;
        steps += 1;
    }
    let path = args.work_dir.join("timings.json");
    timings
        .write_json(&path)
        .map_err(|source| Error::Write { path, source })?;
    let r = aggregate.relaxations();
    let damage = aggregate.damage();
    tracing::info!(
        steps,
        unconverged_steps = r.unconverged,
        converged_by_absolute_criterion = r.converged_absolute,
        held_particles = r.held_particles,
        held_loaded_particles = r.held_loaded,
        held_max_force_n = r.held_max_force,
        broken_tension = damage.broken_tension,
        broken_shear = damage.broken_shear,
        max_bond_utilisation = damage.max_bond_utilisation,
        "run finished (held particles: no intact bond, capillary force not applied)"
    );
    Ok(())
}

/// Sets the forces of one coupling step and releases their shared-memory sample before the
/// (long) relaxation; returns the step's header.
fn set_forces(
    aggregate: &mut BondedAggregate,
    forces: protocol::peer::Vectors<ForceHeader>,
) -> Result<ForceHeader, Error> {
    let header = *forces.header();
    aggregate
        .set_external_forces(forces.values())
        .map_err(|source| Error::Exchange {
            step: header.coupling_step,
            source,
        })?;
    Ok(header)
}

/// Sends the positions (two-way coupling) and the step report with the bonds broken in it.
fn send_results(
    peer: &mut DemPeer,
    aggregate: &BondedAggregate,
    outcome: &RelaxOutcome,
) -> Result<(), Error> {
    if peer.two_way() {
        // One copy into the [x0, y0, z0, x1, ...] layout of the protocol (3N values, cheap
        // against the relaxation).
        let flat: Vec<f64> = aggregate
            .positions()
            .iter()
            .flat_map(|p| p.iter().copied())
            .collect();
        peer.send_positions(&flat)?;
    }
    let header = DemReportHeader {
        coupling_step: 0, // DemPeer::send_report sets it
        iterations: outcome.iterations,
        converged: u32::from(outcome.converged),
        reserved: 0,
        unbalanced_force_ratio: outcome.unbalanced_force_ratio,
        max_bond_utilisation: outcome.max_bond_utilisation,
        intact_bonds: outcome.intact_bonds as u64,
        // PROTOCOL.md: +inf when no bond was made.
        weakest_bond_strength_n: aggregate.min_tensile_strength().unwrap_or(f64::INFINITY),
    };
    let broken: Vec<BondBreak> = outcome
        .broken
        .iter()
        .map(|b| {
            let [i, j] = b.particles;
            BondBreak::new(
                u64::from(b.bond.0),
                [u64::from(i), u64::from(j)],
                b.failure.mode,
                b.position.into(),
            )
        })
        .collect();
    peer.send_report(header, &broken)?;
    Ok(())
}

/// The VTK frames of the bonds.
struct BondFrames {
    schedule: FrameSchedule,
    dir: PathBuf,
}

impl BondFrames {
    /// Writes the frame of `step` if the schedule says so: every bond made as a line, with
    /// `broken` = 0 intact, 1 broken in tension, 2 broken in shear (the wire values of
    /// [`protocol::messages::BreakMode`]) and `intact` = 1 or 0. A frame that cannot be
    /// written is logged and skipped: output trouble must not end the run.
    fn write_if_due(&mut self, step: &ForceHeader, aggregate: &BondedAggregate) {
        if !self.schedule.is_frame(step.saturation) {
            return;
        }
        let bonds = aggregate.bonds();
        let mut frame = PolyData::new(aggregate.positions().iter().map(|&x| x.into()).collect());
        frame.lines = bonds.iter().map(|b| b.particles.map(u64::from)).collect();
        let broken = bonds
            .iter()
            .map(|b| b.broken.map_or(0.0, |mode| f64::from(mode as u32)))
            .collect();
        let intact = bonds
            .iter()
            .map(|b| f64::from(b.broken.is_none()))
            .collect();
        frame.cell_data = vec![
            DataArray::scalars("broken", broken),
            DataArray::scalars("intact", intact),
        ];
        let path = self.dir.join(frame_file_name("bonds", step.coupling_step));
        if let Err(e) = frame.write(&path) {
            tracing::warn!("cannot write {}: {e}", path.display());
        }
    }
}
