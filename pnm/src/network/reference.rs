//! The first, straightforward network assembly (one pass per stage, every quantity from its
//! own formula), kept for the tests as the reference for the fast path in [`super::build`].

use super::build::{
    centroid, entry_radius_of_facet, finish, min_throat_length, CellLike, Parts, StageTimings,
};
use super::geometry::{cell_solid_volume, cell_volume, facet_geometry, power_centre, Vec3, Vertex};
use super::layout::Layout;
use super::{
    EntryRadiusCounts, NetworkError, Pore, PoreNetwork, Region, Throat, ThroatId, VertexId, Wall,
};
use run_config::NetworkConfig;
use std::time::Instant;

/// Assembles the network from the cells of the triangulation of `lay`'s spheres followed by its
/// six wall spheres.
pub(crate) fn reference_assemble<C: CellLike>(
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
                centre: s.centre.into(),
                radius: s.radius,
            }
        } else {
            lay.walls[(id - n_spheres) as usize]
        }
    };
    let network_id = |id: u32| super::build::network_vertex(id, n_spheres);

    // Pores.
    let t = Instant::now();
    let mut pore_of: Vec<Option<u32>> = vec![None; cells.len()];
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
        let ambient = bl && ids.contains(&(n_spheres + Wall::TOP.index() as u32));
        pore_of[c] = Some(pores.len() as u32);
        pores.push(Pore {
            position: position.into(),
            cell_volume,
            void_volume,
            walls,
            region,
            ambient,
            vertices: ids.map(network_id),
            throats: [None; 4],
        });
    }
    if pores.is_empty() {
        return Err(NetworkError::Empty);
    }
    timings.pores = t.elapsed().as_secs_f64();

    // Throats.
    let t = Instant::now();
    let min_length = min_throat_length(lay, cfg);
    let mut floored_lengths = 0u64;
    let mut throats = Vec::with_capacity(2 * pores.len());
    for (c, cell) in cells.iter().enumerate() {
        let Some(pa) = pore_of[c] else {
            continue;
        };
        let ids = cell.vertex_ids();
        let neighbours = cell.neighbour_ids();
        for j in 0..4 {
            let Some(n) = neighbours[j].map(geometry::CellId::index) else {
                continue;
            };
            let Some(pb) = pore_of[n].filter(|&pb| pb > pa) else {
                continue;
            };
            let facet_ids = [ids[(j + 1) % 4], ids[(j + 2) % 4], ids[(j + 3) % 4]];
            let fv = facet_ids.map(vertex);
            let Some(geom) = facet_geometry(&fv) else {
                continue;
            };
            // Orient the normal out of cell c (away from its vertex opposite the facet).
            let mut normal = if geom.area > 0.0 {
                geom.area_vector * (1.0 / geom.area)
            } else {
                Vec3::zeros()
            };
            let anchor = fv
                .iter()
                .find_map(|x| match *x {
                    Vertex::Sphere { centre, .. } => Some(centre),
                    Vertex::Wall { .. } => None,
                })
                .unwrap_or_else(Vec3::zeros);
            let toward_opposite = match vertex(ids[j]) {
                Vertex::Sphere { centre, .. } => centre - anchor,
                Vertex::Wall { axis, side, .. } => {
                    let mut e = Vec3::zeros();
                    e[axis] = side;
                    e
                }
            };
            if normal.dot(&toward_opposite) > 0.0 {
                normal = -normal;
            }
            let raw_length = (Vec3::from(pores[pb as usize].position)
                - Vec3::from(pores[pa as usize].position))
            .norm();
            let length = if raw_length < min_length {
                floored_lengths += 1;
                min_length
            } else {
                raw_length
            };
            let id = throats.len() as u32;
            pores[pa as usize].throats[j] = ThroatId::new(id);
            let back = cells[n].neighbour_ids();
            if let Some(k) = back
                .iter()
                .position(|&x| x.map(geometry::CellId::index) == Some(c))
            {
                pores[pb as usize].throats[k] = ThroatId::new(id);
            }
            throats.push(Throat {
                pores: [pa, pb],
                walls: geom.walls,
                entry_radius: 0.0,
                facet_area: geom.area,
                void_area: geom.void_area,
                length,
                normal: normal.into(),
                spheres: facet_ids.map(network_id),
                cross_sections: geom.cross_sections,
                contact_lines: geom.contact_lines,
            });
        }
    }
    timings.throats = t.elapsed().as_secs_f64();

    // Entry radii (a pass of their own, counted with the throats).
    let t = Instant::now();
    let mut counts = EntryRadiusCounts::default();
    let to_local = |id: VertexId| -> u32 {
        match (id.sphere_id(), id.as_wall()) {
            (Some(sphere), _) => sphere,
            (None, Some(wall)) => n_spheres + wall.index() as u32,
            (None, None) => unreachable!("a throat vertex is a sphere or a wall"),
        }
    };
    for throat in &mut throats {
        let fv = throat.spheres.map(|id| vertex(to_local(id)));
        let (r, source) = entry_radius_of_facet(&fv, cfg.entry_radius_tolerance);
        throat.entry_radius = r;
        counts.count(source);
    }
    timings.throats += t.elapsed().as_secs_f64();

    Ok(finish(
        lay,
        Parts {
            pores,
            throats,
            hidden,
            min_length,
            floored_lengths,
            degenerate_cells,
            counts,
        },
    ))
}
