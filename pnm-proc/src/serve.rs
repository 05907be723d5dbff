//! The PNM side of a coupled run: `pnm-proc serve`, started by the orchestrator (PROTOCOL.md).
//!
//! Stages, in order:
//! 1. load the config and the packing (and the boundary-layer packing, if configured);
//! 2. build the pore network of the packing (`[network]`);
//! 3. adapt it for drying and build the [`Dryer`] (`[drying]`): every main pore full;
//! 4. connect as PNM;
//! 5. per `Step(k)`: for k > 0 empty one pore, or with `[coupling] saturation_interval` > 0 as
//!    many as it takes to lower the saturation by that much; in two-way mode read the DEM
//!    positions of step k - 1 first; compute the capillary forces of the current pressures into
//!    the loaned forces buffer; report drying step, time, saturation, evaporation rate and force
//!    statistics, with `finished = 1` once the network is dry (S = 0).
//!
//! Written into the work directory as the run goes: `drying.csv` (one flushed row per drying
//! step, as `pnm-proc dry`), at the frame steps of `[output]` `vtk/particles_<k>.vtp` (centres,
//! radius, capillary force) and `vtk/pores_<k>.vtp` (power centres, saturation, pressure,
//! cluster); at the end `profiles.csv` and the drying plots.
//!
//! Positions do not change the network geometry yet: they are read, checked by the protocol,
//! their largest displacement from the packing is logged, and the geometry stays the packing's.
//! Errors are logged with `tracing::error!` and mapped to `protocol::exit_code`.

use crate::cli::drying_output::{initial_record, plot_all, write_profiles_csv, DryingTable};
use pnm::drying::{
    negative_void_pores, Dryer, DryingError, DryingNetwork, ProfileRecorder, Slices,
};
use pnm::forces::{capillary_forces, CapillaryForces, ForceOptions, ForceStatistics};
use pnm::network::{build::build_timed, NetworkError, PoreNetwork};
use protocol::cli::ServeArgs;
use protocol::exit_code;
use protocol::frames::{frame_file_name, FrameSchedule};
use protocol::messages::PnmReport;
use protocol::packing::Packing;
use protocol::peer::{PnmCommand, PnmPeer};
use results::{DataArray, PolyData};
use run_config::ServeInputs;
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

/// A failure with the exit code it maps to.
struct Failure {
    code: u8,
    message: String,
}

impl Failure {
    fn new(code: u8, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }
}

impl From<protocol::ProtocolError> for Failure {
    fn from(e: protocol::ProtocolError) -> Self {
        Self::new(e.exit_code(), e.to_string())
    }
}

/// Wall-clock seconds spent per stage, written to `timings.json` in the work directory (the
/// orchestrator copies it into `run.json`). `exchange` includes waiting for the next command,
/// i.e. the DEM's relaxation.
#[derive(Default, serde::Serialize)]
struct Timings {
    network: f64,
    dryer_setup: f64,
    drying: f64,
    forces: f64,
    exchange: f64,
    output: f64,
}

