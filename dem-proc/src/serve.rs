//! The DEM side of a coupled run: `dem-proc serve`, started by the orchestrator.
//!
//! Bonds the packing ([`BondedAggregate::new`]), announces the bond count in the handshake,
//! then per coupling step: set the capillary forces, relax to equilibrium, send positions back
//! (two-way coupling) and report the bonds broken in the step (PROTOCOL.md section 5).
//! At the frame steps of `[output]` ([`FrameSchedule`]) it writes `vtk/bonds_<step>.vtp` into
//! its work directory: every bond made, as a line between the current particle centres, with
//! its state.

use dem::{BondedAggregate, BreakMode, RelaxOutcome};
use protocol::cli::ServeArgs;
use protocol::exit_code;
use protocol::frames::{frame_file_name, FrameSchedule};
use protocol::messages::{self, BondBreak, DemReportHeader};
use protocol::peer::{DemEvent, DemPeer};
use protocol::ProtocolError;
use results::{DataArray, PolyData};
use std::process::ExitCode;
use std::time::Instant;

/// Serves one coupled run.
pub fn run(args: ServeArgs) -> ExitCode {
    let inputs = match run_config::load_serve_inputs(&args) {
        Ok(inputs) => inputs,
        Err(e) => {
            tracing::error!("{e}");
            return ExitCode::from(e.exit_code());
        }
    };
    let mut timings = Timings::default();
    let t = Instant::now();
    let mut aggregate = match BondedAggregate::new(&inputs.packing, &inputs.config.dem) {
        Ok(a) => a,
        Err(e) => {
            tracing::error!("cannot bond the packing: {e}");
            return ExitCode::from(exit_code::INPUT);
        }
    };
    timings.bonding = t.elapsed().as_secs_f64();
    tracing::info!(
        particles = aggregate.particle_count(),
        bonds = aggregate.bond_count(),
        time_step_s = aggregate.time_step(),
        "bonded aggregate ready"
    );
    let served = args
        .peer_setup(
            &inputs.config.coupling,
            &inputs.packing,
            aggregate.bond_count() as u64,
        )
        .and_then(DemPeer::connect)
        .and_then(|mut dem| {
            let frames = BondFrames::new(&args, &inputs.config.output, &aggregate);
            serve_steps(&mut dem, &mut aggregate, frames, &mut timings)
        });
    match served {
        Ok(steps) => {
            let path = args.work_dir.join("timings.json");
            let text = serde_json::to_string_pretty(&timings).unwrap_or_default();
            if let Err(e) = std::fs::write(&path, text) {
                tracing::error!("cannot write {}: {e}", path.display());
                return ExitCode::from(exit_code::FAILURE);
            }
            let damage = aggregate.damage();
            tracing::info!(
                steps,
                broken_tension = damage.broken_tension,
                broken_shear = damage.broken_shear,
                max_bond_utilisation = damage.max_bond_utilisation,
                "run finished"
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// Bond states for the VTK frames: 0 intact, 1 broken in tension, 2 broken in shear.
struct BondFrames {
    schedule: FrameSchedule,
    dir: std::path::PathBuf,
    state: Vec<f64>,
}

impl BondFrames {
    fn new(
        args: &ServeArgs,
        cfg: &protocol::config::OutputConfig,
        aggregate: &BondedAggregate,
    ) -> Self {
        Self {
            schedule: FrameSchedule::new(cfg),
            dir: args.work_dir.clone(),
            state: vec![0.0; aggregate.bonded_pairs().len()],
        }
    }

    fn record(&mut self, outcome: &RelaxOutcome) {
        for b in &outcome.broken {
            if let Some(s) = self.state.get_mut(b.bond) {
                *s = match b.mode {
                    BreakMode::Tension => 1.0,
                    BreakMode::Shear => 2.0,
                };
            }
        }
    }

    /// Writes the frame of `step` if the schedule says so. A frame that cannot be written is
    /// logged and skipped: output trouble must not end the run.
    fn write_if_due(&mut self, step: u64, saturation: f64, aggregate: &BondedAggregate) {
        if !self.schedule.is_frame(saturation) {
            return;
        }
        let mut frame = PolyData::new(aggregate.positions().to_vec());
        frame.lines = aggregate
            .bonded_pairs()
            .iter()
            .map(|&[i, j]| [i as u64, j as u64])
            .collect();
        frame.cell_data = vec![
            DataArray::scalars("broken", self.state.clone()),
            DataArray::scalars(
                "intact",
                self.state.iter().map(|&s| f64::from(s == 0.0)).collect(),
            ),
        ];
        let path = self.dir.join(frame_file_name("bonds", step));
        if let Err(e) = frame.write(&path) {
            tracing::warn!("cannot write {}: {e}", path.display());
        }
    }
}

/// What the relaxations did over the run, logged at the end.
#[derive(Default)]
struct RelaxTally {
    unconverged: u64,
    converged_absolute: u64,
    held_particles: usize,
    held_loaded: usize,
    held_max_force: f64,
}

impl RelaxTally {
    fn add(&mut self, o: &RelaxOutcome) {
        self.unconverged += u64::from(!o.converged);
        self.converged_absolute += u64::from(o.converged_absolute);
        self.held_particles = self.held_particles.max(o.held_particles);
        self.held_loaded = self.held_loaded.max(o.held_loaded);
        self.held_max_force = self.held_max_force.max(o.held_max_force);
    }
}

/// Wall-clock seconds per stage, written to `timings.json` in the work directory (the
/// orchestrator copies it into `run.json`). `exchange` includes waiting for the PNM's forces.
#[derive(Default, serde::Serialize)]
struct Timings {
    bonding: f64,
    relax: f64,
    exchange: f64,
    output: f64,
}

fn serve_steps(
    dem: &mut DemPeer,
    aggregate: &mut BondedAggregate,
    mut frames: BondFrames,
    timings: &mut Timings,
) -> Result<u64, ProtocolError> {
    let mut steps = 0;
    let mut tally = RelaxTally::default();
    loop {
        let t = Instant::now();
        let DemEvent::Forces(forces) = dem.next_forces()? else {
            timings.exchange += t.elapsed().as_secs_f64();
            break;
        };
        timings.exchange += t.elapsed().as_secs_f64();
        let t = Instant::now();
        aggregate
            .set_external_forces(forces.values())
            .map_err(|e| ProtocolError::refused("forces", forces.header().coupling_step, e))?;
        let (step, saturation) = (forces.header().coupling_step, forces.header().saturation);
        // Release the shared-memory sample before the (long) relaxation.
        drop(forces);
        let outcome = aggregate.relax();
        timings.relax += t.elapsed().as_secs_f64();
        tally.add(&outcome);
        let t = Instant::now();
        frames.record(&outcome);
        frames.write_if_due(step, saturation, aggregate);
        timings.output += t.elapsed().as_secs_f64();
        let t = Instant::now();
        if dem.two_way() {
            dem.send_positions(aggregate.positions().as_flattened())?;
        }
        let header = DemReportHeader {
            weakest_bond_strength_n: aggregate.min_tensile_strength(),
            ..report_header(&outcome)
        };
        dem.send_report(header, &broken_events(&outcome))?;
        timings.exchange += t.elapsed().as_secs_f64();
        steps += 1;
    }
    tracing::info!(
        steps,
        unconverged_steps = tally.unconverged,
        converged_by_absolute_criterion = tally.converged_absolute,
        held_particles = tally.held_particles,
        held_loaded_particles = tally.held_loaded,
        held_max_force_n = tally.held_max_force,
        "relaxations (held particles: no intact bond, capillary force not applied)"
    );
    Ok(steps)
}

fn report_header(outcome: &RelaxOutcome) -> DemReportHeader {
    DemReportHeader {
        coupling_step: 0, // set by DemPeer::send_report
        iterations: outcome.iterations,
        converged: u32::from(outcome.converged),
        reserved: 0,
        unbalanced_force_ratio: outcome.unbalanced_force_ratio,
        max_bond_utilisation: outcome.max_bond_utilisation,
        intact_bonds: outcome.intact_bonds as u64,
        weakest_bond_strength_n: f64::INFINITY,
    }
}

fn broken_events(outcome: &RelaxOutcome) -> Vec<BondBreak> {
    outcome
        .broken
        .iter()
        .map(|b| {
            let mode = match b.mode {
                BreakMode::Tension => messages::BreakMode::Tension,
                BreakMode::Shear => messages::BreakMode::Shear,
            };
            BondBreak::new(
                b.bond as u64,
                [b.particles[0] as u64, b.particles[1] as u64],
                mode,
                b.position,
            )
        })
        .collect()
}
