//! Times the regular triangulation on the reference cases of model.md sec. 2 (one core) and
//! prints the ratio to CGAL 5.5 `Regular_triangulation_3` (Epick) measured on this machine
//! class. Each case includes the six wall spheres (R_w = 5e4 x the y-extent).
//!
//! `cargo bench -p geometry --bench triangulation [-- --quick] [-- random|fcc|cubic|1m]`
//! (`--quick` skips 1M; a case name runs only the cases containing it; `--check` also certifies
//! each result: orientation, neighbour symmetry, local regularity, hidden/vertex partition).
//! Reports wall time and the thread's CPU time (the machine is shared: CPU time is steadier).
//! Run by `cargo test --benches` (without cargo bench's `--bench` flag) it only certifies one
//! small case, so the target stays exercised without the minutes of the full cases.

use geometry::{
    orient3d, power_test, triangulate, wall_spheres, Triangulation, WeightedPoint,
    DEFAULT_WALL_RADIUS_FACTOR,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// CGAL reference times (s), model.md sec. 2.
const CGAL_RANDOM_100K: f64 = 0.49;
const CGAL_RANDOM_1M: f64 = 5.5;
const CGAL_LATTICE_100K: f64 = 2.4;
/// The goal for random packings: at most this factor over CGAL.
const GOAL_FACTOR: f64 = 1.5;
/// The goal for 100k lattices (s).
const GOAL_LATTICE_100K: f64 = 3.0;

/// Spheres of random radius in [0.5, 1.0] on a jittered grid of spacing 2 (non-overlapping),
/// `k^3` of them.
fn random_packing(k: usize, seed: u64) -> Vec<WeightedPoint> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut v = Vec::with_capacity(k * k * k);
    for x in 0..k {
        for y in 0..k {
            for z in 0..k {
                let r: f64 = rng.random_range(0.5..1.0);
                let slack = 1.0 - r;
                let c = [x, y, z].map(|i| 2.0 * i as f64 + 1.0 + rng.random_range(-slack..=slack));
                v.push(WeightedPoint {
                    position: c,
                    weight: r * r,
                });
            }
        }
    }
    v
}

/// Touching equal spheres on an FCC lattice: integer points with an even coordinate sum in
/// `[0, n)^3`, radius sqrt(2)/2.
fn fcc_lattice(n: i32) -> Vec<WeightedPoint> {
    let mut v = Vec::new();
    for x in 0..n {
        for y in 0..n {
            for z in 0..n {
                if (x + y + z) % 2 == 0 {
                    v.push(WeightedPoint {
                        position: [f64::from(x), f64::from(y), f64::from(z)],
                        weight: 0.5,
                    });
                }
            }
        }
    }
    v
}

/// Touching equal spheres on a simple cubic lattice of spacing 1, `n^3` of them.
fn cubic_lattice(n: i32) -> Vec<WeightedPoint> {
    let mut v = Vec::new();
    for x in 0..n {
        for y in 0..n {
            for z in 0..n {
                v.push(WeightedPoint {
                    position: [f64::from(x), f64::from(y), f64::from(z)],
                    weight: 0.25,
                });
            }
        }
    }
    v
}

/// Appends the six wall spheres at the sphere extents (model.md sec. 1).
fn with_walls(mut spheres: Vec<WeightedPoint>) -> Vec<WeightedPoint> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for s in &spheres {
        let r = s.weight.sqrt();
        for k in 0..3 {
            lo[k] = lo[k].min(s.position[k] - r);
            hi[k] = hi[k].max(s.position[k] + r);
        }
    }
    spheres.extend(wall_spheres(lo, hi, DEFAULT_WALL_RADIUS_FACTOR));
    spheres
}

fn run(
    name: &str,
    points: &[WeightedPoint],
    repeats: usize,
    cgal: f64,
    goal: f64,
    check: bool,
) -> Result<(), Box<dyn std::error::Error>> {
    let mut best = f64::INFINITY;
    let mut best_cpu = f64::INFINITY;
    let mut cells = 0;
    let mut hidden = 0;
    for _ in 0..repeats {
        let cpu0 = thread_cpu_seconds();
        let start = Instant::now();
        let t = triangulate(points)?;
        best = best.min(start.elapsed().as_secs_f64());
        best_cpu = best_cpu.min(thread_cpu_seconds() - cpu0);
        cells = t.cells.len();
        hidden = t.hidden.len();
        if check {
            let bad = certify(points, &t);
            println!("{name}: certificate violations: {bad}");
            if bad > 0 {
                return Err(format!("{name}: the triangulation failed its certificate").into());
            }
        }
    }
    println!(
        "{name:<22} {:>8} {:>9} {:>6} {best:>8.3} {best_cpu:>8.3} {cgal:>6.2} {:>6.2} {goal:>6.2} {}",
        points.len(),
        cells,
        hidden,
        best_cpu / cgal,
        if best_cpu <= goal { "met" } else { "MISSED" }
    );
    Ok(())
}

