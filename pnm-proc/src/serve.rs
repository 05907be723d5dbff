//! The PNM side of a coupled run: `pnm-proc serve`, started by the orchestrator (PROTOCOL.md).
//!
//! Stages, in order:
//! 1. load the config and the packing (and the boundary-layer packing, if configured);
//! 2. build the pore network of the packing (`[network]`);
//! 3. set up the PNM side (`pnm::coupling::PnmSide`, `[drying]`): every main pore full;
//! 4. connect as PNM;
//! 5. per `Step(k)`: in two-way mode hand the DEM positions of step k - 1 to the PNM side (the
//!    network follows them and the liquid is carried over, model.md section 9); for
//!    k > 0 drain one pore, or with `[coupling] saturation_interval` > 0 as many as it takes to
//!    lower the saturation by that much; compute the capillary forces into the loaned forces
//!    buffer; send the report (drying step, time, saturation, evaporation rate, force
//!    statistics, `finished = 1` once dry).
//!
//! Written into the work directory as the run goes: `drying.csv` (one flushed row per drying
//! step, as `pnm-proc dry`), at the frame steps of `[output]` `vtk/particles_<k>.vtp` (centres,
//! radius, capillary force) and `vtk/pores_<k>.vtp` (power centres, saturation, pressure,
//! cluster); at the end `profiles.csv`, the drying plots, `timings.json` (seconds per stage;
//! `exchange` includes waiting for the next command, i.e. the DEM's relaxation; `network_update`
//! is the two-way geometry update and liquid transfer) and, two-way, `network_updates.json`
//! (`pnm::coupling::UpdateTotals`: updates, flips, rebuilds, the liquid ledger) and
//! `network_final.bin` (the network the run ends with, in the format of `pnm-proc network`).
//!
//! Checkpoints (PROTOCOL.md section 12, docs/restart.md; exact drying, one-way or two-way): on
//! `Checkpoint(k)` the PNM side's state (liquid, clusters and their books, time, masses,
//! profiles; two-way also the followed network, its updater and the dryer's start state of the
//! last network update), the rows of `drying.csv` and the frame schedule go into
//! `checkpoint_<k>.state` in the work directory. In two-way coupling the DEM positions of step
//! k - 1 are taken (and the network updated) before the state is written, so that the state
//! holds everything step k needs. `serve --resume FILE` drains a new side again to the saved
//! drying step (two-way: from the last network update), checks it against the file bit for
//! bit, writes `drying.csv` again up to there, and goes on from step k.
//!
//! Errors are logged by `main` and mapped to `protocol::exit_code` by `Error::exit_code`.

use crate::cli::drying_output::{plot_all, write_profiles_csv, DryingRow, DryingTable};
use crate::cli::inputs::boundary_layer_packing;
use crate::error::Error;
use output::{Counters, DataArray, PolyData};
use pnm::coupling::{PnmSide, PnmSideState};
use pnm::drying::negative_void_pores;
use pnm::forces::{CapillaryForces, ForceOptions};
use pnm::network::build::build_timed;
use protocol::checkpoint::{self, StateHeader};
use protocol::cli::ServeArgs;
use protocol::frames::{frame_file_name, FrameSchedule};
use protocol::messages::{Role, CAPABILITY_CHECKPOINT};
use protocol::peer::{PnmCommand, PnmPeer};
use std::path::Path;

/// The stages of `timings.json`, in its order (`checkpoint`: writing state files, and on a
/// resumed run draining again to the checkpoint).
const STAGES: [&str; 8] = [
    "network",
    "dryer_setup",
    "drying",
    "forces",
    "exchange",
    "network_update",
    "output",
    "checkpoint",
];

/// What a checkpoint of pnm-proc holds (bincode, in the payload of a state file).
#[derive(serde::Serialize, serde::Deserialize)]
struct PnmState {
    side: PnmSideState,
    /// The rows of `drying.csv` after row 0 (a two-way run cannot derive the rows before its
    /// last network update again).
    rows: Vec<SavedRow>,
    frames: FrameSchedule,
}

/// A row of `drying.csv` in a checkpoint (the table's own serialisation is its CSV text).
#[derive(serde::Serialize, serde::Deserialize)]
struct SavedRow {
    step: usize,
    time_s: f64,
    saturation: f64,
    evaporation_rate_kg_s: f64,
    clusters: usize,
    mlc_ratio: f64,
    invaded_pore: Option<u32>,
    liquid_adjustment_kg: f64,
    topology_changes: u64,
}

