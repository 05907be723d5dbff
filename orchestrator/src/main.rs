//! `orchestrator`: runs a coupled drying simulation (pnm-proc + dem-proc) from one command.
//!
//! Start reading at [`run`]: a run is the list of its stages there, one function each. This
//! file only turns the command line into a [`run::RunRequest`] (the config given, or the
//! built-in default, read with [`run_config`]) and the outcome into an exit code. The stages
//! use: [`results_dir`] (the tables and `run.json`), [`supervisor`] (spawning and watching the
//! peers), [`exchange`] (handshake and steps over the protocol), [`damage`] (`damage.json`),
//! [`collect`] (the peers' outputs and `.pvd` series) and [`plots`]. `orchestrator sweep`
//! ([`sweep`]) runs many cases, each as an `orchestrator run` of its own.

mod checkpoint;
mod collect;
mod damage;
mod error;
mod exchange;
mod history;
mod plots;
mod report;
mod results_dir;
mod run;
mod supervisor;
mod sweep;

use clap::{Parser, Subcommand};
use error::RunError;
use protocol::services::{RunId, MAX_RUN_ID_LEN};
use run::{RunOutcome, RunRequest};
use run_config::RunConfig;
use std::path::PathBuf;
use std::process::ExitCode;

/// The built-in default case: Mono 100 (thesis Tab. 4.2), generated from scratch.
const DEFAULT_CONFIG: &str = include_str!("../../configs/mono100.toml");

/// The boundary-layer packing the default config names (`packings/mono100.csv`), embedded so
/// that the built-in default runs from any directory.
const DEFAULT_INPUTS: &[(&str, &str)] = &[(
    "packings/mono100.csv",
    include_str!("../../configs/packings/mono100.csv"),
)];

#[derive(Parser)]
#[command(
    name = "orchestrator",
    version,
    about = "Coupled drying simulation of a particle aggregate"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a coupled simulation.
    Run {
        /// Run configuration (TOML); without it the built-in default runs (with `--resume`:
        /// the run's own `config.toml`; a config given must be the same).
        config: Option<PathBuf>,
        /// Results directory (default: `results/<name>-<UTC time>`).
        #[arg(long, conflicts_with = "resume")]
        out: Option<PathBuf>,
        /// Run id naming the shared-memory resources (default: `<name>-<pid>-<time>`).
        #[arg(long)]
        run_id: Option<String>,
        /// Continue the run in this results directory from its newest checkpoint
        /// (docs/restart.md).
        #[arg(long, value_name = "DIR")]
        resume: Option<PathBuf>,
    },
    /// Prints the summary of a finished (or stopped) run's results directory again.
    Summary {
        /// The results directory (holds run.json).
        dir: PathBuf,
    },
    /// Runs configs x seeds x strength scales (a sweep file) and summarises them over the
    /// seeds; cases already completed in the sweep directory are not run again.
    Sweep {
        /// The sweep file (TOML, e.g. configs/sweeps/results.toml).
        sweep: PathBuf,
        /// Sweep directory (default: `results/sweep-<file stem>`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Cases run at once (default: the number of cores).
        #[arg(long)]
        jobs: Option<std::num::NonZeroUsize>,
        /// Run nothing: only rewrite the tables and plots from the cases finished so far.
        #[arg(long)]
        summarise_only: bool,
    },
}

fn main() -> ExitCode {
    output::logging::init();
    let (config, out, run_id, resume) = match Cli::parse().command {
        Command::Run {
            config,
            out,
            run_id,
            resume,
        } => (config, out, run_id, resume),
        Command::Summary { dir } => {
            return if print_summary(&dir) {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(protocol::exit_code::INPUT)
            };
        }
        Command::Sweep {
            sweep,
            out,
            jobs,
            summarise_only,
        } => return run_sweep(sweep, out, jobs, summarise_only),
    };
    let finished = request(config, out, run_id, resume).and_then(|request| {
        let out = request.out.clone();
        run::run(request).map(|outcome| (outcome, out))
    });
    match finished {
        Err(e) => {
            tracing::error!("{}", output::logging::report(&e));
            ExitCode::from(e.exit_code())
        }
        Ok((RunOutcome { steps, error: None }, out)) => {
            tracing::info!(steps, results = %out.display(), "run completed");
            print_summary(&out);
            ExitCode::SUCCESS
        }
        Ok((
            RunOutcome {
                steps,
                error: Some(e),
            },
            out,
        )) => {
            tracing::error!("{}", output::logging::report(&e));
            tracing::error!(steps, results = %out.display(), "run stopped; results up to the last completed step are kept");
            let _ = print_summary(&out);
            ExitCode::from(e.exit_code())
        }
    }
}

