//! Assembling pores and throats from the cells of the regular triangulation.

use super::entry_radius::{
    inscribed_radius_one_wall, inscribed_radius_two_walls, EntryRadiusSource, TriangleThroat,
};
use super::geometry::{
    cell_solid_volume, cell_volume, dot, facet_geometry, norm, power_centre, scale, sub, Vertex,
};
use super::layout::{layout, Layout};
use super::{
    EntryRadiusCounts, NetworkError, Pore, PoreNetwork, Region, Throat, FIRST_WALL_ID, NO_THROAT,
    TOP_WALL,
};
use protocol::config::NetworkConfig;
use protocol::packing::Packing;
use serde::Serialize;
use std::time::Instant;

/// Wall-clock seconds of the build stages (reported in `network.json`, never in the binary file:
/// the network itself stays bit-identical between runs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StageTimings {
    /// Layout of spheres, BL and walls.
    pub layout: f64,
    /// Regular triangulation.
    pub triangulate: f64,
    /// Pores: power centres, cell and void volumes.
    pub pores: f64,
    /// Throats: facet geometry, cross-sections, lengths.
    pub throats: f64,
    /// Entry radii (MS-P and inscribed radii).
    pub entry_radii: f64,
    /// Everything.
    pub total: f64,
}

/// What the assembly needs from a triangulation cell.
pub trait CellLike {
    /// Vertex indices into the point list (spheres then the six walls); an index past the
    /// point list is the infinite vertex.
    fn vertex_ids(&self) -> [u32; 4];
    /// Neighbour cell across the facet opposite each vertex (an index past the cells = none).
    fn neighbour_ids(&self) -> [u32; 4];
}

impl CellLike for ([u32; 4], [u32; 4]) {
    fn vertex_ids(&self) -> [u32; 4] {
        self.0
    }
    fn neighbour_ids(&self) -> [u32; 4] {
        self.1
    }
}

impl CellLike for crate::triangulation::Cell {
    fn vertex_ids(&self) -> [u32; 4] {
        self.vertices
    }
    fn neighbour_ids(&self) -> [u32; 4] {
        self.neighbours
    }
}

/// Builds layout, triangulation and network, timing each stage.
pub fn build_timed(
    packing: &Packing,
    cfg: &NetworkConfig,
    bl_source: Option<&Packing>,
) -> Result<(PoreNetwork, StageTimings), NetworkError> {
    let start = Instant::now();
    let lay = layout(packing, bl_source, cfg)?;
    let mut timings = StageTimings {
        layout: start.elapsed().as_secs_f64(),
        ..StageTimings::default()
    };
    let t = Instant::now();
    let mut points: Vec<crate::triangulation::WeightedPoint> = lay
        .spheres
        .iter()
        .map(|s| crate::triangulation::WeightedPoint {
            position: s.centre,
            weight: s.radius * s.radius,
        })
        .collect();
    points.extend(crate::triangulation::wall_spheres(
        lay.box_min,
        lay.box_max,
        cfg.wall_radius_factor,
    ));
    let tri = crate::triangulation::triangulate(&points)
        .map_err(|e| NetworkError::Triangulation(format!("{e:?}")))?;
    timings.triangulate = t.elapsed().as_secs_f64();
    let net = assemble(&lay, &tri.cells, &tri.hidden, cfg, &mut timings)?;
    timings.total = start.elapsed().as_secs_f64();
    Ok((net, timings))
}

