//! Deterministic packings for the unit tests of this crate: small, fast to build, with a known
//! solid fraction. They are NOT the thesis' packings (those come from `dem-proc generate`,
//! thesis 4.1, and are what the integration tests use).
//!
//! [`relaxed_random_packing`]: N equal spheres at uniform random positions (seeded splitmix64) in
//! a box, then Gauss-Seidel overlap removal (each overlapping pair pushed apart symmetrically,
//! spheres clamped inside the box) until the largest overlap is below 1e-4 r or the sweep
//! budget is used; finally all radii are shrunk by half the remaining largest overlap so no two
//! spheres overlap. The result is a jammed-looking random packing whose solid fraction is set by
//! the requested one (minus the final shrink).

use geometry::random::SplitMix64;
use protocol::packing::{Packing, Sphere};
use std::f64::consts::PI;

/// N equal spheres filling `solid_fraction` of the box `[0, size]`, relaxed (see module docs).
pub fn relaxed_random_packing(
    n: usize,
    size: [f64; 3],
    solid_fraction: f64,
    seed: u64,
    max_sweeps: usize,
) -> Packing {
    let volume = size[0] * size[1] * size[2];
    let r = (solid_fraction * volume / (n as f64 * 4.0 / 3.0 * PI)).cbrt();
    let mut rng = SplitMix64::new(seed);
    let mut pos: Vec<[f64; 3]> = (0..n)
        .map(|_| {
            [
                r + rng.next_f64() * (size[0] - 2.0 * r),
                r + rng.next_f64() * (size[1] - 2.0 * r),
                r + rng.next_f64() * (size[2] - 2.0 * r),
            ]
        })
        .collect();
    let d = 2.0 * r;
    let cells = [0, 1, 2].map(|k| ((size[k] / d).floor() as usize).max(1));
    let cell_of = |p: [f64; 3]| {
        [0, 1, 2].map(|k| ((p[k] / size[k] * cells[k] as f64) as usize).min(cells[k] - 1))
    };
    let mut sweeps = 0;
    let mut max_overlap = f64::INFINITY;
    let mut heads = vec![usize::MAX; cells[0] * cells[1] * cells[2]];
    let mut next = vec![usize::MAX; n];
    while sweeps < max_sweeps && max_overlap > 1e-4 * r {
        sweeps += 1;
        heads.iter_mut().for_each(|h| *h = usize::MAX);
        for (i, p) in pos.iter().enumerate() {
            let c = cell_of(*p);
            let idx = (c[2] * cells[1] + c[1]) * cells[0] + c[0];
            next[i] = heads[idx];
            heads[idx] = i;
        }
        max_overlap = 0.0;
        for i in 0..n {
            let ci = cell_of(pos[i]);
            for dz in -1i64..=1 {
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let c = [ci[0] as i64 + dx, ci[1] as i64 + dy, ci[2] as i64 + dz];
                        if (0..3).any(|k| c[k] < 0 || c[k] >= cells[k] as i64) {
                            continue;
                        }
                        let idx =
                            ((c[2] as usize * cells[1]) + c[1] as usize) * cells[0] + c[0] as usize;
                        let mut j = heads[idx];
                        while j != usize::MAX {
                            if j > i {
                                let delta = [0, 1, 2].map(|k| pos[j][k] - pos[i][k]);
                                let dist = (delta[0] * delta[0]
                                    + delta[1] * delta[1]
                                    + delta[2] * delta[2])
                                    .sqrt();
                                if dist < d {
                                    let overlap = d - dist;
                                    max_overlap = f64::max(max_overlap, overlap);
                                    let u = if dist > 0.0 {
                                        delta.map(|x| x / dist)
                                    } else {
                                        [1.0, 0.0, 0.0]
                                    };
                                    for k in 0..3 {
                                        pos[i][k] -= 0.5 * overlap * u[k];
                                        pos[j][k] += 0.5 * overlap * u[k];
                                    }
                                }
                            }
                            j = next[j];
                        }
                    }
                }
            }
            for p in [i] {
                for k in 0..3 {
                    pos[p][k] = pos[p][k].clamp(r, size[k] - r);
                }
            }
        }
        // Spheres moved by j > i pairs are clamped on their own turn or here.
        for p in &mut pos {
            for k in 0..3 {
                p[k] = p[k].clamp(r, size[k] - r);
            }
        }
    }
    // Measure the final overlap exactly (brute force over the grid is what we did; redo simply).
    let mut worst: f64 = 0.0;
    for i in 0..n {
        for j in i + 1..n {
            let dist = ((pos[j][0] - pos[i][0]).powi(2)
                + (pos[j][1] - pos[i][1]).powi(2)
                + (pos[j][2] - pos[i][2]).powi(2))
            .sqrt();
            worst = worst.max(d - dist);
        }
    }
    let radius = r - 0.5 * worst.max(0.0) * (1.0 + 1e-9) - 1e-12 * r;
    let spheres = pos
        .into_iter()
        .map(|c| Sphere { centre: c, radius })
        .collect();
    // Every value is finite and the radius positive by construction.
    Packing::new(spheres).expect("relaxed packing is valid")
}
