//! `orchestrator sweep`: a set of configs x variants x seeds x strength scales, each case an
//! ordinary `orchestrator run` in its own results directory, run in parallel up to a job
//! limit, then one summary over the seeds (docs/results.md, "Sweeps").
//!
//! The sweep directory:
//!
//! - `sweep.toml`: a copy of the sweep file;
//! - `<config>/<variant>/seed-<seed>/packing/`: the packing of that seed, generated once
//!   for all its strength scales (`packing.csv`, `packing.json`; `packing.toml` the config it
//!   came from, `logs/generate.log`), when the config names no packing file;
//! - `<config>/<variant>/seed-<seed>/strength-<scale>/`: one results directory per case (as
//!   `orchestrator run --out` writes it, with `[run] packing` naming the seed's packing), with
//!   `case.toml` (the case's config) and `orchestrator.log` (the run's own output);
//! - `cases.csv`: the key results of every case, `summary.csv` and `summary.md`: their mean,
//!   sample SD, min and max over the seeds of each config, variant and strength scale;
//! - `plots/damage_vs_strength.png`, `plots/utilisation_vs_strength.png`: mean +- SD;
//! - `costs.csv`: wall time per case (the only file that differs from one sweep to another).
//!
//! A case whose `run.json` says `completed` is not run again, so a sweep can be restarted
//! after a crash or Ctrl-C; a case that did not complete is moved aside
//! (`strength-<scale>.attempt-<k>`) and run again. Each case runs as a child process (the
//! orchestrator's own `run`), so the run path is exactly that of a single run, and the tables
//! are built from the files the runs wrote, in the order of the sweep file: the same sweep
//! gives the same bytes whatever `--jobs` is.

mod definition;
mod execute;
mod results;

pub use definition::Sweep;

use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};

/// What `orchestrator sweep` was asked.
pub struct SweepRequest {
    /// The sweep file.
    pub file: PathBuf,
    /// The sweep directory.
    pub out: PathBuf,
    /// Cases run at once.
    pub jobs: NonZeroUsize,
    /// Only rewrite the tables and plots from the cases already finished.
    pub summarise_only: bool,
}

/// Why a sweep could not run or summarise.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The sweep file (or a config it names) was refused.
    #[error("sweep {}", path.display())]
    Definition {
        /// The sweep file.
        path: PathBuf,
        /// What is wrong, naming the key.
        #[source]
        source: run_config::ConfigError,
    },
    /// A finished case was run with another config than the sweep now gives it.
    #[error("{}: finished with another config than the sweep gives it now (compare its case.toml); move the case or the sweep directory away", .0.display())]
    CaseChanged(PathBuf),
    /// A file or directory of the sweep could not be written or read.
    #[error("{what}")]
    Io {
        /// File or directory.
        what: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The packing shared by the strength scales of one seed could not be generated.
    #[error("cannot generate the packing in {}", dir.display())]
    Packing {
        /// Its directory.
        dir: PathBuf,
        /// Why.
        #[source]
        source: Box<crate::error::RunError>,
    },
    /// A table of the sweep could not be written.
    #[error("cannot write {path}")]
    Table {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: csv::Error,
    },
}

impl SweepError {
    /// The exit code of the orchestrator for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Definition { .. } => protocol::exit_code::CONFIG,
            Self::CaseChanged(_) => protocol::exit_code::RESULTS_EXIST,
            Self::Packing { source, .. } => source.exit_code(),
            Self::Io { .. } | Self::Table { .. } => protocol::exit_code::FAILURE,
        }
    }

    fn io(what: impl std::fmt::Display, source: std::io::Error) -> Self {
        Self::Io {
            what: what.to_string(),
            source,
        }
    }
}

/// How a sweep ended: cases by outcome, and the exit code (0, or that of the first case in
/// sweep order that did not complete: 130 once a case was interrupted).
pub struct SweepOutcome {
    /// Cases that have completed (now or before).
    pub completed: usize,
    /// Cases run by this call.
    pub ran: usize,
    /// Cases that did not complete.
    pub failed: usize,
    /// The orchestrator's exit code.
    pub exit_code: u8,
}

/// Runs the sweep of `request` and writes its summary.
pub fn sweep(request: &SweepRequest) -> Result<SweepOutcome, SweepError> {
    let sweep = Sweep::read(&request.file)?;
    std::fs::create_dir_all(&request.out)
        .map_err(|e| SweepError::io(format!("cannot create {}", request.out.display()), e))?;
    let copy = request.out.join("sweep.toml");
    std::fs::copy(&request.file, &copy)
        .map_err(|e| SweepError::io(format!("cannot write {}", copy.display()), e))?;
    let ran = if request.summarise_only {
        0
    } else {
        execute::run_cases(&sweep, &request.out, request.jobs)?
    };
    let outcomes = results::read_all(&sweep, &request.out);
    let name = request
        .file
        .file_name()
        .map_or_else(|| "sweep".into(), |n| n.to_string_lossy().to_string());
    results::write_all(&sweep, &outcomes, &request.out, &name)?;
    let failed: Vec<&results::CaseOutcome> = outcomes.iter().filter(|o| !o.completed()).collect();
    let exit_code = if failed
        .iter()
        .any(|o| o.exit_code == Some(protocol::exit_code::INTERRUPTED))
    {
        protocol::exit_code::INTERRUPTED
    } else {
        failed
            .first()
            .map_or(0, |o| o.exit_code.unwrap_or(protocol::exit_code::FAILURE))
    };
    Ok(SweepOutcome {
        completed: outcomes.len() - failed.len(),
        ran,
        failed: failed.len(),
        exit_code,
    })
}

/// The default sweep directory: `results/sweep-<file stem>`.
pub fn default_out(file: &Path) -> PathBuf {
    let stem = file
        .file_stem()
        .map_or_else(|| "sweep".into(), |s| s.to_string_lossy().to_string());
    PathBuf::from("results").join(format!("sweep-{stem}"))
}