impl From<&DryingRow> for SavedRow {
    fn from(r: &DryingRow) -> Self {
        Self {
            step: r.step,
            time_s: r.time_s,
            saturation: r.saturation,
            evaporation_rate_kg_s: r.evaporation_rate_kg_s,
            clusters: r.clusters,
            mlc_ratio: r.mlc_ratio,
            invaded_pore: r.invaded_pore,
            liquid_adjustment_kg: r.liquid_adjustment_kg,
            topology_changes: r.topology_changes,
        }
    }
}

impl From<&SavedRow> for DryingRow {
    fn from(r: &SavedRow) -> Self {
        Self {
            step: r.step,
            time_s: r.time_s,
            saturation: r.saturation,
            evaporation_rate_kg_s: r.evaporation_rate_kg_s,
            clusters: r.clusters,
            mlc_ratio: r.mlc_ratio,
            invaded_pore: r.invaded_pore,
            liquid_adjustment_kg: r.liquid_adjustment_kg,
            topology_changes: r.topology_changes,
        }
    }
}

/// The digests a state file of this run carries: of the `--config` file's bytes and of the
/// packing.
struct RunDigests {
    config: u64,
    packing: u64,
}

/// Serves one coupled run.
pub fn run(args: &ServeArgs) -> Result<(), Error> {
    let mut counters = Counters::new(&STAGES);
    // 1. Inputs.
    let inputs = run_config::load_serve_inputs(args)?;
    let cfg = &inputs.config;
    let bl_source = boundary_layer_packing(Some(&args.config), &cfg.network)?;

    // 2. Pore network.
    let (net, build) = counters
        .time("network", || {
            build_timed(&inputs.packing, &cfg.network, bl_source.as_ref())
        })
        .map_err(Error::Network)?;
    if net.main_sphere_count as usize != inputs.packing.len() {
        return Err(Error::SphereCount {
            network: net.main_sphere_count,
            packing: inputs.packing.len(),
        });
    }
    if !net.hidden_spheres.is_empty() {
        tracing::warn!(
            hidden = net.hidden_spheres.len(),
            "spheres without a power cell get no capillary force"
        );
    }
    tracing::info!(
        pores = net.pores.len(),
        main_pores = net.main_pore_count(),
        throats = net.throats.len(),
        negative_void_pores_set_to_zero = negative_void_pores(&net),
        build_s = build.total,
        "pore network built"
    );

    // 3. The PNM side, and the drying results it streams (from a checkpoint: drained again to
    //    it, and drying.csv written again up to it).
    let config_bytes = std::fs::read(&args.config).map_err(Error::write(args.config.clone()))?;
    let digests = RunDigests {
        config: checkpoint::digest(&config_bytes),
        packing: inputs.packing.digest(),
    };
    let drying_csv = args.work_dir.join("drying.csv");
    let mut side = counters.time("dryer_setup", || {
        PnmSide::new(net, &cfg.drying, ForceOptions::default())
    })?;
    // Row 0 is the initial state, on a resumed run too.
    let mut table = DryingTable::create(&drying_csv, side.dryer())?;
    // Two-way (the handshake checks that the orchestrator runs the config's mode).
    let two_way_config = cfg.coupling.mode == protocol::config::CouplingMode::TwoWay;
    if two_way_config {
        counters.time("dryer_setup", || side.follow_positions(&cfg.network))?;
        tracing::info!(
            displacement_threshold_m = cfg.network.displacement_threshold_m,
            "two-way coupling: the pore network follows the DEM positions"
        );
    }
    let (first_step, mut frames) = match &args.resume {
        None => (0, FrameSchedule::new(&cfg.output)),
        Some(path) => {
            let (step, state) = read_state(path, &digests)?;
            let records = counters.time("checkpoint", || side.resume_to(&state.side))?;
            for r in &state.rows {
                table.push_row(r.into())?;
            }
            tracing::info!(
                coupling_steps = step,
                drying_steps = state.side.drying_steps(),
                drained_again = records.len(),
                "resumed from a checkpoint (drained again to it, state identical)"
            );
            (step, state.frames)
        }
    };
    let interval = cfg.coupling.saturation_interval;

    // 4. Connect.
    let mut setup = args
        .peer_setup(&cfg.coupling, &inputs.packing, 0)?
        .with_first_step_timeouts(cfg.dem.first_load_increments);
    if PnmSide::can_checkpoint(&cfg.drying) {
        setup.capabilities = CAPABILITY_CHECKPOINT;
    }
    setup.first_step = first_step;
    let mut pnm = PnmPeer::connect(setup)?;
    let two_way = pnm.two_way();
    tracing::info!(two_way, "connected as PNM");
    // Two-way: the coupling step whose positions (those of the step before) the network has
    // taken already, at a checkpoint or, resumed, in the checkpoint's state.
    let mut positions_taken = (two_way && first_step > 0).then_some(first_step);

    // 5. Steps.
    let mut coupling_steps = 0u64;
    loop {
        let k = match counters.time("exchange", || pnm.next_command())? {
            PnmCommand::Stop => break,
            PnmCommand::Step(k) => k,
            PnmCommand::Checkpoint(k) => {
                if two_way && k > 0 && positions_taken != Some(k) {
                    let received = counters.time("exchange", || pnm.receive_positions())?;
                    counters.time("network_update", || side.set_positions(received.values()))?;
                    positions_taken = Some(k);
                }
                let path = args.work_dir.join(checkpoint::peer_file_name(k));
                counters.time("checkpoint", || {
                    write_state(&path, k, &digests, &side, &table, &frames)
                })?;
                pnm.checkpoint_written()?;
                continue;
            }
        };
        if two_way && k > 0 && positions_taken != Some(k) {
            let received = counters.time("exchange", || pnm.receive_positions())?;
            counters.time("network_update", || side.set_positions(received.values()))?;
        }
        if k > 0 {
            counters.time("drying", || -> Result<(), Error> {
                for r in &side.drain(interval)? {
                    if two_way {
                        let adjustment = side.dryer().liquid_adjustment_mass();
                        table.push_two_way(r, adjustment, side.take_topology_changes())?;
                    } else {
                        table.push(r)?;
                    }
                }
                Ok(())
            })?;
        }
        let forces = counters.time("forces", || side.forces())?;
        let report = side.report(k, &forces);
        counters.time("exchange", || -> Result<(), Error> {
            // 3 x particle count = 3 x main spheres (checked above); the peer checks it again.
            pnm.send_forces(
                report.drying_step,
                report.time_s,
                report.saturation,
                &forces.forces.main,
            )?;
            pnm.send_report(report)?;
            Ok(())
        })?;
        coupling_steps = k + 1;
        if frames.is_frame(report.saturation) {
            counters.time("output", || {
                write_frames(&args.work_dir, k, &side, &forces.forces)
            });
        }
        if report.finished == 1 {
            tracing::info!(
                coupling_step = k,
                drying_step = report.drying_step,
                time_h = report.time_s / 3600.0,
                "network dry"
            );
        }
    }

    counters.time("output", || -> Result<(), Error> {
        let dryer = side.dryer();
        write_profiles_csv(
            &args.work_dir.join("profiles.csv"),
            side.profiles(),
            side.slices(),
            dryer.network(),
        )?;
        if cfg.output.plots {
            if let Err(e) = plot_all(
                &args.work_dir,
                table.rows(),
                side.profiles(),
                side.slices(),
                dryer.network(),
            ) {
                tracing::warn!("drying plots not written: {e}");
            }
        }
        Ok(())
    })?;
    if let Some(totals) = side.update_totals() {
        let path = args.work_dir.join("network_updates.json");
        let text = serde_json::to_string_pretty(totals)?;
        std::fs::write(&path, text + "\n").map_err(Error::write(path))?;
        // The network the run ends with, as it followed the particles (the deformed network
        // for post-processing, and what the tests hold against a from-scratch build).
        side.network()
            .write_binary(&args.work_dir.join("network_final.bin"))
            .map_err(Error::WriteNetwork)?;
    }
    let timings = args.work_dir.join("timings.json");
    counters
        .write_json(&timings)
        .map_err(Error::write(timings))?;
    let dryer = side.dryer();
    tracing::info!(
        coupling_steps,
        drying_steps = dryer.steps(),
        drying_time_h = dryer.time() / 3600.0,
        saturation = dryer.saturation(),
        network_build_s = counters.seconds("network"),
        dryer_setup_s = counters.seconds("dryer_setup"),
        drying_steps_s = counters.seconds("drying"),
        forces_s = counters.seconds("forces"),
        exchange_s = counters.seconds("exchange"),
        output_s = counters.seconds("output"),
        "pnm-proc serve done"
    );
    if let Some(t) = side.update_totals() {
        tracing::info!(
            largest_displacement_m = side.largest_displacement(),
            updates = t.updates,
            topology_updates = t.topology_updates,
            flips = t.flips,
            rebuilds = t.rebuilds,
            liquid_adjustment_kg = t.liquid_adjustment_kg,
            liquid_adjustment_relative = t.liquid_adjustment_relative,
            largest_balance_error = t.largest_balance_error,
            "the pore network followed the DEM positions"
        );
    }
    Ok(())
}

