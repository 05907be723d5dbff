//! The results directory of a run, written as the run goes so that a failure keeps everything
//! up to the failing step.
//!
//! - `config.toml`: the configuration as the run used it.
//! - `run.json`: run id, seed, versions, status, exit code, timings (rewritten at the end).
//! - `steps.csv`: one flushed line per completed coupling step (PNM and DEM reports).
//! - `forces.csv`: one flushed line per coupling step: the capillary force statistics.
//! - `bonds.csv`: every broken bond as it is reported.
//! - `damage.json`: bonds initiated and broken by mode, damage %, Pi, largest utilisation, and
//!   what the network did following the particles (two-way: flips, rebuilds, liquid ledger).
//! - `drying.csv`, `profiles.csv`, `plots/`, `vtk/`: gathered from the peers' directories at the
//!   end of the run ([`crate::collect`]), with the orchestrator's own plots and `.pvd` series.
//! - `logs/`: each peer's standard error.

use crate::damage::DamageTotals;
use crate::error::RunError;
use crate::exchange::StepReports;
use output::{Counters, CsvTable, TableError};
use protocol::messages::{BreakMode, PnmReport};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// A row of `steps.csv`: the PNM's and the DEM's report of one coupling step (read back for
/// the plots: [`crate::history`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct StepRow {
    /// Coupling step.
    pub coupling_step: u64,
    /// Pores emptied so far.
    pub drying_step: u64,
    /// Simulated drying time (s).
    pub time_s: f64,
    /// Network saturation (-).
    pub saturation: f64,
    /// Total evaporation rate (kg/s).
    pub evaporation_rate_kg_s: f64,
    /// Particles with a non-zero capillary force.
    pub loaded_particles: u64,
    /// Mean |F| over the loaded particles (N).
    pub force_mean_n: f64,
    /// SD of |F| (N).
    pub force_sd_n: f64,
    /// Largest |F| (N).
    pub force_max_n: f64,
    /// Smallest non-zero |F| (N).
    pub force_min_n: f64,
    /// Relaxation iterations of the DEM.
    pub dem_iterations: u64,
    /// 1 if the relaxation converged.
    pub dem_converged: u32,
    /// Unbalanced force ratio at the end of the relaxation (-).
    pub unbalanced_force_ratio: f64,
    /// Largest |F_n| / F_n,max over intact bonds (-).
    pub max_bond_utilisation: f64,
    /// Bonds broken in this step.
    pub bonds_broken: usize,
    /// Bonds intact after this step.
    pub bonds_intact: u64,
}

/// A row of `forces.csv`: statistics of |F| over the particles with a non-zero capillary force
/// (N, before the DEM's `force_scale`); COV = SD / mean.
#[derive(Debug, Default, Serialize)]
pub struct ForceRow {
    /// Coupling step.
    pub coupling_step: u64,
    /// Pores emptied so far.
    pub drying_step: u64,
    /// Simulated drying time (s).
    pub time_s: f64,
    /// Network saturation (-).
    pub saturation: f64,
    /// Particles with a non-zero capillary force.
    pub loaded_particles: u64,
    /// Mean |F| (N).
    pub force_mean_n: f64,
    /// SD of |F| (N).
    pub force_sd_n: f64,
    /// SD / mean (-), 0 without loaded particles.
    pub force_cov: f64,
    /// Largest |F| (N).
    pub force_max_n: f64,
    /// Smallest non-zero |F| (N).
    pub force_min_n: f64,
}

/// A row of `bonds.csv`: one broken bond as the DEM reported it.
#[derive(Debug, Default, Serialize)]
pub struct BondRow {
    /// Coupling step it broke in.
    pub coupling_step: u64,
    /// Network saturation of that step (-).
    pub saturation: f64,
    /// Drying time of that step (s).
    pub time_s: f64,
    /// Bond id (index in the DEM's bond list).
    pub bond_id: u64,
    /// Lower particle id.
    pub particle_a: u64,
    /// Higher particle id.
    pub particle_b: u64,
    /// `tension` or `shear`.
    pub mode: &'static str,
    /// Bond position x (m).
    pub x: f64,
    /// Bond position y (m).
    pub y: f64,
    /// Bond position z (m).
    pub z: f64,
}

impl StepRow {
    /// The row of one step's reports.
    pub(crate) fn of(reports: &StepReports) -> Self {
        let (pnm, dem) = (&reports.pnm, &reports.dem);
        Self {
            coupling_step: pnm.coupling_step,
            drying_step: pnm.drying_step,
            time_s: pnm.time_s,
            saturation: pnm.saturation,
            evaporation_rate_kg_s: pnm.evaporation_rate,
            loaded_particles: pnm.loaded_particles,
            force_mean_n: pnm.force_mean,
            force_sd_n: pnm.force_sd,
            force_max_n: pnm.force_max,
            force_min_n: pnm.force_min,
            dem_iterations: dem.iterations,
            dem_converged: dem.converged,
            unbalanced_force_ratio: dem.unbalanced_force_ratio,
            max_bond_utilisation: dem.max_bond_utilisation,
            bonds_broken: reports.broken.len(),
            bonds_intact: dem.intact_bonds,
        }
    }
}

impl ForceRow {
    fn of(pnm: &PnmReport) -> Self {
        Self {
            coupling_step: pnm.coupling_step,
            drying_step: pnm.drying_step,
            time_s: pnm.time_s,
            saturation: pnm.saturation,
            loaded_particles: pnm.loaded_particles,
            force_mean_n: pnm.force_mean,
            force_sd_n: pnm.force_sd,
            force_cov: force_cov(pnm.force_mean, pnm.force_sd),
            force_max_n: pnm.force_max,
            force_min_n: pnm.force_min,
        }
    }
}

