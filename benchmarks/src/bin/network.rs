//! Benchmark of the full pore-network build (`pnm-proc network` without I/O).
//!
//! `cargo run --release -p benchmarks --bin network [-- --skip-million] [--write-packing DIR]`
//!
//! Cases: random packings of 1e5 and 1e6 spheres (uniform random centres in a cube, radii
//! uniform in [0.5, 1] r0, solid fraction ~0.3 counted with overlaps, seeded ChaCha8) and a 1e5
//! FCC lattice of touching equal spheres (about a third of the power tests are exact ties).
//! Walls at the sphere extents, no boundary layer. Reports the stage times and the ratio of the
//! total to CGAL 5.5's triangulation time on this machine class (model.md sec. 2): goal <= 1.5x
//! (0.49 s / 5.5 s), FCC total within 3 s. Times are wall-clock per stage (`thr s`: throat
//! geometry, lengths and entry radii, one pass) plus the process CPU time of the triangulation
//! (`tri cpu`), of the network stages (`net cpu`, all threads) and of the whole build (`cpu s`):
//! on a shared machine wall and CPU time differ. `--threads 1` (default) gives single-threaded
//! numbers; the network is bit-identical for every thread count.

use clap::Parser;
use pnm::network::build::{assemble_with_threads, triangulate_layout, StageTimings};
use pnm::network::layout::layout;
use pnm::network::PoreNetwork;
use protocol::packing::{Packing, Sphere};
use rand::{Rng, SeedableRng};
use run_config::NetworkConfig;
use std::f64::consts::PI;

#[derive(Parser)]
struct Args {
    /// Skip the 1e6 random case (about 10x the work of 1e5).
    #[arg(long)]
    skip_million: bool,
    /// Seed of the random packings.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Run only the cases whose name contains this text (e.g. `FCC`, `1e5`).
    #[arg(long)]
    case: Option<String>,
    /// Write each case's network to `DIR/<case>.bin` (a reference for `--compare`).
    #[arg(long, value_name = "DIR")]
    write: Option<std::path::PathBuf>,
    /// Compare each case's network with `DIR/<case>.bin`: the topology must be identical, the
    /// largest relative difference of every float field is printed.
    #[arg(long, value_name = "DIR")]
    compare: Option<std::path::PathBuf>,
    /// Threads for the network stages (the triangulation is sequential); the network is
    /// bit-identical for every count.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Build each case this many times (the machine is shared: report best and median).
    #[arg(long, default_value_t = 1)]
    repeat: usize,
    /// Write each case's packing to `DIR/<case>.csv` (input for `pnm-proc network
    /// --no-boundary-layer`, e.g. the 1e6 measurement of docs/scaling.md).
    #[arg(long, value_name = "DIR")]
    write_packing: Option<std::path::PathBuf>,
}

fn random_packing(n: usize, seed: u64) -> anyhow::Result<Packing> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    // Unit cube; mean radius so that N (4/3) pi <r^3> = 0.3.
    let mean_r3 = (1.0f64 - 0.5f64.powi(4)) / (4.0 * 0.5);
    let r0 = (0.3 / (n as f64 * 4.0 / 3.0 * PI * mean_r3)).cbrt();
    let spheres = (0..n)
        .map(|_| Sphere {
            centre: [
                rng.random::<f64>(),
                rng.random::<f64>(),
                rng.random::<f64>(),
            ],
            radius: r0 * rng.random_range(0.5..1.0),
        })
        .collect();
    Ok(Packing::new(spheres)?)
}

fn fcc_packing(target: usize) -> anyhow::Result<Packing> {
    let cells = ((target as f64 / 4.0).cbrt()).round() as usize;
    let a = 1.0 / cells as f64;
    let r = a / (2.0 * 2f64.sqrt());
    let basis = [
        [0.0, 0.0, 0.0],
        [0.5, 0.5, 0.0],
        [0.5, 0.0, 0.5],
        [0.0, 0.5, 0.5],
    ];
    let mut spheres = Vec::with_capacity(4 * cells.pow(3));
    for i in 0..cells {
        for j in 0..cells {
            for k in 0..cells {
                for b in basis {
                    spheres.push(Sphere {
                        centre: [
                            (i as f64 + b[0]) * a,
                            (j as f64 + b[1]) * a,
                            (k as f64 + b[2]) * a,
                        ],
                        radius: r,
                    });
                }
            }
        }
    }
    Ok(Packing::new(spheres)?)
}