/// `orchestrator sweep`: the cases, then one line on how they ended.
fn run_sweep(
    file: PathBuf,
    out: Option<PathBuf>,
    jobs: Option<std::num::NonZeroUsize>,
    summarise_only: bool,
) -> ExitCode {
    let request = sweep::SweepRequest {
        out: out.unwrap_or_else(|| sweep::default_out(&file)),
        file,
        jobs: jobs
            .or_else(|| std::thread::available_parallelism().ok())
            .unwrap_or(std::num::NonZeroUsize::MIN),
        summarise_only,
    };
    match sweep::sweep(&request) {
        Ok(done) => {
            tracing::info!(
                completed = done.completed,
                ran_now = done.ran,
                not_completed = done.failed,
                tables = %request.out.join("summary.md").display(),
                "sweep finished"
            );
            ExitCode::from(done.exit_code)
        }
        Err(e) => {
            tracing::error!("{}", output::logging::report(&e));
            ExitCode::from(e.exit_code())
        }
    }
}

/// Prints the summary of the results directory `dir` to stdout; `false` (and the reason
/// logged) if its files cannot be read. After a run this never changes the run's exit code.
fn print_summary(dir: &std::path::Path) -> bool {
    match report::summarise(dir) {
        Ok(text) => {
            print!("{text}");
            true
        }
        Err(e) => {
            tracing::error!("no summary: {}", output::logging::report(&e));
            false
        }
    }
}

/// What `orchestrator run` was asked: the config given (or the built-in default with its
/// embedded inputs), the results directory and the run id, with their defaults.
fn request(
    config: Option<PathBuf>,
    out: Option<PathBuf>,
    run_id: Option<String>,
    resume: Option<PathBuf>,
) -> Result<RunRequest, RunError> {
    let config_given = config.is_some();
    // Resuming without a config: the run's own (its relative paths were made absolute).
    let config = match (&resume, config) {
        (Some(dir), None) => Some(dir.join("config.toml")),
        (_, config) => config,
    };
    let out = resume.clone().or(out);
    let (config_file, config_dir) = match &config {
        Some(path) => {
            let dir = path
                .parent()
                .map(|p| p.to_path_buf())
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or_else(|| PathBuf::from("."));
            (RunConfig::read(path)?, dir)
        }
        None => (
            RunConfig::from_toml_str(DEFAULT_CONFIG).map_err(RunError::BuiltinConfig)?,
            PathBuf::from("."),
        ),
    };
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let run_id = run_id.unwrap_or_else(|| default_run_id(&config_file.run.name, now));
    let run_id = RunId::new(&run_id).map_err(RunError::RunId)?;
    let out = out.unwrap_or_else(|| {
        PathBuf::from("results").join(format!("{}-{}", config_file.run.name, utc_stamp(now)))
    });
    // The built-in default's inputs are written under the results directory and resolved there.
    let (config_dir, inputs) = if config.is_none() {
        (out.join("inputs"), DEFAULT_INPUTS.to_vec())
    } else {
        (config_dir, Vec::new())
    };
    Ok(RunRequest {
        config: config_file,
        config_dir,
        inputs,
        out,
        run_id,
        resume: resume.is_some(),
        config_given,
    })
}

/// `<name>-<pid>-<time>`, reduced to the characters and the length a run id allows (its end
/// is kept: the pid and time make it unique).
fn default_run_id(name: &str, unix_s: u64) -> String {
    let mut id = format!("{name}-{}-{}", std::process::id(), unix_s % 1_000_000);
    id.retain(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    let skip = id.len().saturating_sub(MAX_RUN_ID_LEN);
    id[skip..].to_string()
}

/// `YYYYmmdd-HHMMSS` in UTC (civil-from-days, so no date crate is needed).
fn utc_stamp(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let secs = unix_s % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}{month:02}{day:02}-{:02}{:02}{:02}",
        secs / 3600,
        (secs / 60) % 60,
        secs % 60
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn utc_stamp_matches_known_dates() {
        assert_eq!(super::utc_stamp(0), "19700101-000000");
        assert_eq!(super::utc_stamp(951_782_400), "20000229-000000");
        assert_eq!(super::utc_stamp(1_796_990_399), "20261211-115959");
    }

    #[test]
    fn default_run_ids_are_valid_and_keep_their_unique_end() {
        let id = super::default_run_id("mono 100 ☃ with a very long name indeed", 1_234_567);
        assert!(
            id.ends_with(&format!("-{}-234567", std::process::id())),
            "{id}"
        );
        assert!(protocol::services::RunId::new(&id).is_ok(), "{id}");
    }
}