/// Writes the state after `step` completed coupling steps ([`checkpoint::write`]: synced and
/// renamed into place). `drying.csv` is synced too: the checkpoint must not outlive its rows.
fn write_state(
    path: &Path,
    step: u64,
    d: &RunDigests,
    side: &PnmSide,
    table: &DryingTable,
    frames: &FrameSchedule,
) -> Result<(), Error> {
    let err = |source| Error::Checkpoint {
        path: path.to_path_buf(),
        source,
    };
    let Some(saved) = side.checkpoint() else {
        return Err(err(checkpoint::CheckpointError::Payload(
            "this run's PNM state cannot be checkpointed (approximate drying)".into(),
        )));
    };
    let state = PnmState {
        side: saved,
        rows: table.rows().iter().skip(1).map(SavedRow::from).collect(),
        frames: frames.clone(),
    };
    let payload = checkpoint::encode_payload(&state).map_err(err)?;
    let header = StateHeader::new(Role::Pnm as u32, step, d.config, d.packing);
    checkpoint::write(path, &header, &payload).map_err(err)
}

/// The state in `path`, checked against this run; with the number of steps it completed.
fn read_state(path: &Path, d: &RunDigests) -> Result<(u64, PnmState), Error> {
    let err = |source| Error::Checkpoint {
        path: path.to_path_buf(),
        source,
    };
    let (header, payload) = checkpoint::read(path).map_err(err)?;
    header
        .check(Role::Pnm as u32, header.coupling_step, d.config, d.packing)
        .and_then(|()| header.check_build())
        .map_err(err)?;
    let state: PnmState = checkpoint::decode_payload(&payload).map_err(err)?;
    Ok((header.coupling_step, state))
}