/// Assembles the network from the cells of the triangulation of `lay`'s spheres followed by its
/// six wall spheres.
pub fn assemble<C: CellLike>(
    lay: &Layout,
    cells: &[C],
    hidden: &[u32],
    cfg: &NetworkConfig,
    timings: &mut StageTimings,
) -> Result<PoreNetwork, NetworkError> {
    let n_spheres = lay.spheres.len() as u32;
    let n_points = n_spheres + 6;
    let vertex = |id: u32| -> Vertex {
        if id < n_spheres {
            let s = &lay.spheres[id as usize];
            Vertex::Sphere {
                centre: s.centre,
                radius: s.radius,
            }
        } else {
            lay.walls[(id - n_spheres) as usize]
        }
    };
    let network_id = |id: u32| -> u32 {
        if id < n_spheres {
            id
        } else {
            FIRST_WALL_ID + (id - n_spheres)
        }
    };

    // Pores.
    let t = Instant::now();
    let mut pore_of = vec![u32::MAX; cells.len()];
    let mut pores = Vec::with_capacity(cells.len());
    let mut degenerate_cells = 0u64;
    for (c, cell) in cells.iter().enumerate() {
        let ids = cell.vertex_ids();
        if ids.iter().any(|&v| v >= n_points) || ids.iter().all(|&v| v >= n_spheres) {
            continue;
        }
        let v = ids.map(vertex);
        let position = match power_centre(&v) {
            Some(p) => p,
            None => {
                degenerate_cells += 1;
                centroid(&v)
            }
        };
        let cell_volume = cell_volume(&v);
        let void_volume = cell_volume - cell_solid_volume(&v);
        let walls = ids.iter().filter(|&&v| v >= n_spheres).count() as u8;
        let bl = ids
            .iter()
            .any(|&v| v < n_spheres && lay.spheres[v as usize].region == Region::BoundaryLayer);
        let region = if bl {
            Region::BoundaryLayer
        } else {
            Region::Main
        };
        let ambient = bl && ids.contains(&(n_spheres + TOP_WALL));
        pore_of[c] = pores.len() as u32;
        pores.push(Pore {
            position,
            cell_volume,
            void_volume,
            walls,
            region,
            ambient,
            vertices: ids.map(network_id),
            throats: [NO_THROAT; 4],
        });
    }
    if pores.is_empty() {
        return Err(NetworkError::Empty);
    }
    timings.pores = t.elapsed().as_secs_f64();

    // Throats.
    let t = Instant::now();
    let mean_radius = lay.spheres[..lay.main_count]
        .iter()
        .map(|s| s.radius)
        .sum::<f64>()
        / lay.main_count.max(1) as f64;
    let min_length = cfg.min_throat_length_factor * mean_radius;
    let mut floored_lengths = 0u64;
    let mut throats = Vec::with_capacity(2 * pores.len());
    for (c, cell) in cells.iter().enumerate() {
        let pa = pore_of[c];
        if pa == u32::MAX {
            continue;
        }
        let ids = cell.vertex_ids();
        let neighbours = cell.neighbour_ids();
        for j in 0..4 {
            let n = neighbours[j] as usize;
            if n >= cells.len() {
                continue;
            }
            let pb = pore_of[n];
            if pb == u32::MAX || pb <= pa {
                continue;
            }
            let facet_ids = [ids[(j + 1) % 4], ids[(j + 2) % 4], ids[(j + 3) % 4]];
            let fv = facet_ids.map(vertex);
            let Some(geom) = facet_geometry(&fv) else {
                continue;
            };
            // Orient the normal out of cell c (away from its vertex opposite the facet).
            let mut normal = if geom.area > 0.0 {
                scale(geom.area_vector, 1.0 / geom.area)
            } else {
                [0.0; 3]
            };
            let anchor = fv
                .iter()
                .find_map(|x| match *x {
                    Vertex::Sphere { centre, .. } => Some(centre),
                    Vertex::Wall { .. } => None,
                })
                .unwrap_or([0.0; 3]);
            let toward_opposite = match vertex(ids[j]) {
                Vertex::Sphere { centre, .. } => sub(centre, anchor),
                Vertex::Wall { axis, side, .. } => {
                    let mut e = [0.0; 3];
                    e[axis] = side;
                    e
                }
            };
            if dot(normal, toward_opposite) > 0.0 {
                normal = scale(normal, -1.0);
            }
            let raw_length = norm(sub(
                pores[pb as usize].position,
                pores[pa as usize].position,
            ));
            let length = if raw_length < min_length {
                floored_lengths += 1;
                min_length
            } else {
                raw_length
            };
            let id = throats.len() as u32;
            pores[pa as usize].throats[j] = id;
            let back = cells[n].neighbour_ids();
            if let Some(k) = back.iter().position(|&x| x as usize == c) {
                pores[pb as usize].throats[k] = id;
            }
            throats.push(Throat {
                pores: [pa, pb],
                walls: geom.walls,
                entry_radius: 0.0,
                facet_area: geom.area,
                void_area: geom.void_area,
                length,
                normal,
                spheres: facet_ids.map(network_id),
                cross_sections: geom.cross_sections,
                contact_lines: geom.contact_lines,
            });
        }
    }
    timings.throats = t.elapsed().as_secs_f64();

    // Entry radii.
    let t = Instant::now();
    let mut counts = EntryRadiusCounts::default();
    let to_local = |id: u32| -> u32 {
        if id >= FIRST_WALL_ID {
            n_spheres + (id - FIRST_WALL_ID)
        } else {
            id
        }
    };
    for throat in &mut throats {
        let fv = throat.spheres.map(|id| vertex(to_local(id)));
        let (r, source) = entry_radius_of_facet(&fv, cfg.entry_radius_tolerance);
        throat.entry_radius = r;
        match source {
            EntryRadiusSource::Root => counts.root += 1,
            EntryRadiusSource::LowerBound => counts.lower_bound += 1,
            EntryRadiusSource::UpperBound => counts.upper_bound += 1,
            EntryRadiusSource::Inscribed => counts.inscribed += 1,
        }
    }
    timings.entry_radii = t.elapsed().as_secs_f64();

    let mut hidden_spheres = hidden.to_vec();
    hidden_spheres.sort_unstable();
    Ok(PoreNetwork {
        pores,
        throats,
        spheres: lay.spheres.clone(),
        main_sphere_count: lay.main_count as u32,
        box_min: lay.box_min,
        box_max: lay.box_max,
        aggregate_bottom: lay.aggregate_bottom,
        aggregate_height: lay.aggregate_height,
        boundary_layer_thickness: lay.bl_thickness,
        hidden_spheres,
        min_throat_length: min_length,
        floored_lengths,
        degenerate_cells,
        entry_radius_counts: counts,
    })
}