/// CPU seconds used by this process so far (the machine is shared: wall time overstates the cost
/// when other jobs compete for the cores).
fn process_cpu_seconds() -> f64 {
    output::timing::process_cpu_seconds()
}

fn main() -> anyhow::Result<()> {
    output::logging::init();
    let args = Args::parse();
    let cfg = NetworkConfig {
        boundary_layer: false,
        ..NetworkConfig::default()
    };
    // (name, CGAL triangulation time, goal for the whole build in s).
    let mut names: Vec<(&str, Option<f64>, f64)> = vec![("random 1e5", Some(0.49), 0.49 * 1.5)];
    if !args.skip_million {
        names.push(("random 1e6", Some(5.5), 5.5 * 1.5));
    }
    names.push(("FCC 1e5", None, 3.0));
    names.retain(|(name, _, _)| args.case.as_ref().is_none_or(|c| name.contains(c.as_str())));
    println!(
        "{:<11} {:>8} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>10} {:>7}",
        "case",
        "spheres",
        "pores",
        "throats",
        "tri s",
        "pores s",
        "thr s",
        "total s",
        "tri cpu",
        "net cpu",
        "cpu s",
        "total/CGAL",
        "goal s"
    );
    for (name, cgal, goal) in names {
        let packing = match name {
            "random 1e5" => random_packing(100_000, args.seed)?,
            "random 1e6" => random_packing(1_000_000, args.seed)?,
            _ => fcc_packing(100_000)?,
        };
        if let Some(dir) = &args.write_packing {
            packing.write(&dir.join(format!("{}.csv", name.replace(' ', "_"))))?;
        }
        let mut totals = Vec::new();
        for _ in 0..args.repeat.max(1) {
            // The stages of `build_timed_with_threads`, with the process CPU time of the
            // triangulation and of the network stages (steadier than wall time on a shared
            // machine).
            let start = std::time::Instant::now();
            let cpu0 = process_cpu_seconds();
            let lay = layout(&packing, None, &cfg)?;
            let tri_start = std::time::Instant::now();
            let tri = triangulate_layout(&lay, &cfg)?;
            let mut t = StageTimings {
                triangulate: tri_start.elapsed().as_secs_f64(),
                ..StageTimings::default()
            };
            let cpu1 = process_cpu_seconds();
            let net =
                assemble_with_threads(&lay, &tri.cells, &tri.hidden, &cfg, &mut t, args.threads)?;
            t.total = start.elapsed().as_secs_f64();
            let cpu2 = process_cpu_seconds();
            let cpu = cpu2 - cpu0;
            let ratio = cgal.map_or("-".to_string(), |c| format!("{:.2}", t.total / c));
            println!(
                "{:<11} {:>8} {:>9} {:>9} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>10} {:>7.2}",
                name,
                packing.len(),
                net.pores.len(),
                net.throats.len(),
                t.triangulate,
                t.pores,
                t.throats,
                t.total,
                cpu1 - cpu0,
                cpu2 - cpu1,
                cpu,
                ratio,
                goal
            );
            if !net.hidden_spheres.is_empty() {
                println!("  hidden spheres: {}", net.hidden_spheres.len());
            }
            totals.push(t.total);
            let file = |dir: &std::path::Path| dir.join(format!("{}.bin", name.replace(' ', "_")));
            if let Some(dir) = &args.write {
                net.write_binary(&file(dir))?;
            }
            if let Some(dir) = &args.compare {
                let reference = PoreNetwork::read_binary(&file(dir))?;
                compare(&reference, &net)?;
            }
        }
        if totals.len() > 1 {
            totals.sort_by(f64::total_cmp);
            println!(
                "  {name}: best {:.3} s, median {:.3} s of {} builds",
                totals[0],
                totals[totals.len() / 2],
                totals.len()
            );
        }
    }
    Ok(())
}

/// Largest relative difference |a - b| / max(|a|, |b|) over pairs (0 when equal).
fn max_rel(pairs: impl Iterator<Item = (f64, f64)>) -> f64 {
    pairs
        .map(|(a, b)| {
            if a == b {
                0.0
            } else {
                (a - b).abs() / a.abs().max(b.abs())
            }
        })
        .fold(0.0, f64::max)
}

