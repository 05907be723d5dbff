//! Benchmark of the full pore-network build (`pnm-proc network` without I/O).
//!
//! `cargo run --release -p benchmarks --bin network [-- --skip-million]`
//!
//! Cases: random packings of 1e5 and 1e6 spheres (uniform random centres in a cube, radii
//! uniform in [0.5, 1] r0, solid fraction ~0.3 counted with overlaps, seeded ChaCha8) and a 1e5
//! FCC lattice of touching equal spheres (about a third of the power tests are exact ties).
//! Walls at the sphere extents, no boundary layer. Reports the stage times and the ratio of the
//! total to CGAL 5.5's triangulation time on this machine class (model.md sec. 2): goal <= 1.5x
//! (0.49 s / 5.5 s), FCC total within 3 s. Times are wall-clock per stage plus the process CPU
//! time of the whole build (`cpu s`): on a shared machine the two differ.

use clap::Parser;
use pnm_proc::network::build::build_timed;
use protocol::config::NetworkConfig;
use protocol::packing::{Packing, Sphere};
use rand::{Rng, SeedableRng};
use std::f64::consts::PI;

#[derive(Parser)]
struct Args {
    /// Skip the 1e6 random case (about 10x the work of 1e5).
    #[arg(long)]
    skip_million: bool,
    /// Seed of the random packings.
    #[arg(long, default_value_t = 1)]
    seed: u64,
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
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc == 0 {
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    } else {
        f64::NAN
    }
}

fn main() -> anyhow::Result<()> {
    protocol::logging::init();
    let args = Args::parse();
    let cfg = NetworkConfig {
        boundary_layer: false,
        ..NetworkConfig::default()
    };
    let mut cases: Vec<(&str, Packing, Option<f64>, f64)> = vec![(
        "random 1e5",
        random_packing(100_000, args.seed)?,
        Some(0.49),
        0.49 * 1.5,
    )];
    if !args.skip_million {
        cases.push((
            "random 1e6",
            random_packing(1_000_000, args.seed)?,
            Some(5.5),
            5.5 * 1.5,
        ));
    }
    cases.push(("FCC 1e5", fcc_packing(100_000)?, None, 3.0));
    println!(
        "{:<11} {:>8} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>10} {:>7}",
        "case",
        "spheres",
        "pores",
        "throats",
        "tri s",
        "pores s",
        "thr s",
        "r_ce s",
        "total s",
        "cpu s",
        "total/CGAL",
        "goal s"
    );
    for (name, packing, cgal, goal) in cases {
        let cpu0 = process_cpu_seconds();
        let (net, t) = build_timed(&packing, &cfg, None)?;
        let cpu = process_cpu_seconds() - cpu0;
        let ratio = cgal.map_or("-".to_string(), |c| format!("{:.2}", t.total / c));
        println!(
            "{:<11} {:>8} {:>9} {:>9} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>10} {:>7.2}",
            name,
            packing.len(),
            net.pores.len(),
            net.throats.len(),
            t.triangulate,
            t.pores,
            t.throats,
            t.entry_radii,
            t.total,
            cpu,
            ratio,
            goal
        );
        if !net.hidden_spheres.is_empty() {
            println!("  hidden spheres: {}", net.hidden_spheres.len());
        }
    }
    Ok(())
}