/// The particle and pore frames of coupling step `k`. A frame that cannot be written is
/// logged and skipped: output trouble must not end the run.
fn write_frames(dir: &Path, k: u64, side: &PnmSide, forces: &CapillaryForces) {
    let (net, dryer, positions) = (side.network(), side.dryer(), side.positions());
    // Main spheres come first among the network's spheres (and their forces).
    let force = &forces.spheres[..positions.len()];
    let mut particles = PolyData::new(positions.to_vec());
    particles.vertices = true;
    particles.point_data = vec![
        DataArray::scalars(
            "radius",
            net.spheres[..positions.len()]
                .iter()
                .map(|s| s.radius)
                .collect(),
        ),
        DataArray::scalars(
            "force_magnitude",
            force
                .iter()
                .map(|f| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt())
                .collect(),
        ),
        DataArray::vectors("force", force),
    ];
    let liquid = dryer.liquid_volumes();
    let volumes = &dryer.network().pores;
    let mut pores = PolyData::new(net.pores.iter().map(|p| p.position).collect());
    pores.vertices = true;
    pores.point_data = vec![
        DataArray::scalars(
            "saturation",
            liquid
                .iter()
                .zip(volumes)
                .map(|(l, p)| if p.volume > 0.0 { l / p.volume } else { 0.0 })
                .collect(),
        ),
        DataArray::scalars("liquid_pressure_pa", dryer.liquid_pressures()),
        DataArray::scalars(
            "cluster",
            (0..liquid.len())
                .map(|p| dryer.cluster_of(p).map_or(-1.0, f64::from))
                .collect(),
        ),
        DataArray::scalars(
            "boundary_layer",
            net.pores
                .iter()
                .map(|p| f64::from(p.region != pnm::network::Region::Main))
                .collect(),
        ),
    ];
    for (kind, frame) in [("particles", particles), ("pores", pores)] {
        let path = dir.join(frame_file_name(kind, k));
        if let Err(e) = frame.write(&path) {
            tracing::warn!("cannot write {}: {e}", path.display());
        }
    }
}