/// Checks that `net` has the topology of `reference` and prints how far the floats moved.
fn compare(reference: &PoreNetwork, net: &PoreNetwork) -> anyhow::Result<()> {
    anyhow::ensure!(
        reference.pores.len() == net.pores.len() && reference.throats.len() == net.throats.len(),
        "pore/throat counts differ"
    );
    let topology_pores = reference.pores.iter().zip(&net.pores).all(|(a, b)| {
        a.vertices == b.vertices
            && a.throats == b.throats
            && a.walls == b.walls
            && a.region == b.region
            && a.ambient == b.ambient
    });
    let topology_throats = reference
        .throats
        .iter()
        .zip(&net.throats)
        .all(|(a, b)| a.pores == b.pores && a.spheres == b.spheres && a.walls == b.walls);
    anyhow::ensure!(topology_pores && topology_throats, "topology differs");
    let (p, t) = (
        reference.pores.iter().zip(&net.pores),
        reference.throats.iter().zip(&net.throats),
    );
    let pos = max_rel(
        p.clone()
            .flat_map(|(a, b)| (0..3).map(move |k| (a.position[k], b.position[k]))),
    );
    let cell = max_rel(p.clone().map(|(a, b)| (a.cell_volume, b.cell_volume)));
    let void = max_rel(p.map(|(a, b)| (a.void_volume, b.void_volume)));
    let r_ce = max_rel(t.clone().map(|(a, b)| (a.entry_radius, b.entry_radius)));
    let area = max_rel(t.clone().map(|(a, b)| (a.facet_area, b.facet_area)));
    let void_area = max_rel(t.clone().map(|(a, b)| (a.void_area, b.void_area)));
    let length = max_rel(t.clone().map(|(a, b)| (a.length, b.length)));
    let normal = max_rel(
        t.clone()
            .flat_map(|(a, b)| (0..3).map(move |k| (a.normal[k], b.normal[k]))),
    );
    let cs = max_rel(
        t.clone()
            .flat_map(|(a, b)| (0..3).map(move |k| (a.cross_sections[k], b.cross_sections[k]))),
    );
    let lines = max_rel(
        t.clone()
            .flat_map(|(a, b)| (0..3).map(move |k| (a.contact_lines[k], b.contact_lines[k]))),
    );
    let identical = reference == net;
    // Closed throats (strongly overlapping spheres): r_ce near zero is where dF is rounding noise.
    let mean_r = net.spheres.iter().map(|s| s.radius).sum::<f64>() / net.spheres.len() as f64;
    let r_ce_open = max_rel(
        t.clone()
            .filter(|(a, _)| a.entry_radius > 1e-4 * mean_r)
            .map(|(a, b)| (a.entry_radius, b.entry_radius)),
    );
    println!(
        "  entry radius above 1e-4 x mean sphere radius: max relative difference {r_ce_open:.1e}"
    );
    if let Some((i, (a, b))) = reference
        .throats
        .iter()
        .zip(&net.throats)
        .enumerate()
        .max_by(|x, y| {
            let d = |(a, b): (&pnm::network::Throat, &pnm::network::Throat)| {
                max_rel(std::iter::once((a.entry_radius, b.entry_radius)))
            };
            d(x.1).total_cmp(&d(y.1))
        })
    {
        if a.entry_radius != b.entry_radius {
            let s = |v: pnm::network::VertexId| {
                let s = net.spheres.get(v.sphere_id()? as usize)?;
                Some((s.centre, s.radius))
            };
            println!(
                "  largest entry-radius change: throat {i}, {} -> {}, spheres {:?}",
                a.entry_radius,
                b.entry_radius,
                a.spheres.map(s)
            );
        }
    }
    println!(
        "  compare: topology identical, bit-identical {identical}; max relative difference: position {pos:.1e}, cell volume {cell:.1e}, void volume {void:.1e}, entry radius {r_ce:.1e}, facet area {area:.1e}, void area {void_area:.1e}, length {length:.1e}, normal {normal:.1e}, cross-sections {cs:.1e}, contact lines {lines:.1e}; entry-radius counts {:?} -> {:?}",
        reference.entry_radius_counts, net.entry_radius_counts
    );
    Ok(())
}
