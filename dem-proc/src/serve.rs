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
//!
//! Checkpoints (PROTOCOL.md section 12, docs/restart.md): on `Checkpoint(k)` the whole
//! aggregate (positions, velocities, bonds with their shear histories, contacts, neighbour
//! list, convergence scale; with the implicit relaxation its solver: the matrix of its factor
//! and the low-rank corrections) and the frame schedule go into `checkpoint_<k>.state` in the
//! work directory; `serve --resume FILE` starts from such a file instead of bonding the
//! packing. The payload starts with [`STATE_MAGIC`] and [`STATE_FORMAT`].

use crate::error::Error;
use dem::{BondedAggregate, RelaxOutcome};
use output::{Counters, DataArray, PolyData};
use protocol::checkpoint::{self, StateHeader};
use protocol::cli::ServeArgs;
use protocol::frames::{frame_file_name, FrameSchedule};
use protocol::messages::{BondBreak, DemReportHeader, ForceHeader, Role, CAPABILITY_CHECKPOINT};
use protocol::peer::{DemEvent, DemPeer};
use std::path::{Path, PathBuf};

/// The stages of `timings.json`. `exchange` includes waiting for the PNM's forces; `relax`
/// includes setting them; `checkpoint` is writing state files.
const STAGES: [&str; 5] = ["bonding", "relax", "exchange", "output", "checkpoint"];

/// The first bytes of dem-proc's payload, before its format version.
const STATE_MAGIC: &[u8; 8] = b"DEMSTATE";

/// Format of dem-proc's payload: 2 added the implicit relaxation's solver, 3 the
/// aggregate's `dem.follow_cascades`, 4 `dem.contact_after_break` (in the aggregate's config
/// and its simulation) (format 1, the payload of the first checkpoints, had no magic and no
/// version).
const STATE_FORMAT: u32 = 4;

/// What a checkpoint of dem-proc holds (bincode, in the payload of a state file, after
/// [`STATE_MAGIC`] and [`STATE_FORMAT`]).
#[derive(serde::Serialize, serde::Deserialize)]
struct DemState {
    aggregate: BondedAggregate,
    frames: FrameSchedule,
}

/// The digests a state file of this run carries: of the `--config` file's bytes and of the
/// packing.
struct RunDigests {
    config: u64,
    packing: u64,
}

