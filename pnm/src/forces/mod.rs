//! Capillary forces on the particles from the pore pressures (thesis 5.1, model.md section 6).
//!
//! Every throat (facet) between pores a and b with gauge pressures p_a, p_b loads each real
//! sphere k of the facet with
//!
//! ```text
//! F_k = -(p_a n_a + p_b n_b) (cs_k + A_f l_k / sum_m l_m)
//! ```
//!
//! where n_a, n_b are the directions pointing into pore a and pore b: the pressure part
//! (Eq. 5.2, cs_k the sphere's cross-section in the facet) and the contact-line part (Eq. 5.3-5.4,
//! A_f the void area shared out by the contact-line lengths l_k). This is the pore-by-pore sum
//! "each pore pushes -p cs n on the spheres of each of its facets" grouped by facet. With the
//! facet normal (the default, as Yade) n_b = -n_a and the bracket is (p_a - p_b) n_ab, so a facet
//! with the same pressure on both sides contributes exactly zero: a particle whose pores are all
//! full (or all gas) gets an exact zero, which is what the force statistics count.
//!
//! Walls: the liquid of a pore touching wall w presses on the cell's face on that wall,
//! p * (face area) * (outward box normal). With the facet normal, and facet areas with
//! |S| = sum cs + A_f, the forces on all spheres (main and boundary layer) and the six walls sum
//! to zero (every cell is a closed polyhedron). The DEM gets only the main spheres' forces.
//!
//! No I/O and no logging here.

use crate::network::geometry::Vec3;
use crate::network::{PoreNetwork, Throat, Wall};

/// Which direction the force of a pore on a facet's spheres takes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Direction {
    /// Unit normal of the facet plane, pointing into the pore (Yade's choice; default).
    #[default]
    FacetNormal,
    /// Unit vector between the two power centres, pointing into the pore (thesis Eq. 5.2). Where
    /// the two power centres are closer than the network's throat-length floor (cospherical
    /// cells share one), the facet normal is used instead. Differs from the facet normal on a few
    /// per cent of facets; the wall balance does not hold with it.
    PowerCentres,
}

/// Options of [`capillary_forces`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ForceOptions {
    /// Direction of the facet forces.
    pub direction: Direction,
}

/// The capillary forces of one liquid distribution.
#[derive(Clone, Debug, PartialEq)]
pub struct CapillaryForces {
    /// Forces on the main spheres, `[fx0, fy0, fz0, fx1, ...]`, N (length 3 x main sphere count):
    /// what the DEM applies.
    pub main: Vec<f64>,
    /// Force on every network sphere (main, then boundary layer), N.
    pub spheres: Vec<[f64; 3]>,
    /// Resultant on each wall (0 = x low, 1 = x high, 2 = y low, 3 = y high, 4 = z low,
    /// 5 = z high), N. Not applied to the DEM; kept for the balance check.
    pub walls: [[f64; 3]; 6],
}

/// Why forces could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ForceError {
    /// One pressure per pore is needed.
    #[error("{got} pore pressures for a network of {expected} pores")]
    PressureCount {
        /// Pores of the network.
        expected: usize,
        /// Pressures given.
        got: usize,
    },
    /// A pressure is NaN or infinite.
    #[error("pore {pore}: pressure {value} is not finite")]
    NonFinitePressure {
        /// Pore id.
        pore: usize,
        /// The value.
        value: f64,
    },
    /// A throat refers to a sphere the network does not have.
    #[error("throat {throat}: sphere id {sphere} is not in the network ({count} spheres)")]
    UnknownSphere {
        /// Throat index.
        throat: usize,
        /// The id.
        sphere: u32,
        /// Spheres in the network.
        count: usize,
    },
}

/// Capillary forces of the gauge pore pressures `pressures` (Pa, one per pore of `net`; gas 0,
/// liquid -sigma / r_ce*, as `Dryer::liquid_pressures`).
pub fn capillary_forces(
    net: &PoreNetwork,
    pressures: &[f64],
    options: &ForceOptions,
) -> Result<CapillaryForces, ForceError> {
    check_pressures(net, pressures)?;
    let mut spheres = vec![[0.0; 3]; net.spheres.len()];
    for (t, throat) in net.throats.iter().enumerate() {
        let [a, b] = throat.pores.map(|p| p as usize);
        let (pa, pb) = (pressures[a], pressures[b]);
        if pa == pb && options.direction == Direction::FacetNormal {
            // Equal pressures cancel exactly on a facet: skip the round-off.
            continue;
        }
        // load = -(p_a n_a + p_b n_b), per unit area.
        let load = match facet_directions(net, throat, options.direction) {
            None => Vec3::from(throat.normal) * (pa - pb),
            Some((na, nb)) => -(na * pa + nb * pb),
        };
        let total_line: f64 = throat.contact_lines.iter().sum();
        for (k, vertex) in throat.spheres.iter().enumerate() {
            let Some(id) = vertex.sphere_id() else {
                continue;
            };
            let s = spheres
                .get_mut(id as usize)
                .ok_or(ForceError::UnknownSphere {
                    throat: t,
                    sphere: id,
                    count: net.spheres.len(),
                })?;
            let area = weighted_area(throat, k, total_line);
            for (f, l) in s.iter_mut().zip(load.iter()) {
                *f += l * area;
            }
        }
    }
    let walls = wall_forces(net, pressures);
    let main_count = net.main_sphere_count as usize;
    let main = spheres[..main_count.min(spheres.len())]
        .iter()
        .flat_map(|f| f.iter().copied())
        .collect();
    Ok(CapillaryForces {
        main,
        spheres,
        walls,
    })
}

