//! Random sequential placement of the loose cloud without overlap (thesis 4.1 step 3).

use crate::error::GenerationError;
use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Places spheres of `radii` (largest first is fastest) one by one at uniformly random
/// positions inside the box [0, size], each tangent-free from the walls and from the spheres
/// placed before. Fails when one sphere finds no room in `attempts` tries.
pub fn place_randomly(
    radii: &[f64],
    size: [f64; 3],
    attempts: u64,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Vector3<f64>>, GenerationError> {
    let r_max = radii.iter().copied().fold(0.0, f64::max);
    let cell = 2.0 * r_max;
    let dims: [usize; 3] = std::array::from_fn(|k| ((size[k] / cell).floor() as usize).max(1));
    let cell_of = |x: &Vector3<f64>| -> [usize; 3] {
        std::array::from_fn(|k| (((x[k] / size[k]) * dims[k] as f64) as usize).min(dims[k] - 1))
    };
    let widths: [f64; 3] = std::array::from_fn(|k| size[k] / dims[k] as f64);
    let index = |c: [usize; 3]| (c[2] * dims[1] + c[1]) * dims[0] + c[0];
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); dims[0] * dims[1] * dims[2]];
    let mut centres: Vec<Vector3<f64>> = Vec::with_capacity(radii.len());
    for (id, &r) in radii.iter().enumerate() {
        // How many cells away a sphere of radius r_max can still overlap this one.
        let reach: [i64; 3] = std::array::from_fn(|k| ((r + r_max) / widths[k]).ceil() as i64);
        let mut placed = None;
        for _ in 0..attempts {
            // One draw per axis, x first.
            let x: Vector3<f64> =
                std::array::from_fn(|k| r + rng.random::<f64>() * (size[k] - 2.0 * r)).into();
            let c = cell_of(&x);
            let mut free = true;
            'search: for dz in -reach[2]..=reach[2] {
                let z = c[2] as i64 + dz;
                if z < 0 || z >= dims[2] as i64 {
                    continue;
                }
                for dy in -reach[1]..=reach[1] {
                    let y = c[1] as i64 + dy;
                    if y < 0 || y >= dims[1] as i64 {
                        continue;
                    }
                    for dx in -reach[0]..=reach[0] {
                        let xx = c[0] as i64 + dx;
                        if xx < 0 || xx >= dims[0] as i64 {
                            continue;
                        }
                        for &j in &grid[index([xx as usize, y as usize, z as usize])] {
                            let j = j as usize;
                            let min = r + radii[j];
                            if (centres[j] - x).norm_squared() < min * min {
                                free = false;
                                break 'search;
                            }
                        }
                    }
                }
            }
            if free {
                placed = Some(x);
                break;
            }
        }
        let Some(x) = placed else {
            return Err(GenerationError::TooDense {
                placed: id,
                total: radii.len(),
                attempts,
            });
        };
        grid[index(cell_of(&x))].push(id as u32);
        centres.push(x);
    }
    Ok(centres)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn cloud_has_no_overlap_and_stays_inside() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let radii: Vec<f64> = (0..300).map(|k| 0.1 + 0.05 * (k % 3) as f64).collect();
        let size = [4.0, 4.0, 6.0];
        let c = place_randomly(&radii, size, 10_000, &mut rng).unwrap();
        for i in 0..c.len() {
            for k in 0..3 {
                assert!(c[i][k] - radii[i] >= 0.0 && c[i][k] + radii[i] <= size[k]);
            }
            for j in 0..i {
                assert!((c[j] - c[i]).norm() >= radii[i] + radii[j]);
            }
        }
    }

    #[test]
    fn too_many_spheres_is_an_error() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // 200 spheres of radius 0.25 in a unit cube: solid fraction 13 > 1.
        let radii = vec![0.25; 200];
        let err = place_randomly(&radii, [1.0, 1.0, 1.0], 1000, &mut rng).unwrap_err();
        assert!(matches!(err, GenerationError::TooDense { .. }), "{err}");
    }
}
