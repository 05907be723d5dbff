//! Synthetic drying networks for tests and benchmarks: regular cubic lattices with seeded random
//! pore volumes, entry radii, areas and lengths, a boundary-layer slab on top, and random graphs.
//!
//! These are not triangulation networks (a cubic lattice has coordination 6, a triangulation 4);
//! they exercise the algorithm with controlled size and randomness. Built with the `synthetic`
//! feature (benchmarks, other crates' tests) and in pnm's own tests.

use super::network::{DryingNetwork, DryingPore, DryingThroat, Region};
use geometry::random::SplitMix64;

/// Shape of a synthetic lattice network.
#[derive(Clone, Copy, Debug)]
pub struct LatticeSpec {
    /// Pores along x and y.
    pub nx: usize,
    /// Pores along y.
    pub ny: usize,
    /// Main layers (z).
    pub nz_main: usize,
    /// Boundary-layer layers on top; the topmost is ambient. At least 1.
    pub nz_bl: usize,
    /// Lattice spacing, m (also the throat length scale).
    pub spacing: f64,
    /// Seed of the random properties.
    pub seed: u64,
}

impl LatticeSpec {
    /// Lattice sized like the thesis' particles: 0.3 mm spacing, one BL layer per main layer
    /// pair, `n` pores per side in x and y and `nz` main layers.
    pub fn cube(n: usize, nz: usize, nz_bl: usize, seed: u64) -> Self {
        Self {
            nx: n,
            ny: n,
            nz_main: nz,
            nz_bl,
            spacing: 3.0e-4,
            seed,
        }
    }
}

/// A cubic lattice: main pores below, boundary-layer pores above, 6-neighbour throats.
/// Pore heights are jittered within their layer. Main pores have volume in [0.2, 0.6] a^3 and entry radius in [0.1, 0.3] a (a = spacing);
/// facet areas are in [0.6, 1.0] a^2, void areas 20-50 % of the facet, lengths in [0.8, 1.2] a.
pub fn lattice(spec: &LatticeSpec) -> DryingNetwork {
    let LatticeSpec {
        nx,
        ny,
        nz_main,
        nz_bl,
        spacing: a,
        seed,
    } = *spec;
    let nz = nz_main + nz_bl.max(1);
    let mut rng = SplitMix64::new(seed);
    let id = |x: usize, y: usize, z: usize| (z * ny + y) * nx + x;
    let mut pores = Vec::with_capacity(nx * ny * nz);
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let main = z < nz_main;
                pores.push(DryingPore {
                    volume: if main {
                        rng.uniform(0.2, 0.6) * a * a * a
                    } else {
                        a * a * a
                    },
                    position: [
                        (x as f64 + 0.5) * a,
                        (y as f64 + 0.5) * a,
                        (z as f64 + rng.uniform(0.25, 0.75)) * a,
                    ],
                    region: if main {
                        Region::Main
                    } else {
                        Region::BoundaryLayer
                    },
                    ambient: z == nz - 1,
                });
            }
        }
    }
    let mut throats = Vec::new();
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let p = id(x, y, z) as u32;
                let mut push = |q: usize, rng: &mut SplitMix64| {
                    let facet = rng.uniform(0.6, 1.0) * a * a;
                    throats.push(DryingThroat {
                        pores: [p, q as u32],
                        entry_radius: rng.uniform(0.1, 0.3) * a,
                        facet_area: facet,
                        void_area: facet * rng.uniform(0.2, 0.5),
                        length: rng.uniform(0.8, 1.2) * a,
                    });
                };
                if x + 1 < nx {
                    push(id(x + 1, y, z), &mut rng);
                }
                if y + 1 < ny {
                    push(id(x, y + 1, z), &mut rng);
                }
                if z + 1 < nz {
                    push(id(x, y, z + 1), &mut rng);
                }
            }
        }
    }
    DryingNetwork {
        pores,
        throats,
        height: nz_main as f64 * a,
    }
}

/// A random connected graph: `n_main` main pores (random spanning tree plus `extra` random
/// throats) and a chain of `n_bl` boundary-layer pores whose last is ambient; `contacts` random
/// main pores touch the first BL pore.
pub fn random_graph(
    n_main: usize,
    n_bl: usize,
    extra: usize,
    contacts: usize,
    seed: u64,
) -> DryingNetwork {
    let a = 3.0e-4;
    let mut rng = SplitMix64::new(seed);
    let n_bl = n_bl.max(1);
    let mut pores = Vec::new();
    for _ in 0..n_main {
        pores.push(DryingPore {
            volume: rng.uniform(0.2, 0.6) * a * a * a,
            // Random throats, no geometry: only the height matters (profiles).
            position: [0.0, 0.0, rng.uniform(0.0, 10.0 * a)],
            region: Region::Main,
            ambient: false,
        });
    }
    for k in 0..n_bl {
        pores.push(DryingPore {
            volume: a * a * a,
            position: [0.0, 0.0, (10 + k) as f64 * a],
            region: Region::BoundaryLayer,
            ambient: k == n_bl - 1,
        });
    }
    let mut throats = Vec::new();
    let mut add = |p: usize, q: usize, rng: &mut SplitMix64| {
        let facet = rng.uniform(0.6, 1.0) * a * a;
        throats.push(DryingThroat {
            pores: [p as u32, q as u32],
            entry_radius: rng.uniform(0.1, 0.3) * a,
            facet_area: facet,
            void_area: facet * rng.uniform(0.2, 0.5),
            length: rng.uniform(0.5, 1.5) * a,
        });
    };
    for p in 1..n_main {
        let q = rng.below(p);
        add(p, q, &mut rng);
    }
    for _ in 0..extra {
        let p = rng.below(n_main);
        let q = rng.below(n_main);
        if p != q {
            add(p, q, &mut rng);
        }
    }
    for k in 1..n_bl {
        add(n_main + k - 1, n_main + k, &mut rng);
    }
    for _ in 0..contacts.max(1) {
        let p = rng.below(n_main);
        add(p, n_main, &mut rng);
    }
    DryingNetwork {
        pores,
        throats,
        height: 10.0 * a,
    }
}
