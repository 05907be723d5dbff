//! Benchmark of the two-way network update (issue 13, model.md section 9): the cost of one
//! update of the pore network to moved particle centres against the particle count, split
//! into regularity checks, flips or rebuilds, pore and throat geometry, and the state transfer
//! (the liquid carried over, the dryer on the new network). Reports numbers, asserts nothing.
//!
//! `cargo run --release -p benchmarks --bin network_update [-- --updates 20 --skip-1e5]`
//!
//! Cases: Mono 100 and Mono 1600 (the committed packings of `configs/packings`), Mono 1000
//! (generated from `configs/mono1000.toml`, as `orchestrator run` does), and a 1e5-sphere
//! aggregate made of 4 x 4 x 4 copies of Mono 1600 side by side (102 400 spheres; the copies
//! touch across the seams as they touch the walls). Each aggregate gets the thesis 4.2 boundary
//! layer of its size class. Two displacement fields, both applied to every sphere with the
//! displacement threshold 0 (the geometry followed everywhere, the worst case of a run):
//! `stiff`, a drift growing to 1e-3 of the mean radius over the updates (the scale of the
//! thesis-stiffness runs: no cell flips), and `soft`, a drift growing to 0.05 of the mean radius
//! (the soft aggregate of docs/two-way.md: cells flip). Each sphere drifts along its own random
//! direction (seeded ChaCha8). The update is compared with the from-scratch build of the moved
//! packing (`build s`, same process, same load): the ratio says what incrementality saves.

use anyhow::Context as _;
use clap::Parser;
use pnm::coupling::PnmSide;
use pnm::forces::ForceOptions;
use pnm::network::update::from_scratch;
use pnm::network::PoreNetwork;
use protocol::packing::{Packing, Sphere};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use run_config::{DryingConfig, NetworkConfig, RunConfig};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// Updates timed per case and field (the drift grows linearly over them).
    #[arg(long, default_value_t = 20)]
    updates: usize,
    /// Skip the 1e5-sphere aggregate (its build alone takes about a minute).
    #[arg(long)]
    skip_1e5: bool,
    /// Run only the cases whose name contains this text (e.g. `1600`).
    #[arg(long)]
    case: Option<String>,
    /// Seed of the drift directions.
    #[arg(long, default_value_t = 13)]
    seed: u64,
}

/// Largest drift of the fields, as a share of the mean radius (see the module docs).
const FIELDS: [(&str, f64); 2] = [("stiff", 1e-3), ("soft", 0.05)];
/// Copies of Mono 1600 along each axis for the 1e5 aggregate.
const TILES: usize = 4;