/// Serves one coupled run.
pub fn run(args: &ServeArgs) -> Result<(), Error> {
    let mut timings = Counters::new(&STAGES);
    let inputs = run_config::load_serve_inputs(args)?;
    let config_bytes = std::fs::read(&args.config).map_err(|source| Error::Write {
        path: args.config.clone(),
        source,
    })?;
    let digests = RunDigests {
        config: checkpoint::digest(&config_bytes),
        packing: inputs.packing.digest(),
    };
    let resumed = match &args.resume {
        Some(path) => Some(read_state(path, &digests)?),
        None => None,
    };
    let (first_step, mut aggregate, schedule) = match resumed {
        Some((step, state)) => (step, state.aggregate, state.frames),
        None => (
            0,
            timings
                .time("bonding", || {
                    BondedAggregate::new(&inputs.packing, &inputs.config.dem)
                })
                .map_err(Error::Bonding)?,
            FrameSchedule::new(&inputs.config.output),
        ),
    };
    tracing::info!(
        particles = aggregate.particle_count(),
        bonds = aggregate.bond_count(),
        time_step_s = aggregate.time_step(),
        "bonded aggregate ready"
    );
    let mut setup = args.peer_setup(
        &inputs.config.coupling,
        &inputs.packing,
        aggregate.bonds_initiated() as u64,
    )?;
    // Either relaxation's whole state is in the aggregate (the implicit one's factor as the
    // matrix it is made from again, to the bit).
    setup.capabilities = CAPABILITY_CHECKPOINT;
    setup.first_step = first_step;
    let mut peer = DemPeer::connect(setup)?;
    if peer.two_way() && first_step == 0 {
        // The positions feed back into the pores: unbonded particles in contact move (a
        // resumed aggregate has this in its state).
        aggregate.release_touching();
    }
    let mut frames = BondFrames {
        schedule,
        dir: args.work_dir.clone(),
    };
    let mut steps = 0u64;
    loop {
        let forces = match timings.time("exchange", || peer.next_forces())? {
            DemEvent::Forces(forces) => forces,
            DemEvent::Checkpoint(k) => {
                let state = DemState {
                    aggregate,
                    frames: frames.schedule,
                };
                let path = args.work_dir.join(checkpoint::peer_file_name(k));
                timings.time("checkpoint", || write_state(&path, k, &digests, &state))?;
                (aggregate, frames.schedule) = (state.aggregate, state.frames);
                peer.checkpoint_written()?;
                continue;
            }
            DemEvent::Stop => break,
        };
        // The first load of a fresh run is ramped from zero (`[dem] first_load_increments`).
        let increments = if first_step == 0 && steps == 0 {
            inputs.config.dem.first_load_increments
        } else {
            1
        };
        let (step, outcome) =
            timings.time("relax", || relax_under(&mut aggregate, forces, increments))?;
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
    if let Some((work, entries)) = aggregate.implicit_work() {
        // Counted since the run began (a resumed run's counters come from its checkpoint).
        tracing::info!(
            evaluations = r.iterations,
            explicit_fallbacks = r.explicit_fallbacks,
            analyses = work.analyses,
            factorizations = work.factorizations,
            solves = work.solves,
            term_solves = work.term_solves,
            factor_entries = entries,
            "implicit relaxation work"
        );
    }
    Ok(())
}

/// Writes the state after `step` completed coupling steps ([`checkpoint::write`]: synced and
/// renamed into place).
fn write_state(path: &Path, step: u64, d: &RunDigests, state: &DemState) -> Result<(), Error> {
    let err = |source| Error::Checkpoint {
        path: path.to_path_buf(),
        source,
    };
    let mut payload = STATE_MAGIC.to_vec();
    payload.extend_from_slice(&STATE_FORMAT.to_le_bytes());
    payload.extend(checkpoint::encode_payload(state).map_err(err)?);
    let header = StateHeader::new(Role::Dem as u32, step, d.config, d.packing);
    checkpoint::write(path, &header, &payload).map_err(err)
}

/// The state in `path`, checked against this run; with the number of steps it completed.
fn read_state(path: &Path, d: &RunDigests) -> Result<(u64, DemState), Error> {
    let err = |source| Error::Checkpoint {
        path: path.to_path_buf(),
        source,
    };
    let (header, payload) = checkpoint::read(path).map_err(err)?;
    header
        .check(Role::Dem as u32, header.coupling_step, d.config, d.packing)
        .and_then(|()| header.check_build())
        .map_err(err)?;
    let state = decode_state(&payload).map_err(|e| match e {
        StateError::Format(found) => Error::StateFormat {
            path: path.to_path_buf(),
            found,
            supported: STATE_FORMAT,
        },
        StateError::Payload(source) => err(source),
    })?;
    tracing::info!(
        steps = header.coupling_step,
        file = %path.display(),
        "resumed from a checkpoint"
    );
    Ok((header.coupling_step, state))
}

/// Why a payload is not a [`DemState`].
#[derive(Debug)]
enum StateError {
    /// Another format: the version found (`None`: no [`STATE_MAGIC`], format 1).
    Format(Option<u32>),
    /// Of this format but not decodable.
    Payload(checkpoint::CheckpointError),
}

/// The state in a payload of [`write_state`]: magic, format, bincode.
fn decode_state(payload: &[u8]) -> Result<DemState, StateError> {
    let Some(rest) = payload.strip_prefix(STATE_MAGIC.as_slice()) else {
        return Err(StateError::Format(None));
    };
    let Some((version, body)) = rest.split_first_chunk::<4>() else {
        return Err(StateError::Format(None));
    };
    let version = u32::from_le_bytes(*version);
    if version != STATE_FORMAT {
        return Err(StateError::Format(Some(version)));
    }
    checkpoint::decode_payload(body).map_err(StateError::Payload)
}

/// Relaxes under the forces of one coupling step, applied in `increments` from zero (1: set
/// as they are); returns the step's header and the outcome. The shared-memory sample is
/// released before the (long) relaxation.
fn relax_under(
    aggregate: &mut BondedAggregate,
    forces: protocol::peer::Vectors<ForceHeader>,
    increments: u32,
) -> Result<(ForceHeader, RelaxOutcome), Error> {
    let header = *forces.header();
    let values = forces.values().to_vec();
    drop(forces);
    let outcome = aggregate
        .relax_ramped(&values, increments)
        .map_err(|source| Error::Exchange {
            step: header.coupling_step,
            source,
        })?;
    Ok((header, outcome))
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_payload_of_another_format_is_refused_by_its_version() {
        // Format 1 (the first checkpoints): bincode of the state without magic or version.
        assert!(matches!(
            decode_state(&[7, 0, 3, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0]),
            Err(StateError::Format(None))
        ));
        let mut later = STATE_MAGIC.to_vec();
        later.extend_from_slice(&(STATE_FORMAT + 1).to_le_bytes());
        assert!(matches!(
            decode_state(&later),
            Err(StateError::Format(Some(v))) if v == STATE_FORMAT + 1
        ));
        // Of this format but cut: a payload error, not a format error.
        let mut cut = STATE_MAGIC.to_vec();
        cut.extend_from_slice(&STATE_FORMAT.to_le_bytes());
        cut.push(1);
        assert!(matches!(decode_state(&cut), Err(StateError::Payload(_))));
    }
}
