//! Verlet neighbour list built with a uniform cell grid: linear in the number of particles.

use super::{Particles, Walls};
use nalgebra::Vector3;

/// Candidate pairs (i < j) whose surfaces were within `skin` when the list was built, and for
/// every wall the particles whose surface was within `skin` of it. The list stays valid while
/// every particle has moved (plus grown) by less than skin / 2 minus the largest wall shift
/// since the build.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct NeighbourList {
    skin: f64,
    ref_pos: Vec<Vector3<f64>>,
    ref_radius: Vec<f64>,
    ref_walls: Vec<f64>,
    /// Number of times the list has been rebuilt.
    pub rebuilds: u64,
}

impl NeighbourList {
    /// An empty list with Verlet skin `skin` (m); the first check asks for a build.
    pub fn new(skin: f64) -> Self {
        Self {
            skin,
            ref_pos: Vec::new(),
            ref_radius: Vec::new(),
            ref_walls: Vec::new(),
            rebuilds: 0,
        }
    }

    /// The skin (m).
    pub fn skin(&self) -> f64 {
        self.skin
    }

    /// True when some particle moved or grew, or a wall moved, enough that a pair or a wall
    /// contact may be missing.
    pub fn needs_rebuild(&self, p: &Particles, walls: &Walls) -> bool {
        if self.ref_pos.len() != p.len() || self.ref_walls.len() != walls.list.len() {
            return true;
        }
        let shift = walls
            .list
            .iter()
            .zip(&self.ref_walls)
            .map(|(w, &x)| (w.position - x).abs())
            .fold(0.0, f64::max);
        let half = 0.5 * self.skin - shift;
        if half <= 0.0 {
            return true;
        }
        let half2 = half * half;
        for i in 0..p.len() {
            let moved2 = (p.pos[i] - self.ref_pos[i]).norm_squared();
            let grow = p.radius[i] - self.ref_radius[i];
            // Without growth (every relaxation) the squared comparison avoids the root.
            let outside = if grow > 0.0 {
                moved2.sqrt() + grow > half
            } else {
                moved2 > half2
            };
            if outside {
                return true;
            }
        }
        false
    }

    /// Rebuilds the wall candidates into `out` (one list per wall, ascending ids): particles
    /// whose surface is within the skin of the plane, or behind it.
    pub fn build_wall_candidates(&self, p: &Particles, walls: &Walls, out: &mut Vec<Vec<u32>>) {
        out.resize_with(walls.list.len(), Vec::new);
        for (w, list) in walls.list.iter().zip(out.iter_mut()) {
            list.clear();
            let k = w.axis;
            for i in 0..p.len() {
                let x = p.pos[i][k];
                let gap = if w.upper {
                    w.position - (x + p.radius[i])
                } else {
                    (x - p.radius[i]) - w.position
                };
                if gap < self.skin {
                    list.push(i as u32);
                }
            }
        }
    }

    /// Rebuilds and returns the candidate pairs sorted by (i, j).
    pub fn build(&mut self, p: &Particles, walls: &Walls) -> Vec<(u32, u32)> {
        self.rebuilds += 1;
        self.ref_pos.clone_from(&p.pos);
        self.ref_radius.clone_from(&p.radius);
        self.ref_walls.clear();
        self.ref_walls.extend(walls.list.iter().map(|w| w.position));
        let n = p.len();
        if n < 2 {
            return Vec::new();
        }
        let r_max = p.radius.iter().copied().fold(0.0, f64::max);
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for x in &p.pos {
            for k in 0..3 {
                lo[k] = lo[k].min(x[k]);
                hi[k] = hi[k].max(x[k]);
            }
        }
        // Cells at least one interaction range wide; coarsen if particles spread very far so
        // the grid never has many more cells than particles.
        let mut cell = 2.0 * r_max + self.skin;
        let dims = |cell: f64| -> [usize; 3] {
            let mut d = [1usize; 3];
            for k in 0..3 {
                d[k] = (((hi[k] - lo[k]) / cell).floor() as usize).saturating_add(1);
            }
            d
        };
        let mut d = dims(cell);
        while (d[0] as f64) * (d[1] as f64) * (d[2] as f64) > 8.0 * n as f64 + 27.0 {
            cell *= 2.0;
            d = dims(cell);
        }
        let cell_of = |x: &Vector3<f64>| -> [usize; 3] {
            let mut c = [0usize; 3];
            for k in 0..3 {
                c[k] = (((x[k] - lo[k]) / cell) as usize).min(d[k] - 1);
            }
            c
        };
        let index = |c: [usize; 3]| (c[2] * d[1] + c[1]) * d[0] + c[0];
        let ncells = d[0] * d[1] * d[2];
        // Counting sort of particles into cells.
        let mut start = vec![0u32; ncells + 1];
        let cells: Vec<[usize; 3]> = p.pos.iter().map(cell_of).collect();
        for c in &cells {
            start[index(*c) + 1] += 1;
        }
        for k in 0..ncells {
            start[k + 1] += start[k];
        }
        let mut fill = start.clone();
        let mut order = vec![0u32; n];
        for (i, c) in cells.iter().enumerate() {
            let slot = &mut fill[index(*c)];
            order[*slot as usize] = i as u32;
            *slot += 1;
        }
        let mut pairs = Vec::with_capacity(8 * n);
        for (i, &c) in cells.iter().enumerate() {
            let xi = p.pos[i];
            let ri = p.radius[i];
            for dz in -1i64..=1 {
                let z = c[2] as i64 + dz;
                if z < 0 || z >= d[2] as i64 {
                    continue;
                }
                for dy in -1i64..=1 {
                    let y = c[1] as i64 + dy;
                    if y < 0 || y >= d[1] as i64 {
                        continue;
                    }
                    for dx in -1i64..=1 {
                        let x = c[0] as i64 + dx;
                        if x < 0 || x >= d[0] as i64 {
                            continue;
                        }
                        let k = index([x as usize, y as usize, z as usize]);
                        for &j in &order[start[k] as usize..start[k + 1] as usize] {
                            let j = j as usize;
                            if j <= i {
                                continue;
                            }
                            let reach = ri + p.radius[j] + self.skin;
                            if (p.pos[j] - xi).norm_squared() < reach * reach {
                                pairs.push((i as u32, j as u32));
                            }
                        }
                    }
                }
            }
        }
        pairs.sort_unstable();
        pairs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn grid_finds_exactly_the_brute_force_pairs() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for trial in 0..5 {
            let n = 50 + 100 * trial;
            let pos: Vec<Vector3<f64>> = (0..n)
                .map(|_| {
                    Vector3::new(
                        rng.random::<f64>(),
                        rng.random::<f64>(),
                        2.0 * rng.random::<f64>(),
                    )
                })
                .collect();
            let rad: Vec<f64> = (0..n).map(|_| 0.02 + 0.06 * rng.random::<f64>()).collect();
            let p = Particles::new(pos.clone(), rad.clone());
            let skin = 0.01;
            let mut list = NeighbourList::new(skin);
            let walls = Walls::default();
            let fast = list.build(&p, &walls);
            let mut brute = Vec::new();
            for i in 0..n {
                for j in i + 1..n {
                    let reach = rad[i] + rad[j] + skin;
                    if (pos[j] - pos[i]).norm_squared() < reach * reach {
                        brute.push((i as u32, j as u32));
                    }
                }
            }
            assert_eq!(fast, brute, "trial {trial}");
            assert!(!list.needs_rebuild(&p, &walls));
        }
    }
}