fn repository(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

fn read_packing(path: &str) -> anyhow::Result<Packing> {
    let path = repository(path);
    Packing::read(&path).with_context(|| format!("reading {}", path.display()))
}

fn read_config(name: &str) -> anyhow::Result<RunConfig> {
    let path = repository(&format!("configs/{name}.toml"));
    RunConfig::read(&path).with_context(|| format!("reading {}", path.display()))
}

/// `tiles`^3 copies of `p`, each shifted by its box size (the extents of `p`).
fn tiled(p: &Packing, tiles: usize) -> anyhow::Result<Packing> {
    let (lo, hi) = p.extents();
    let size = [0, 1, 2].map(|k| hi[k] - lo[k]);
    let mut spheres = Vec::with_capacity(p.len() * tiles.pow(3));
    for i in 0..tiles {
        for j in 0..tiles {
            for k in 0..tiles {
                let shift = [i, j, k].map(|t| t as f64);
                spheres.extend(p.spheres().iter().map(|s| Sphere {
                    centre: [0, 1, 2].map(|a| s.centre[a] + shift[a] * size[a]),
                    radius: s.radius,
                }));
            }
        }
    }
    Ok(Packing::new(spheres)?)
}

/// The `[network]` section of a size class: its boundary-layer source and thickness, threshold 0.
fn network_config(class: &str) -> anyhow::Result<(NetworkConfig, Packing)> {
    let cfg = read_config(class)?.network;
    let source = read_packing(&format!(
        "configs/{}",
        cfg.boundary_layer_packing.trim_start_matches("./")
    ))?;
    let cfg = NetworkConfig {
        displacement_threshold_m: 0.0,
        ..cfg
    };
    Ok((cfg, source))
}

/// Milliseconds per update by part, and the counts.
#[derive(Default)]
struct Row {
    checks: f64,
    repair: f64,
    geometry: f64,
    transfer: f64,
    flips: u64,
    rebuilds: u64,
}

fn main() -> anyhow::Result<()> {
    output::logging::init();
    let args = Args::parse();
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "# two-way network update (release build expected); load average {}",
        load.trim()
    );
    let mono1600 = read_packing("configs/packings/mono1600.csv")?;
    let mut cases: Vec<(&str, &str)> = vec![
        ("Mono 100", "mono100"),
        ("Mono 1000", "mono1000"),
        ("Mono 1600", "mono1600"),
    ];
    if !args.skip_1e5 {
        cases.push(("Mono 1600 x 64", "mono1600"));
    }
    cases.retain(|(name, _)| args.case.as_ref().is_none_or(|c| name.contains(c.as_str())));
    println!(
        "{:<15} {:>6} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>6} {:>4} {:>9} {:>8}",
        "case",
        "field",
        "spheres",
        "pores",
        "checks ms",
        "repair ms",
        "geom ms",
        "xfer ms",
        "total ms",
        "flips",
        "rbld",
        "build ms",
        "upd/bld"
    );
    for (name, class) in cases {
        let packing = match name {
            "Mono 100" => read_packing("configs/packings/mono100.csv")?,
            "Mono 1000" => {
                let c = read_config("mono1000")?;
                dem::generate(&c.packing, &c.dem, c.run.seed)?.packing
            }
            "Mono 1600" => mono1600.clone(),
            _ => tiled(&mono1600, TILES)?,
        };
        let (cfg, source) = network_config(class)?;
        let network = PoreNetwork::build(&packing, &cfg, Some(&source))?;
        let mean_radius =
            packing.spheres().iter().map(|s| s.radius).sum::<f64>() / packing.len() as f64;
        let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
        let direction: Vec<[f64; 3]> = (0..packing.len())
            .map(|_| {
                let d: [f64; 3] = [0; 3].map(|_| rng.random_range(-1.0..1.0));
                let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-3);
                d.map(|x| x / n)
            })
            .collect();
        for (field, share) in FIELDS {
            let mut side = PnmSide::new(
                network.clone(),
                &DryingConfig::default(),
                ForceOptions::default(),
            )?;
            side.follow_positions(&cfg)?;
            let updates = args.updates.max(1);
            for k in 1..=updates {
                let drift = share * mean_radius * k as f64 / updates as f64;
                let positions: Vec<f64> = packing
                    .spheres()
                    .iter()
                    .zip(&direction)
                    .flat_map(|(s, d)| [0, 1, 2].map(|a| s.centre[a] + drift * d[a]))
                    .collect();
                side.set_positions(&positions)?;
            }
            let t = side
                .update_totals()
                .context("following positions reports totals")?;
            let per = 1e3 / t.updates.max(1) as f64;
            let row = Row {
                checks: t.seconds.checks * per,
                repair: t.seconds.repair * per,
                geometry: t.seconds.geometry * per,
                transfer: t.seconds.transfer * per,
                flips: t.flips,
                rebuilds: t.rebuilds,
            };
            // The oracle: the network of the final centres built from scratch.
            let start = Instant::now();
            let scratch = from_scratch(side.network(), &cfg)?;
            let build_ms = start.elapsed().as_secs_f64() * 1e3;
            let total = row.checks + row.repair + row.geometry + row.transfer;
            println!(
                "{:<15} {:>6} {:>8} {:>8} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>6} {:>4} {:>9.1} {:>8.2}",
                name,
                field,
                packing.len(),
                scratch.main_pore_count(),
                row.checks,
                row.repair,
                row.geometry,
                row.transfer,
                total,
                row.flips,
                row.rebuilds,
                build_ms,
                total / build_ms
            );
        }
    }
    Ok(())
}
