//! The results directory of a run, written as the run goes so that a failure keeps everything
//! up to the failing step.
//!
//! - `config.toml`: the configuration as the run used it.
//! - `run.json`: run id, seed, versions, status, exit code, timings (rewritten at the end).
//! - `steps.csv`: one flushed line per completed coupling step (PNM and DEM reports).
//! - `forces.csv`: one flushed line per coupling step: the capillary force statistics.
//! - `bonds.csv`: every broken bond as it is reported.
//! - `damage.json`: bonds initiated and broken by mode, damage %, Pi, largest utilisation.
//! - `drying.csv`, `profiles.csv`, `plots/`, `vtk/`: gathered from the peers' directories at the
//!   end of the run ([`crate::collect`]), with the orchestrator's own plots and `.pvd` series.
//! - `logs/`: each peer's standard error.

use crate::damage::{DamagePoint, DamageSummary};
use protocol::messages::{BondBreak, BreakMode, DemReportHeader, PnmReport};
use serde::Serialize;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Header of `steps.csv`.
pub const STEPS_HEADER: &str = "coupling_step,drying_step,time_s,saturation,evaporation_rate_kg_s,loaded_particles,force_mean_n,force_sd_n,force_max_n,force_min_n,dem_iterations,dem_converged,unbalanced_force_ratio,max_bond_utilisation,bonds_broken,bonds_intact";

/// Header of `forces.csv`: statistics of |F| over the particles with a non-zero capillary
/// force (N, before the DEM's `force_scale`); COV = SD / mean.
pub const FORCES_HEADER: &str = "coupling_step,drying_step,time_s,saturation,loaded_particles,force_mean_n,force_sd_n,force_cov,force_max_n,force_min_n";

/// Header of `bonds.csv`.
pub const BONDS_HEADER: &str =
    "coupling_step,saturation,time_s,bond_id,particle_a,particle_b,mode,x,y,z";

/// The open results directory.
pub struct Results {
    dir: PathBuf,
    steps: BufWriter<File>,
    forces: BufWriter<File>,
    bonds: BufWriter<File>,
    /// Running damage totals (`damage.json`).
    pub damage: DamageSummary,
    /// Per coupling step, for the plots and the `.pvd` times.
    pub history: Vec<StepPoint>,
}

/// What the plots and the VTK series need of one coupling step.
#[derive(Clone, Copy, Debug)]
pub struct StepPoint {
    /// The PNM's report: step, drying time, saturation, force statistics (N).
    pub pnm: PnmReport,
    /// Damage so far.
    pub damage: DamagePoint,
}

fn csv_with_header(path: &Path, header: &str) -> std::io::Result<BufWriter<File>> {
    let mut w = BufWriter::new(File::create(path)?);
    writeln!(w, "{header}")?;
    w.flush()?;
    Ok(w)
}

impl Results {
    /// Creates the directory (and `logs/`) and the CSV files with their headers.
    pub fn create(dir: &Path, damage: DamageSummary) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir.join("logs"))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            steps: csv_with_header(&dir.join("steps.csv"), STEPS_HEADER)?,
            forces: csv_with_header(&dir.join("forces.csv"), FORCES_HEADER)?,
            bonds: csv_with_header(&dir.join("bonds.csv"), BONDS_HEADER)?,
            damage,
            history: Vec::new(),
        })
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Appends one completed step and flushes it to disk.
    pub fn record_step(
        &mut self,
        pnm: &PnmReport,
        dem: &DemReportHeader,
        broken: &[BondBreak],
    ) -> std::io::Result<()> {
        for b in broken {
            let mode = match b.mode() {
                Some(BreakMode::Tension) => "tension",
                Some(BreakMode::Shear) => "shear",
                // Validated by the exchange: only a DEM that cannot tell the mode sends it.
                Some(BreakMode::Unknown) | None => "unknown",
            };
            writeln!(
                self.bonds,
                "{},{:?},{:?},{},{},{},{},{:?},{:?},{:?}",
                pnm.coupling_step,
                pnm.saturation,
                pnm.time_s,
                b.bond_id,
                b.particles[0],
                b.particles[1],
                mode,
                b.position[0],
                b.position[1],
                b.position[2]
            )?;
        }
        self.bonds.flush()?;
        writeln!(
            self.steps,
            "{},{},{:?},{:?},{:?},{},{:?},{:?},{:?},{:?},{},{},{:?},{:?},{},{}",
            pnm.coupling_step,
            pnm.drying_step,
            pnm.time_s,
            pnm.saturation,
            pnm.evaporation_rate,
            pnm.loaded_particles,
            pnm.force_mean,
            pnm.force_sd,
            pnm.force_max,
            pnm.force_min,
            dem.iterations,
            dem.converged,
            dem.unbalanced_force_ratio,
            dem.max_bond_utilisation,
            broken.len(),
            dem.intact_bonds
        )?;
        self.steps.flush()?;
        writeln!(
            self.forces,
            "{},{},{:?},{:?},{},{:?},{:?},{:?},{:?},{:?}",
            pnm.coupling_step,
            pnm.drying_step,
            pnm.time_s,
            pnm.saturation,
            pnm.loaded_particles,
            pnm.force_mean,
            pnm.force_sd,
            force_cov(pnm),
            pnm.force_max,
            pnm.force_min
        )?;
        self.forces.flush()?;
        let damage = self.damage.record(pnm, dem, broken);
        self.history.push(StepPoint { pnm: *pnm, damage });
        Ok(())
    }

    /// Writes `damage.json` (atomically).
    pub fn write_damage(&self) -> std::io::Result<()> {
        write_json_atomic(&self.dir.join("damage.json"), &self.damage)
    }

    /// Writes `run.json` (atomically: a temporary file renamed over the old one).
    pub fn write_summary(&self, summary: &RunSummary) -> std::io::Result<()> {
        write_json_atomic(&self.dir.join("run.json"), summary)
    }
}

