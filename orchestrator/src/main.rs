//! `orchestrator`: runs a coupled drying simulation (pnm-proc + dem-proc) from one command.
//!
//! Stages, in the order a run goes through them: read config ([`protocol::config`]) ->
//! results directory ([`results_dir`]) -> spawn and supervise the peers ([`supervisor`]) ->
//! handshake and coupling loop ([`exchange`], driven by [`run`]; damage totals in [`damage`]) ->
//! stop and remove the run's shared memory ([`protocol::resources`]) -> gather the peers'
//! outputs ([`collect`]), `damage.json` and the plots ([`plots`]).

mod collect;
mod damage;
mod error;
mod exchange;
mod plots;
mod results_dir;
mod run;
mod supervisor;

use clap::{Parser, Subcommand};
use protocol::exit_code;
use protocol::services::{RunId, MAX_RUN_ID_LEN};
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
        /// Run configuration (TOML); without it the built-in default runs.
        config: Option<PathBuf>,
        /// Results directory (default: results/<name>-<UTC time>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Run id naming the shared-memory resources (default: <name>-<pid>-<time>).
        #[arg(long)]
        run_id: Option<String>,
    },
}

fn main() -> ExitCode {
    results::logging::init();
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            config,
            out,
            run_id,
        } => run_command(config, out, run_id),
    }
}

fn run_command(config: Option<PathBuf>, out: Option<PathBuf>, run_id: Option<String>) -> ExitCode {
    let builtin = config.is_none();
    let (config, config_dir) = match &config {
        Some(path) => match RunConfig::read(path) {
            Ok(cfg) => {
                let dir = path
                    .parent()
                    .map(|p| p.to_path_buf())
                    .filter(|p| !p.as_os_str().is_empty())
                    .unwrap_or_else(|| PathBuf::from("."));
                (cfg, dir)
            }
            Err(e) => {
                tracing::error!("{e}");
                return ExitCode::from(exit_code::CONFIG);
            }
        },
        None => match RunConfig::from_toml_str(DEFAULT_CONFIG) {
            Ok(cfg) => (cfg, PathBuf::from(".")),
            Err(e) => {
                tracing::error!("built-in default config: {e}");
                return ExitCode::from(exit_code::FAILURE);
            }
        },
    };
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let run_id = run_id.unwrap_or_else(|| {
        let mut id = format!(
            "{}-{}-{}",
            config.run.name,
            std::process::id(),
            now % 1_000_000
        );
        id.retain(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        id.chars()
            .rev()
            .take(MAX_RUN_ID_LEN)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect()
    });
    let run_id = match RunId::new(&run_id) {
        Ok(id) => id,
        Err(e) => {
            tracing::error!("{e}");
            return ExitCode::from(exit_code::USAGE);
        }
    };
    let out = out.unwrap_or_else(|| {
        PathBuf::from("results").join(format!("{}-{}", config.run.name, utc_stamp(now)))
    });
    // The built-in default's inputs are written under the results directory and resolved there.
    let (config_dir, inputs) = if builtin {
        (out.join("inputs"), DEFAULT_INPUTS.to_vec())
    } else {
        (config_dir, Vec::new())
    };
    let request = run::RunRequest {
        config,
        config_dir,
        inputs,
        out: out.clone(),
        run_id,
    };
    match run::run(request) {
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
        Ok(outcome) => match outcome.error {
            None => {
                tracing::info!(steps = outcome.steps, results = %out.display(), "run completed");
                ExitCode::SUCCESS
            }
            Some(e) => {
                tracing::error!("{e}");
                tracing::error!(steps = outcome.steps, results = %out.display(), "run stopped; results up to the last completed step are kept");
                ExitCode::from(e.exit_code())
            }
        },
    }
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
}