/// The open results directory.
pub struct Results {
    dir: PathBuf,
    steps: CsvTable<StepRow>,
    forces: CsvTable<ForceRow>,
    bonds: CsvTable<BondRow>,
    /// Running damage totals (`damage.json`); they count the steps recorded too (nothing
    /// else per step is kept: [`crate::history`]).
    pub damage: DamageTotals,
}

impl Results {
    /// Creates the directory (and `logs/`) and the CSV files with their headers.
    pub fn create(dir: &Path, damage: DamageTotals) -> Result<Self, RunError> {
        std::fs::create_dir_all(dir.join("logs")).map_err(|e| RunError::io(dir.display(), e))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            steps: CsvTable::create(&dir.join("steps.csv"))?,
            forces: CsvTable::create(&dir.join("forces.csv"))?,
            bonds: CsvTable::create(&dir.join("bonds.csv"))?,
            damage,
        })
    }

    /// Continues the tables of a checkpointed run: each cut back to its length at the
    /// checkpoint, with the damage totals (and so the step count) of the checkpoint.
    pub fn reopen(
        dir: &Path,
        offsets: &TableOffsets,
        damage: DamageTotals,
    ) -> Result<Self, RunError> {
        Ok(Self {
            dir: dir.to_path_buf(),
            steps: CsvTable::reopen(&dir.join("steps.csv"), offsets.steps)?,
            forces: CsvTable::reopen(&dir.join("forces.csv"), offsets.forces)?,
            bonds: CsvTable::reopen(&dir.join("bonds.csv"), offsets.bonds)?,
            damage,
        })
    }

    /// The tables synced to disk, with their lengths (for a checkpoint).
    pub fn sync_tables(&mut self) -> Result<TableOffsets, TableError> {
        self.steps.sync()?;
        self.forces.sync()?;
        self.bonds.sync()?;
        Ok(TableOffsets {
            steps: self.steps.bytes_written(),
            forces: self.forces.bytes_written(),
            bonds: self.bonds.bytes_written(),
        })
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Coupling steps recorded so far.
    pub fn steps_completed(&self) -> u64 {
        self.damage.coupling_steps
    }

    /// Appends one completed step to the three tables (each row flushed to disk).
    pub fn record_step(&mut self, reports: &StepReports) -> Result<(), TableError> {
        let pnm = &reports.pnm;
        for b in &reports.broken {
            self.bonds.push(&BondRow {
                coupling_step: pnm.coupling_step,
                saturation: pnm.saturation,
                time_s: pnm.time_s,
                bond_id: b.bond_id,
                particle_a: b.particles[0],
                particle_b: b.particles[1],
                mode: match b.mode() {
                    Some(BreakMode::Tension) => "tension",
                    Some(BreakMode::Shear) => "shear",
                    // The exchange refuses any other wire value, so `None` cannot reach here.
                    Some(BreakMode::Unknown) | None => "unknown",
                },
                x: b.position[0],
                y: b.position[1],
                z: b.position[2],
            })?;
        }
        self.steps.push(&StepRow::of(reports))?;
        self.forces.push(&ForceRow::of(pnm))?;
        self.damage.record(pnm, &reports.dem, &reports.broken);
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

/// Lengths in bytes of the three tables at a checkpoint.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct TableOffsets {
    /// `steps.csv`.
    pub steps: u64,
    /// `forces.csv`.
    pub forces: u64,
    /// `bonds.csv`.
    pub bonds: u64,
}

/// COV = SD / mean of the force magnitude over the loaded particles; 0 without any.
pub fn force_cov(mean: f64, sd: f64) -> f64 {
    if mean > 0.0 {
        sd / mean
    } else {
        0.0
    }
}

/// Writes `value` as pretty JSON to `path` via a temporary file and a rename.
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(std::io::Error::other)?;
    output::write_atomic(path, (text + "\n").as_bytes())
}

/// Versions recorded with every run.
#[derive(Clone, Debug, Serialize)]
pub struct Versions {
    /// drysim (workspace) version.
    pub drysim: &'static str,
    /// [`protocol::messages::PROTOCOL_VERSION`].
    pub protocol: u32,
    /// iceoryx2 version of the run's services, as iceoryx2 records it (absent if the
    /// shared-memory transport could not be opened).
    pub iceoryx2: Option<String>,
}

/// Wall-clock seconds of the orchestrator's stages.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Timings {
    /// Seconds per stage, in the order they first ran: `packing` (generating it, absent when a
    /// packing file was given), `startup` (spawn, handshake and readiness of both peers),
    /// `pnm` (Step sent to PNM report: the PNM computing and sending forces), `dem` (PNM
    /// report to DEM report: the DEM receiving, relaxing, answering), `write` (the per-step
    /// tables), `shutdown` (stop, exit of the peers, cleanup), `output` (damage.json, the
    /// peers' outputs, plots).
    #[serde(flatten)]
    pub stages: Counters,
    /// The coupling loop (`pnm` + `dem`) minus the peers' own busy time (pnm-proc drying and
    /// forces; dem-proc relaxation and output, from their `timings.json`): moving the data
    /// through shared memory and waking the processes. Absent without peer timings.
    pub exchange: Option<f64>,
    /// Whole run.
    pub total: f64,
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
    /// Two-way coupling: `pnm-proc/network_updates.json` (updates, flips, rebuilds, the
    /// liquid ledger, seconds by part), when it was written.
    pub network_updates: Option<serde_json::Value>,
    /// Peer command lines.
    pub commands: Vec<Vec<String>>,
    /// The configuration used (also in `config.toml`).
    pub config: toml::Table,
    /// The steps of the checkpoint a resumed run continued from (`run --resume`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub resumed_from_step: Option<u64>,
    /// Start time, seconds since the Unix epoch.
    pub started_unix_s: u64,
}