/// COV = SD / mean of the force magnitude over the loaded particles; 0 without any.
pub fn force_cov(pnm: &PnmReport) -> f64 {
    if pnm.force_mean > 0.0 {
        pnm.force_sd / pnm.force_mean
    } else {
        0.0
    }
}

/// Writes `value` as pretty JSON to `path` via a temporary file and a rename.
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(std::io::Error::other)?;
    protocol::output::write_atomic(path, (text + "\n").as_bytes())
}

/// Versions recorded with every run.
#[derive(Clone, Debug, Serialize)]
pub struct Versions {
    /// drysim (workspace) version.
    pub drysim: &'static str,
    /// [`protocol::messages::PROTOCOL_VERSION`].
    pub protocol: u32,
    /// iceoryx2 version the transport was built with.
    pub iceoryx2: &'static str,
}

/// Wall-clock seconds per stage of the orchestrator's loop.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Timings {
    /// Generating the packing (0 when a packing file was given).
    pub packing_s: f64,
    /// Spawn, handshake and readiness of both peers.
    pub startup_s: f64,
    /// From Step sent to the PNM report (PNM computing and sending forces).
    pub pnm_s: f64,
    /// From the PNM report to the DEM report (DEM receiving, relaxing, answering).
    pub dem_s: f64,
    /// Writing the per-step results.
    pub write_s: f64,
    /// Stop, exit of the peers, resource cleanup.
    pub shutdown_s: f64,
    /// damage.json, gathering the peers' outputs, plots.
    pub output_s: f64,
    /// The coupling loop (pnm_s + dem_s) minus the peers' own busy time (pnm-proc drying
    /// and forces; dem-proc relaxation and output, from their `timings.json`): moving
    /// the data through shared memory and waking the processes. Absent without peer timings.
    pub exchange_s: Option<f64>,
    /// Whole run.
    pub total_s: f64,
}

/// Contents of `run.json`.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    /// `running`, `completed`, `failed` or `interrupted`.
    pub status: String,
    /// The error, when failed.
    pub error: Option<String>,
    /// Process exit code of the orchestrator.
    pub exit_code: u8,
    /// Run identifier (names the iceoryx2 resources).
    pub run_id: String,
    /// Seed from the config.
    pub seed: u64,
    /// Coupling steps completed.
    pub steps_completed: u64,
    /// Versions.
    pub versions: Versions,
    /// Timings.
    pub timings: Timings,
    /// Each peer's own per-stage seconds (`<peer>/timings.json`), when it wrote them.
    pub peer_timings: serde_json::Map<String, serde_json::Value>,
    /// Peer command lines.
    pub commands: Vec<Vec<String>>,
    /// The configuration used (also in `config.toml`).
    pub config: toml::Table,
    /// Start time, seconds since the Unix epoch.
    pub started_unix_s: u64,
}
