//! `dem-proc generate CONFIG --out DIR`: writes `DIR/packing.csv` and `DIR/packing.json`.
//!
//! Stages: read the config, generate ([`dem::generate`]), write both files.

use crate::error::Error;
use std::path::{Path, PathBuf};

/// Arguments of `dem-proc generate`.
#[derive(clap::Args)]
pub struct GenerateArgs {
    /// Run configuration (TOML) with `[run] seed` and a `[packing]` section.
    pub config: PathBuf,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs the subcommand.
pub fn run(args: &GenerateArgs) -> Result<(), Error> {
    let cfg = run_config::RunConfig::read(&args.config)?;
    let started = std::time::Instant::now();
    let generated = dem::generate(&cfg.packing, &cfg.dem, cfg.run.seed).map_err(|source| {
        Error::Generation {
            config: args.config.clone(),
            source,
        }
    })?;
    let seconds = started.elapsed().as_secs_f64();
    write(&args.out, &generated)?;
    let r = &generated.report;
    tracing::info!(
        run = %cfg.run.name,
        particles = r.particles,
        mean_radius_m = r.mean_radius,
        porosity = r.porosity.value,
        bonds = r.bonds_at_detection_factor_1,
        steps = r.compaction.growth_steps + r.compaction.final_steps,
        seconds,
        "packing written to {}",
        args.out.display()
    );
    Ok(())
}

/// Writes `packing.csv` and `packing.json` into `out`, each atomically.
fn write(out: &Path, g: &dem::Generated) -> Result<(), Error> {
    let failed = |path: &Path| {
        let path = path.to_path_buf();
        move |source| Error::Write { path, source }
    };
    let csv = out.join("packing.csv");
    output::write_atomic(&csv, g.packing.to_csv().as_bytes()).map_err(failed(&csv))?;
    let json = out.join("packing.json");
    let text = serde_json::to_string_pretty(&g.report)
        .map_err(std::io::Error::from)
        .map_err(failed(&json))?;
    output::write_atomic(&json, (text + "\n").as_bytes()).map_err(failed(&json))?;
    Ok(())
}
