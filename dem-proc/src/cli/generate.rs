//! `dem-proc generate CONFIG --out DIR`: writes `DIR/packing.csv` and `DIR/packing.json`.

use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `dem-proc generate`.
#[derive(clap::Args)]
pub struct GenerateArgs {
    /// Run configuration (TOML) with `[run] seed` and a `[packing]` section.
    pub config: PathBuf,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

/// Exit code for an invalid config or a packing that cannot be generated.
const EXIT_INPUT: u8 = protocol::exit_code::CONFIG;
/// Exit code for a failure to write the results.
const EXIT_IO: u8 = protocol::exit_code::FAILURE;

/// Runs the subcommand.
pub fn run(args: GenerateArgs) -> ExitCode {
    let cfg = match run_config::RunConfig::read(&args.config) {
        Ok(cfg) => cfg,
        Err(e) => {
            tracing::error!("{e}");
            return ExitCode::from(EXIT_INPUT);
        }
    };
    let started = std::time::Instant::now();
    let generated = match dem::generate(&cfg.packing, &cfg.dem, cfg.run.seed) {
        Ok(g) => g,
        Err(e) => {
            tracing::error!("{}: {e}", args.config.display());
            return ExitCode::from(EXIT_INPUT);
        }
    };
    let seconds = started.elapsed().as_secs_f64();
    if let Err(e) = write(&args.out, &generated) {
        tracing::error!("{e:#}");
        return ExitCode::from(EXIT_IO);
    }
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
    ExitCode::SUCCESS
}

fn write(out: &std::path::Path, g: &dem::Generated) -> anyhow::Result<()> {
    use anyhow::Context as _;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let csv = out.join("packing.csv");
    g.packing
        .write(&csv)
        .with_context(|| format!("cannot write {}", csv.display()))?;
    let json = out.join("packing.json");
    let text = serde_json::to_string_pretty(&g.report).context("cannot serialise the report")?;
    std::fs::write(&json, text + "\n")
        .with_context(|| format!("cannot write {}", json.display()))?;
    Ok(())
}
