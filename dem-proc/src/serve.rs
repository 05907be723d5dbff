//! The DEM side of a coupled run: `dem-proc serve`, started by the orchestrator.
//!
//! Bonds the packing ([`BondedAggregate::new`]), announces the bond count in the handshake,
//! then per coupling step: set the capillary forces, relax to equilibrium, send positions back
//! (two-way coupling) and report the bonds broken in the step (PROTOCOL.md section 5).

use dem_proc::{BondedAggregate, BreakMode, RelaxOutcome};
use protocol::cli::ServeArgs;
use protocol::exit_code;
use protocol::messages::{self, BondBreak, DemReportHeader};
use protocol::peer::{DemEvent, DemPeer};
use protocol::ProtocolError;
use std::process::ExitCode;

/// Serves one coupled run.
pub fn run(args: ServeArgs) -> ExitCode {
    let inputs = match args.load() {
        Ok(inputs) => inputs,
        Err(e) => {
            tracing::error!("{e}");
            return ExitCode::from(e.exit_code());
        }
    };
    let mut aggregate = match BondedAggregate::new(&inputs.packing, &inputs.config.dem) {
        Ok(a) => a,
        Err(e) => {
            tracing::error!("cannot bond the packing: {e}");
            return ExitCode::from(exit_code::INPUT);
        }
    };
    tracing::info!(
        particles = aggregate.particle_count(),
        bonds = aggregate.bond_count(),
        time_step_s = aggregate.time_step(),
        "bonded aggregate ready"
    );
    let served = args
        .peer_setup(&inputs, aggregate.bond_count() as u64)
        .and_then(DemPeer::connect)
        .and_then(|mut dem| serve_steps(&mut dem, &mut aggregate));
    match served {
        Ok(steps) => {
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

fn serve_steps(dem: &mut DemPeer, aggregate: &mut BondedAggregate) -> Result<u64, ProtocolError> {
    let mut steps = 0;
    while let DemEvent::Forces(forces) = dem.next_forces()? {
        aggregate
            .set_external_forces(forces.values())
            .map_err(|e| ProtocolError::Unexpected(e.to_string()))?;
        // Release the shared-memory sample before the (long) relaxation.
        drop(forces);
        let outcome = aggregate.relax();
        if dem.two_way() {
            let mut result = Ok(());
            dem.send_positions(|out| result = aggregate.write_positions(out))?;
            result.map_err(|e| ProtocolError::Unexpected(e.to_string()))?;
        }
        dem.send_report(report_header(&outcome), &broken_events(&outcome))?;
        steps += 1;
    }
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