/// Centroid of the real vertices projected onto the cell's wall planes (fallback position).
fn centroid(v: &[Vertex; 4]) -> [f64; 3] {
    let mut c = [0.0; 3];
    let mut n: f64 = 0.0;
    for x in v {
        if let Vertex::Sphere { centre, .. } = *x {
            c = super::geometry::add(c, centre);
            n += 1.0;
        }
    }
    let mut c = scale(c, 1.0 / n.max(1.0));
    for x in v {
        if let Vertex::Wall { axis, plane, .. } = *x {
            c[axis] = plane;
        }
    }
    c
}

/// Entry radius of a facet: MS-P for three real spheres, inscribed radius with walls.
pub fn entry_radius_of_facet(fv: &[Vertex; 3], tol: f64) -> (f64, EntryRadiusSource) {
    let mut spheres = [([0.0; 3], 0.0); 3];
    let mut walls = [(0usize, 0.0, 0.0); 3];
    let (mut ns, mut nw) = (0, 0);
    for x in fv {
        match *x {
            Vertex::Sphere { centre, radius } => {
                spheres[ns] = (centre, radius);
                ns += 1;
            }
            Vertex::Wall { axis, plane, side } => {
                walls[nw] = (axis, plane, side);
                nw += 1;
            }
        }
    }
    let dist = |p: [f64; 3], (axis, plane, side): (usize, f64, f64)| side * (plane - p[axis]);
    match nw {
        0 => TriangleThroat::from_centres(
            [spheres[0].0, spheres[1].0, spheres[2].0],
            [spheres[0].1, spheres[1].1, spheres[2].1],
        )
        .entry_radius(tol),
        1 => {
            let w = walls[0];
            let (a, b) = (spheres[0], spheres[1]);
            let ab = sub(b.0, a.0);
            let mut along = ab;
            along[w.0] = 0.0;
            let r =
                inscribed_radius_one_wall([a.1, b.1], [dist(a.0, w), dist(b.0, w)], norm(along));
            (r, EntryRadiusSource::Inscribed)
        }
        _ => {
            let a = spheres[0];
            let r = inscribed_radius_two_walls(a.1, [dist(a.0, walls[0]), dist(a.0, walls[1])]);
            (r, EntryRadiusSource::Inscribed)
        }
    }
}