/// Certificate of the result at full size (`--check`): every cell positively oriented,
/// neighbours symmetric, every interior facet locally regular (the vertex across it is not in
/// conflict with the cell: local regularity of a triangulation of the hull implies
/// regularity), and every input index a vertex or hidden, never both. Returns the number of
/// violations.
fn certify(points: &[WeightedPoint], t: &Triangulation) -> usize {
    let mut bad = 0;
    let mut is_vertex = vec![false; points.len()];
    for (ci, c) in t.cells.iter().enumerate() {
        let p = c.vertices.map(|v| &points[v as usize]);
        if orient3d(
            &p[0].position,
            &p[1].position,
            &p[2].position,
            &p[3].position,
        ) <= 0
        {
            bad += 1;
        }
        for &v in &c.vertices {
            is_vertex[v as usize] = true;
        }
        for j in 0..4 {
            let Some(nb) = c.neighbours[j] else {
                continue;
            };
            let d = &t.cells[nb.index()];
            let Some(back) = d
                .neighbours
                .iter()
                .position(|x| x.map(|x| x.index()) == Some(ci))
            else {
                bad += 1;
                continue;
            };
            let e = &points[d.vertices[back] as usize];
            let pt = power_test(
                (&p[0].position, p[0].weight),
                (&p[1].position, p[1].weight),
                (&p[2].position, p[2].weight),
                (&p[3].position, p[3].weight),
                (&e.position, e.weight),
            );
            if pt > 0 {
                bad += 1;
            }
        }
    }
    for (i, &v) in is_vertex.iter().enumerate() {
        if v == t.hidden.binary_search(&(i as u32)).is_ok() {
            bad += 1;
        }
    }
    bad
}

/// CPU time consumed by the calling thread (s).
fn thread_cpu_seconds() -> f64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!(
        "{:<22} {:>8} {:>9} {:>6} {:>8} {:>8} {:>6} {:>6} {:>6}",
        "case (+ 6 walls)", "points", "cells", "hidden", "wall s", "cpu s", "CGAL", "ratio", "goal"
    );
    // `cargo bench` passes `--bench`; `cargo test --benches` does not: one small certified case.
    if !std::env::args().any(|a| a == "--bench") {
        let pts = with_walls(random_packing(10, 1));
        return run("random packing 1k", &pts, 1, f64::NAN, f64::INFINITY, true);
    }
    let check = std::env::args().any(|a| a == "--check");
    let quick = std::env::args().any(|a| a == "--quick");
    let only: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let wanted = |name: &str| only.is_empty() || only.iter().any(|o| name.contains(o.as_str()));
    if wanted("random packing 100k") {
        let pts = with_walls(random_packing(46, 1));
        run(
            "random packing 100k",
            &pts,
            3,
            CGAL_RANDOM_100K,
            GOAL_FACTOR * CGAL_RANDOM_100K,
            check,
        )?;
    }
    if wanted("random + inner 100k") {
        // Every 10th sphere gets a small sphere inside it, near its centre: hidden points.
        let mut spheres = random_packing(46, 3);
        let inner: Vec<WeightedPoint> = spheres
            .iter()
            .step_by(10)
            .map(|s| {
                let r = s.weight.sqrt();
                WeightedPoint {
                    position: [s.position[0] + 0.1 * r, s.position[1], s.position[2]],
                    weight: 0.09 * s.weight,
                }
            })
            .collect();
        spheres.extend(inner);
        let pts = with_walls(spheres);
        run(
            "random + inner 100k",
            &pts,
            3,
            CGAL_RANDOM_100K,
            GOAL_FACTOR * CGAL_RANDOM_100K,
            check,
        )?;
    }
    if wanted("fcc lattice 100k") {
        let pts = with_walls(fcc_lattice(59));
        run(
            "fcc lattice 100k",
            &pts,
            2,
            CGAL_LATTICE_100K,
            GOAL_LATTICE_100K,
            check,
        )?;
    }
    if wanted("cubic lattice 100k") {
        let pts = with_walls(cubic_lattice(46));
        run(
            "cubic lattice 100k",
            &pts,
            2,
            CGAL_LATTICE_100K,
            GOAL_LATTICE_100K,
            check,
        )?;
    }
    if !quick && wanted("random packing 1m") {
        let pts = with_walls(random_packing(100, 2));
        run(
            "random packing 1m",
            &pts,
            1,
            CGAL_RANDOM_1M,
            GOAL_FACTOR * CGAL_RANDOM_1M,
            check,
        )?;
    }
    Ok(())
}