/// cs_k + A_f l_k / sum l: the facet area that pushes on sphere k (Eq. 5.2 + 5.4). Without any
/// contact line (no real sphere with a positive angle) the void area has nobody to load.
fn weighted_area(throat: &Throat, k: usize, total_line: f64) -> f64 {
    let line_share = if total_line > 0.0 {
        throat.void_area * throat.contact_lines[k] / total_line
    } else {
        0.0
    };
    throat.cross_sections[k] + line_share
}

/// The directions into pores[0] and pores[1] for the power-centre option; `None` means the
/// facet normal (also the fallback where the power centres nearly coincide).
fn facet_directions(
    net: &PoreNetwork,
    throat: &Throat,
    direction: Direction,
) -> Option<(Vec3, Vec3)> {
    match direction {
        Direction::FacetNormal => None,
        Direction::PowerCentres => {
            let xa = Vec3::from(net.pores[throat.pores[0] as usize].position);
            let xb = Vec3::from(net.pores[throat.pores[1] as usize].position);
            let ab = xb - xa;
            let d = ab.norm();
            if d.is_finite() && d > net.min_throat_length {
                let n = ab * (1.0 / d);
                // Into a is from b to a; into b is from a to b.
                Some((-n, n))
            } else {
                None
            }
        }
    }
}

fn check_pressures(net: &PoreNetwork, pressures: &[f64]) -> Result<(), ForceError> {
    if pressures.len() != net.pores.len() {
        return Err(ForceError::PressureCount {
            expected: net.pores.len(),
            got: pressures.len(),
        });
    }
    if let Some((pore, &value)) = pressures.iter().enumerate().find(|(_, p)| !p.is_finite()) {
        return Err(ForceError::NonFinitePressure { pore, value });
    }
    Ok(())
}

/// Resultant of the pore pressures on the six walls: a pore touching wall w pushes
/// p * (area of its face on w) along the wall's outward normal.
fn wall_forces(net: &PoreNetwork, pressures: &[f64]) -> [[f64; 3]; 6] {
    let mut walls = [[0.0; 3]; 6];
    for (pore, &p) in net.pores.iter().zip(pressures) {
        if pore.walls == 0 || p == 0.0 {
            continue;
        }
        let cell_walls: Vec<Wall> = pore.vertices.iter().filter_map(|v| v.as_wall()).collect();
        let real: Vec<[f64; 3]> = pore
            .vertices
            .iter()
            .filter_map(|v| v.sphere_id())
            .filter_map(|id| net.spheres.get(id as usize).map(|s| s.centre))
            .collect();
        for &w in &cell_walls {
            let area = wall_face_area(net, w, &cell_walls, &real);
            let outward = if w.is_upper() { 1.0 } else { -1.0 };
            walls[w.index()][w.axis()] += p * area * outward;
        }
    }
    walls
}

/// Area of a cell's face on wall `w`: the projection onto the wall of the cell's real vertices,
/// extended to the cell's other walls (model.md section 3: prism, two-prism, box corner).
fn wall_face_area(net: &PoreNetwork, w: Wall, walls: &[Wall], real: &[[f64; 3]]) -> f64 {
    let axis = w.axis();
    let plane = |wall: Wall| {
        if wall.is_upper() {
            net.box_max[wall.axis()]
        } else {
            net.box_min[wall.axis()]
        }
    };
    let others: Vec<Wall> = walls.iter().copied().filter(|&o| o != w).collect();
    match (real, others.as_slice()) {
        // Prism: the triangle of the three centres projected along the wall normal.
        ([a, b, c], []) => {
            let (a, b, c) = (Vec3::from(*a), Vec3::from(*b), Vec3::from(*c));
            0.5 * (b - a).cross(&(c - a))[axis].abs()
        }
        // Two walls: trapezoid between A, B and their projections on the other wall.
        ([a, b], [o]) => {
            let oa = o.axis();
            let t = 3 - axis - oa;
            let wo = plane(*o);
            0.5 * ((a[oa] - wo).abs() + (b[oa] - wo).abs()) * (a[t] - b[t]).abs()
        }
        // Box corner: rectangle between A and the two other walls.
        ([a], [o1, o2]) => (a[o1.axis()] - plane(*o1)).abs() * (a[o2.axis()] - plane(*o2)).abs(),
        _ => 0.0,
    }
}

/// Statistics of the force magnitudes over the particles with a non-zero force (thesis Fig. 5.4,
/// Tab. 5.1).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ForceStatistics {
    /// Particles with a non-zero force.
    pub count: u64,
    /// Mean magnitude, N (0 without loaded particles).
    pub mean: f64,
    /// Standard deviation of the magnitude (population, divided by the count), N.
    pub sd: f64,
    /// Largest magnitude, N.
    pub max: f64,
    /// Smallest non-zero magnitude, N.
    pub min: f64,
}

impl ForceStatistics {
    /// Statistics of a 3N force vector `[fx0, fy0, fz0, ...]`.
    pub fn of(forces: &[f64]) -> Self {
        let magnitudes: Vec<f64> = forces
            .chunks_exact(3)
            .map(|f| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt())
            .filter(|&m| m > 0.0)
            .collect();
        if magnitudes.is_empty() {
            return Self::default();
        }
        let n = magnitudes.len() as f64;
        let mean = magnitudes.iter().sum::<f64>() / n;
        let var = magnitudes.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / n;
        Self {
            count: magnitudes.len() as u64,
            mean,
            sd: var.sqrt(),
            max: magnitudes.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            min: magnitudes.iter().copied().fold(f64::INFINITY, f64::min),
        }
    }
}

#[cfg(test)]
mod tests;