/// Serves one coupled run.
pub fn run(args: ServeArgs) -> ExitCode {
    match serve(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            tracing::error!("pnm-proc serve: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}

fn serve(args: &ServeArgs) -> Result<(), Failure> {
    // 1. Inputs.
    let inputs = run_config::load_serve_inputs(args)
        .map_err(|e| Failure::new(e.exit_code(), e.to_string()))?;
    let bl_source = boundary_layer_packing(&args.config, &inputs)?;
    let mut timings = Timings::default();

    // 2. Pore network.
    let (net, build) = build_timed(&inputs.packing, &inputs.config.network, bl_source.as_ref())
        .map_err(|e| {
            let code = match e {
                NetworkError::SphereOutsideBox { .. } | NetworkError::EmptyBox { .. } => {
                    exit_code::INPUT
                }
                _ => exit_code::FAILURE,
            };
            Failure::new(code, format!("pore network: {e}"))
        })?;
    timings.network = build.total;
    if net.main_sphere_count as usize != inputs.packing.len() {
        return Err(Failure::new(
            exit_code::FAILURE,
            format!(
                "pore network has {} main spheres for a packing of {}",
                net.main_sphere_count,
                inputs.packing.len()
            ),
        ));
    }
    if !net.hidden_spheres.is_empty() {
        tracing::warn!(
            hidden = net.hidden_spheres.len(),
            "spheres without a power cell get no capillary force"
        );
    }
    let clamped = negative_void_pores(&net);
    tracing::info!(
        pores = net.pores.len(),
        main_pores = net.main_pore_count(),
        throats = net.throats.len(),
        negative_void_pores_set_to_zero = clamped,
        build_s = build.total,
        "pore network built"
    );

    // 3. Dryer.
    let t = Instant::now();
    let mut dryer = Dryer::new(
        DryingNetwork::from_pore_network(&net),
        &inputs.config.drying,
    )
    .map_err(|e| {
        let code = match e {
            DryingError::Network(_) => exit_code::INPUT,
            DryingError::Config(_) => exit_code::CONFIG,
            DryingError::Diffusion(_) => exit_code::FAILURE,
        };
        Failure::new(code, format!("drying: {e}"))
    })?;
    timings.dryer_setup = t.elapsed().as_secs_f64();

    // Drying results, streamed.
    let drying_csv = args.work_dir.join("drying.csv");
    let io_failure = |path: &Path, e: std::io::Error| {
        Failure::new(
            exit_code::FAILURE,
            format!("cannot write {}: {e}", path.display()),
        )
    };
    let mut table = DryingTable::create(&drying_csv).map_err(|e| io_failure(&drying_csv, e))?;
    table
        .push(&initial_record(&dryer))
        .map_err(|e| io_failure(&drying_csv, e))?;
    let slices = Slices::bottom_up(dryer.network(), inputs.config.drying.profile_slices);
    let mut profiles = ProfileRecorder::deciles();
    profiles.observe(dryer.saturation(), 0.0, &slices, dryer.liquid_volumes());
    let mut frames = FrameSchedule::new(&inputs.config.output);
    let mut positions: Vec<[f64; 3]> = inputs.packing.spheres().iter().map(|s| s.centre).collect();
    let interval = inputs.config.coupling.saturation_interval;

    // 4. Connect.
    let mut pnm =
        PnmPeer::connect(args.peer_setup(&inputs.config.coupling, &inputs.packing, 0)?)?;
    let two_way = pnm.two_way();
    tracing::info!(two_way, "connected as PNM");

    // 5. Steps.
    let options = ForceOptions::default();
    let mut max_displacement = 0.0f64;
    let mut coupling_steps = 0u64;
    loop {
        let t = Instant::now();
        let command = pnm.next_command()?;
        timings.exchange += t.elapsed().as_secs_f64();
        let k = match command {
            PnmCommand::Stop => break,
            PnmCommand::Step(k) => k,
        };
        if two_way && k > 0 {
            let t = Instant::now();
            let received = pnm.receive_positions()?;
            let d = largest_displacement(&inputs.packing, received.values());
            for (p, x) in positions.iter_mut().zip(received.values().chunks_exact(3)) {
                *p = [x[0], x[1], x[2]];
            }
            drop(received);
            timings.exchange += t.elapsed().as_secs_f64();
            if k == 1 {
                tracing::info!(
                    "two-way coupling: DEM positions are read and checked, but do not change the pore network geometry yet"
                );
            }
            max_displacement = max_displacement.max(d);
        }
        if k > 0 && !dryer.is_dry() {
            let t = Instant::now();
            let start = dryer.saturation();
            // One pore per coupling step, or pores until S fell by the interval.
            while let Some(step) = dryer.step() {
                let r = step.map_err(|e| {
                    Failure::new(
                        exit_code::FAILURE,
                        format!("drying step {}: {e}", dryer.steps() + 1),
                    )
                })?;
                table.push(&r).map_err(|e| io_failure(&drying_csv, e))?;
                profiles.observe(r.saturation, r.time, &slices, dryer.liquid_volumes());
                if start - r.saturation >= interval {
                    break;
                }
            }
            timings.drying += t.elapsed().as_secs_f64();
        }
        let t = Instant::now();
        let forces = forces_of(&net, &dryer, &options)?;
        let stats = ForceStatistics::of(&forces.main);
        timings.forces += t.elapsed().as_secs_f64();

        let t = Instant::now();
        let drying_step = dryer.steps() as u64;
        let (time_s, saturation) = (dryer.time(), dryer.saturation());
        pnm.send_forces(drying_step, time_s, saturation, |values| {
            // Same length by construction: 3 x particle count = 3 x main spheres (checked above).
            for (v, f) in values.iter_mut().zip(&forces.main) {
                *v = *f;
            }
        })?;
        let finished = dryer.is_dry();
        pnm.send_report(PnmReport {
            coupling_step: k,
            drying_step,
            time_s,
            saturation,
            evaporation_rate: dryer.evaporation_rate(),
            loaded_particles: stats.count,
            force_mean: stats.mean,
            force_sd: stats.sd,
            force_max: stats.max,
            force_min: stats.min,
            finished: u32::from(finished),
            reserved: 0,
        })?;
        timings.exchange += t.elapsed().as_secs_f64();
        coupling_steps = k + 1;
        if frames.is_frame(saturation) {
            let t = Instant::now();
            write_frames(&args.work_dir, k, &net, &dryer, &positions, &forces);
            timings.output += t.elapsed().as_secs_f64();
        }
        if finished {
            tracing::info!(
                coupling_step = k,
                drying_step,
                time_h = time_s / 3600.0,
                "network dry"
            );
        }
    }
    let t = Instant::now();
    let profiles_csv = args.work_dir.join("profiles.csv");
    write_profiles_csv(&profiles_csv, &profiles, &slices, dryer.network())
        .map_err(|e| io_failure(&profiles_csv, e))?;
    if inputs.config.output.plots {
        if let Err(e) = plot_all(
            &args.work_dir,
            table.records(),
            &profiles,
            &slices,
            dryer.network(),
        ) {
            tracing::warn!("drying plots not written: {e}");
        }
    }
    timings.output += t.elapsed().as_secs_f64();
    let timings_json = args.work_dir.join("timings.json");
    let text = serde_json::to_string_pretty(&timings).unwrap_or_default();
    std::fs::write(&timings_json, text).map_err(|e| io_failure(&timings_json, e))?;
    tracing::info!(
        coupling_steps,
        drying_steps = dryer.steps(),
        drying_time_h = dryer.time() / 3600.0,
        saturation = dryer.saturation(),
        network_build_s = timings.network,
        dryer_setup_s = timings.dryer_setup,
        drying_steps_s = timings.drying,
        forces_s = timings.forces,
        exchange_s = timings.exchange,
        output_s = timings.output,
        "pnm-proc serve done"
    );
    if two_way {
        tracing::info!(
            largest_displacement_m = max_displacement,
            "positions were not fed back into the geometry"
        );
    }
    Ok(())
}

/// The boundary-layer source packing: `[network] boundary_layer_packing`, relative to the
/// config file's directory. The orchestrator hands serve a copy of the config in the results
/// directory, so a relative path written for the original config may not resolve there.
fn boundary_layer_packing(
    config_path: &Path,
    inputs: &ServeInputs,
) -> Result<Option<Packing>, Failure> {
    let cfg = &inputs.config.network;
    if !cfg.boundary_layer || cfg.boundary_layer_packing.is_empty() {
        return Ok(None);
    }
    let given = Path::new(&cfg.boundary_layer_packing);
    let base = config_path.parent().unwrap_or(Path::new(""));
    let path = base.join(given);
    if !path.exists() {
        let hint = if given.is_relative() {
            format!(
                " (relative paths are resolved against the config's directory {}; the config given to serve is the copy in the results directory, so use an absolute path)",
                base.display()
            )
        } else {
            String::new()
        };
        return Err(Failure::new(
            exit_code::CONFIG,
            format!(
                "[network] boundary_layer_packing = {:?}: {} not found{hint}",
                cfg.boundary_layer_packing,
                path.display()
            ),
        ));
    }
    Packing::read(&path).map(Some).map_err(|e| {
        Failure::new(
            exit_code::INPUT,
            format!("boundary-layer packing {}: {e}", path.display()),
        )
    })
}

/// Capillary forces of the dryer's current pressures.
fn forces_of(
    net: &PoreNetwork,
    dryer: &Dryer,
    options: &ForceOptions,
) -> Result<CapillaryForces, Failure> {
    capillary_forces(net, &dryer.liquid_pressures(), options)
        .map_err(|e| Failure::new(exit_code::FAILURE, format!("capillary forces: {e}")))
}

/// The particle and pore frames of coupling step `k`. A frame that cannot be written is
/// logged and skipped: output trouble must not end the run.
fn write_frames(
    dir: &Path,
    k: u64,
    net: &PoreNetwork,
    dryer: &Dryer,
    positions: &[[f64; 3]],
    forces: &CapillaryForces,
) {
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

/// Largest distance between the DEM positions `[x0, y0, z0, ...]` and the packing's centres, m.
fn largest_displacement(packing: &Packing, positions: &[f64]) -> f64 {
    packing
        .spheres()
        .iter()
        .zip(positions.chunks_exact(3))
        .map(|(s, x)| {
            let d = [0, 1, 2].map(|i| x[i] - s.centre[i]);
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
        })
        .fold(0.0, f64::max)
}
