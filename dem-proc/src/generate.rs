//! `dem-proc generate CONFIG --out DIR`: writes `DIR/packing.csv` and `DIR/packing.json`.
//!
//! Stages: read the config, generate ([`dem::generate_with`]: the box, and with
//! `[packing] tiles` > 1 the mirrored copies and their relaxation), write both files. The wall
//! and CPU time and the peak resident memory of each stage are logged at the end.

use crate::error::Error;
use output::resources::{peak_rss_bytes, reset_peak_rss, StageUse};
use output::timing::process_cpu_seconds;
use std::path::{Path, PathBuf};
use std::time::Instant;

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
    let started = Instant::now();
    let mut meter = Meter::start();
    let generated = dem::generate_with(&cfg.packing, &cfg.dem, cfg.run.seed, &mut |stage| {
        meter.end(stage.name())
    })
    .map_err(|source| Error::Generation {
        config: args.config.clone(),
        source,
    })?;
    write(&args.out, &generated)?;
    meter.end("write");
    let seconds = started.elapsed().as_secs_f64();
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
    tracing::info!(
        "time and peak memory per stage ({} particles):\n{}",
        r.particles,
        meter.summary(r.particles)
    );
    Ok(())
}

/// Wall and CPU time and peak resident memory of consecutive stages, each peak its own (the
/// high-water mark is reset at every stage end; unknown where `/proc` is not available).
struct Meter {
    stages: Vec<StageUse>,
    wall: Instant,
    cpu: f64,
    reset: bool,
}

impl Meter {
    fn start() -> Self {
        Self {
            stages: Vec::new(),
            wall: Instant::now(),
            cpu: process_cpu_seconds(),
            reset: reset_peak_rss(),
        }
    }

    /// Ends the running stage as `stage` and starts the next.
    fn end(&mut self, stage: &'static str) {
        let cpu = process_cpu_seconds();
        self.stages.push(StageUse {
            stage,
            wall_s: self.wall.elapsed().as_secs_f64(),
            cpu_s: cpu - self.cpu,
            peak_rss_bytes: peak_rss_bytes().filter(|_| self.reset),
        });
        self.reset = reset_peak_rss();
        self.wall = Instant::now();
        self.cpu = cpu;
    }

    /// One line per stage: name, wall, CPU, peak memory and its share per particle.
    fn summary(&self, particles: usize) -> String {
        self.stages
            .iter()
            .map(|s| {
                let peak = s.peak_rss_bytes.map_or("unknown".to_string(), |b| {
                    format!(
                        "{:.1} MB ({:.0} B per particle)",
                        b as f64 / 1e6,
                        b as f64 / particles.max(1) as f64
                    )
                });
                format!(
                    "{:<10} {:>10.3} s wall, {:>10.3} s CPU, peak {peak}",
                    s.stage, s.wall_s, s.cpu_s
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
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
