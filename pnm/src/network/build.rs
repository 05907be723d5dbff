//! Assembling pores and throats from the cells of the regular triangulation.

use super::entry_radius::{
    inscribed_radius_one_wall, inscribed_radius_two_walls, EntryRadiusSource, TriangleThroat,
};
use super::geometry::{
    cell_solid_volume, cell_volume, facet_geometry, interior_facet_geometry, power_centre,
    tetrahedron_volumes, FacetGeometry, Vec3, Vertex,
};
use super::layout::{layout, Layout};
use super::{
    EntryRadiusCounts, NetworkError, Pore, PoreNetwork, Region, Throat, ThroatId, VertexId, Wall,
};
use geometry::CellId;
use protocol::packing::Packing;
use run_config::NetworkConfig;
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
    /// Throats: facet geometry, cross-sections, lengths and entry radii (one pass over the
    /// facets: the MS-P solve reuses the facet's edges and angles).
    pub throats: f64,
    /// The plan (which cells are pores, which facets throats; memory access only), part of
    /// `throats`.
    pub plan: f64,
    /// The file's tail and the statistics' summaries after the throats (streamed build only).
    pub statistics: f64,
    /// Everything.
    pub total: f64,
}

/// What the assembly needs from a triangulation cell.
pub trait CellLike {
    /// Vertex indices into the point list (spheres then the six walls); an index past the
    /// point list is the infinite vertex.
    fn vertex_ids(&self) -> [u32; 4];
    /// Neighbour cell across the facet opposite each vertex (`None` on the hull).
    fn neighbour_ids(&self) -> [Option<CellId>; 4];
}

impl CellLike for ([u32; 4], [Option<CellId>; 4]) {
    fn vertex_ids(&self) -> [u32; 4] {
        self.0
    }
    fn neighbour_ids(&self) -> [Option<CellId>; 4] {
        self.1
    }
}

impl CellLike for geometry::Cell {
    fn vertex_ids(&self) -> [u32; 4] {
        self.vertices
    }
    fn neighbour_ids(&self) -> [Option<CellId>; 4] {
        self.neighbours
    }
}

/// Builds layout, triangulation and network, timing each stage, on [`default_threads`]
/// threads for the network stages (the triangulation is sequential).
pub fn build_timed(
    packing: &Packing,
    cfg: &NetworkConfig,
    bl_source: Option<&Packing>,
) -> Result<(PoreNetwork, StageTimings), NetworkError> {
    build_timed_with_threads(packing, cfg, bl_source, default_threads())
}

/// [`build_timed`] with the network stages on `threads` threads (the result is bit-identical for
/// every count).
pub fn build_timed_with_threads(
    packing: &Packing,
    cfg: &NetworkConfig,
    bl_source: Option<&Packing>,
    threads: usize,
) -> Result<(PoreNetwork, StageTimings), NetworkError> {
    let start = Instant::now();
    let (lay, tri, mut timings) = layout_and_triangulate(packing, cfg, bl_source)?;
    let net = assemble_with_threads(&lay, &tri.cells, &tri.hidden, cfg, &mut timings, threads)?;
    timings.total = start.elapsed().as_secs_f64();
    Ok((net, timings))
}

/// The first stages of every build: the layout of `packing` (with its boundary layer) and its
/// triangulation, with their times in a fresh [`StageTimings`].
pub(super) fn layout_and_triangulate(
    packing: &Packing,
    cfg: &NetworkConfig,
    bl_source: Option<&Packing>,
) -> Result<(Layout, geometry::Triangulation, StageTimings), NetworkError> {
    let start = Instant::now();
    let lay = layout(packing, bl_source, cfg)?;
    let mut timings = StageTimings {
        layout: start.elapsed().as_secs_f64(),
        ..StageTimings::default()
    };
    let t = Instant::now();
    let tri = triangulate_layout(&lay, cfg)?;
    timings.triangulate = t.elapsed().as_secs_f64();
    Ok((lay, tri, timings))
}

/// The regular triangulation of the layout's spheres followed by its six wall spheres (the
/// input [`assemble`] expects).
pub fn triangulate_layout(
    lay: &Layout,
    cfg: &NetworkConfig,
) -> Result<geometry::Triangulation, NetworkError> {
    Ok(geometry::triangulate(&layout_points(lay, cfg))?)
}

/// The weighted points of the layout's spheres (weight r^2) followed by its six wall spheres:
/// the triangulation input of the build and of `network::update`, which must be the same.
pub(crate) fn layout_points(lay: &Layout, cfg: &NetworkConfig) -> Vec<geometry::WeightedPoint> {
    let mut points: Vec<geometry::WeightedPoint> = lay
        .spheres
        .iter()
        .map(|s| geometry::WeightedPoint {
            position: s.centre,
            weight: s.radius * s.radius,
        })
        .collect();
    points.extend(geometry::wall_spheres(
        lay.box_min,
        lay.box_max,
        cfg.wall_radius_factor,
    ));
    points
}

/// Threads the build uses by default: at most two (the machine class of the project), fewer if
/// the system has fewer. The result does not depend on it (bit-identical, tested).
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get().min(2))
}

/// Assembles the network from the cells of the triangulation of `lay`'s spheres followed by its
/// six wall spheres, on one thread (see [`assemble_with_threads`]).
pub fn assemble<C: CellLike + Sync>(
    lay: &Layout,
    cells: &[C],
    hidden: &[u32],
    cfg: &NetworkConfig,
    timings: &mut StageTimings,
) -> Result<PoreNetwork, NetworkError> {
    assemble_with_threads(lay, cells, hidden, cfg, timings, 1)
}

/// Read-only inputs of the assembly stages (also the kernels of the incremental update,
/// `update.rs`, so both compute every pore and throat the same way).
pub(crate) struct Ctx<'a> {
    lay: &'a Layout,
    /// Centre and radius of each sphere (compact copy of `lay.spheres`).
    balls: Vec<(Vec3, f64)>,
    /// Whether each sphere is in the boundary layer (one byte each: stays in cache).
    boundary_layer: Vec<bool>,
    n_spheres: u32,
    /// When the kernels are given sphere ranks rather than input ids ([`Ctx::ranked`]): the
    /// input id of each rank (`balls` and `boundary_layer` are then in rank order).
    input_ids: Option<&'a [u32]>,
}

impl<'a> Ctx<'a> {
    /// The inputs for the spheres and walls of `lay`.
    pub(crate) fn new(lay: &'a Layout) -> Self {
        let n_spheres = lay.spheres.len() as u32;
        Ctx {
            lay,
            balls: lay
                .spheres
                .iter()
                .map(|s| (Vec3::from(s.centre), s.radius))
                .collect(),
            boundary_layer: lay
                .spheres
                .iter()
                .map(|s| s.region == Region::BoundaryLayer)
                .collect(),
            n_spheres,
            input_ids: None,
        }
    }

    /// The inputs for kernels given sphere `k` of the triangulation input as its rank `r`,
    /// `input_ids[r] = k` (walls keep their ids): the plan's order, in which the passes meet
    /// the spheres, so that their loads hit the cache (the input order of a packing can be
    /// random). The kernels see the same values, so every pore and throat is the same.
    pub(crate) fn ranked(lay: &'a Layout, input_ids: &'a [u32]) -> Self {
        let sphere = |r: &u32| &lay.spheres[*r as usize];
        Ctx {
            lay,
            balls: input_ids
                .iter()
                .map(|r| (Vec3::from(sphere(r).centre), sphere(r).radius))
                .collect(),
            boundary_layer: input_ids
                .iter()
                .map(|r| sphere(r).region == Region::BoundaryLayer)
                .collect(),
            n_spheres: lay.spheres.len() as u32,
            input_ids: Some(input_ids),
        }
    }

    fn vertex(&self, id: u32) -> Vertex {
        if id < self.n_spheres {
            let (centre, radius) = self.balls[id as usize];
            Vertex::Sphere { centre, radius }
        } else {
            self.lay.walls[(id - self.n_spheres) as usize]
        }
    }

    /// The network's ids of points `ids` of the triangulation input: a plain loop, as
    /// `[T; N]::map` was not inlined here (~0.3 s of CPU at 1e6 spheres).
    #[inline]
    fn network_ids<const N: usize>(&self, ids: [u32; N]) -> [VertexId; N] {
        let mut out = [VertexId::sphere(0); N];
        for (v, &id) in out.iter_mut().zip(&ids) {
            *v = self.network_id(id);
        }
        out
    }

    /// The network's id of point `id` of the triangulation input (spheres, then the walls).
    #[inline]
    fn network_id(&self, id: u32) -> VertexId {
        let id = match self.input_ids {
            Some(input) if id < self.n_spheres => input[id as usize],
            _ => id,
        };
        network_vertex(id, self.n_spheres)
    }

    /// The pore of a cell, `None` for a cell with the infinite vertex or without a real sphere.
    /// The flag tells whether the power centre was degenerate (centroid used).
    pub(crate) fn pore(&self, ids: [u32; 4], balls: &[(Vec3, f64); 4]) -> Option<(Pore, bool)> {
        is_pore_cell(ids, self.n_spheres).then(|| self.cell_pore(ids, balls))
    }

    /// The pore of a cell that [`is_pore_cell`], with the flag of [`Ctx::pore`].
    fn cell_pore(&self, ids: [u32; 4], balls: &[(Vec3, f64); 4]) -> (Pore, bool) {
        let n_spheres = self.n_spheres;
        let v = ids.map(|id| self.vertex(id));
        let (position, degenerate) = match power_centre(&v) {
            Some(p) => (p, false),
            None => (centroid(&v), true),
        };
        let (cell_volume, solid_volume) = if ids.iter().all(|&id| id < n_spheres) {
            tetrahedron_volumes(&balls.map(|x| x.0), &balls.map(|x| x.1))
        } else {
            (cell_volume(&v), cell_solid_volume(&v))
        };
        let walls = ids.iter().filter(|&&v| v >= n_spheres).count() as u8;
        let bl = ids
            .iter()
            .any(|&v| v < n_spheres && self.boundary_layer[v as usize]);
        let region = if bl {
            Region::BoundaryLayer
        } else {
            Region::Main
        };
        let ambient = bl && ids.contains(&(n_spheres + Wall::TOP.index() as u32));
        (
            Pore {
                position: position.into(),
                cell_volume,
                void_volume: cell_volume - solid_volume,
                walls,
                region,
                ambient,
                vertices: self.network_ids(ids),
                throats: [None; 4],
            },
            degenerate,
        )
    }

    /// The cell's vertex balls (centre, radius; zero for walls).
    #[inline]
    pub(crate) fn balls_of(&self, ids: [u32; 4]) -> [(Vec3, f64); 4] {
        // A plain loop: `[T; 4]::map` was not inlined here (8 % of the streamed build's
        // samples at 1e6 spheres, in a call per vertex).
        let mut balls = [(Vec3::zeros(), 0.0); 4];
        for (ball, &id) in balls.iter_mut().zip(&ids) {
            if id < self.n_spheres {
                *ball = self.balls[id as usize];
            }
        }
        balls
    }

    /// The throat across facet `j` of a cell with vertices `ids` (and their `balls`), between
    /// pores `pa` (this cell) and `pb` at `pos_a`, `pos_b`: geometry, oriented normal, length
    /// and entry radius.
    pub(crate) fn throat(
        &self,
        ids: [u32; 4],
        balls: &[(Vec3, f64); 4],
        j: usize,
        pores: (u32, u32),
        positions: (Vec3, Vec3),
        cfg: &NetworkConfig,
    ) -> (Throat, EntryRadiusSource) {
        self.throat_after(ids, balls, j, pores, positions, cfg, None)
    }

    /// [`Ctx::throat`] for the network update, given how the facet's MS-P solve ended before
    /// the spheres moved ([`TriangleThroat::entry_radius_after`]; the same result).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn throat_after(
        &self,
        ids: [u32; 4],
        balls: &[(Vec3, f64); 4],
        j: usize,
        (pa, pb): (u32, u32),
        (pos_a, pos_b): (Vec3, Vec3),
        cfg: &NetworkConfig,
        previous: Option<EntryRadiusSource>,
    ) -> (Throat, EntryRadiusSource) {
        let facet = [(j + 1) % 4, (j + 2) % 4, (j + 3) % 4];
        let facet_ids = facet.map(|v| ids[v]);
        let (geom, anchor, entry) = if facet_ids.iter().all(|&id| id < self.n_spheres) {
            // Interior facet: geometry and MS-P share the edges and angles.
            let b = facet.map(|v| balls[v]);
            let (centres, radii) = (b.map(|x| x.0), b.map(|x| x.1));
            let (geom, edges) = interior_facet_geometry(&centres, radii);
            let throat = TriangleThroat { radii, edges };
            let tol = cfg.entry_radius_tolerance;
            let entry = match previous {
                None => throat.entry_radius_with_angles(geom.angles, geom.area, tol),
                Some(p) => throat.entry_radius_after(geom.angles, geom.area, tol, p),
            };
            (geom, centres[0], entry)
        } else {
            let fv = facet_ids.map(|id| self.vertex(id));
            // Callers pass throat facets only (see `is_throat_facet`).
            let geom = facet_geometry(&fv).unwrap_or(FacetGeometry {
                area_vector: Vec3::zeros(),
                area: 0.0,
                angles: [0.0; 3],
                cross_sections: [0.0; 3],
                contact_lines: [0.0; 3],
                void_area: 0.0,
                walls: 3,
            });
            let anchor = fv
                .iter()
                .find_map(|x| match *x {
                    Vertex::Sphere { centre, .. } => Some(centre),
                    Vertex::Wall { .. } => None,
                })
                .unwrap_or_else(Vec3::zeros);
            let entry = entry_radius_of_facet(&fv, cfg.entry_radius_tolerance);
            (geom, anchor, entry)
        };
        // Orient the normal out of the cell (away from its vertex opposite the facet).
        let mut normal = if geom.area > 0.0 {
            geom.area_vector * (1.0 / geom.area)
        } else {
            Vec3::zeros()
        };
        let toward_opposite = match self.vertex(ids[j]) {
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
        let length = (pos_b - pos_a).norm();
        (
            Throat {
                pores: [pa, pb],
                walls: geom.walls,
                entry_radius: entry.0,
                facet_area: geom.area,
                void_area: geom.void_area,
                length,
                normal: normal.into(),
                spheres: self.network_ids(facet_ids),
                cross_sections: geom.cross_sections,
                contact_lines: geom.contact_lines,
            },
            entry.1,
        )
    }
}

/// The network's id of point `id` of the triangulation input: spheres `0..n_spheres`, then the
/// six walls in [`Wall::ALL`] order.
pub(crate) fn network_vertex(id: u32, n_spheres: u32) -> VertexId {
    if id < n_spheres {
        VertexId::sphere(id)
    } else {
        // Cells with the infinite vertex (`id >= n_spheres + 6`) never become pores.
        VertexId::wall(Wall::ALL[(id - n_spheres) as usize])
    }
}

/// Whether the facet with these vertex ids is a throat: not three walls, and not two walls of one
/// axis (a box one sphere thick, no area in the wall limit) - exactly where [`facet_geometry`]
/// gives `None`.
pub(crate) fn is_throat_facet(facet_ids: [u32; 3], n_spheres: u32) -> bool {
    // The axes of the facet's wall vertices, the first `n` entries.
    let mut axes = [0; 3];
    let mut n = 0;
    for &id in &facet_ids {
        if id >= n_spheres {
            axes[n] = (id - n_spheres) / 2;
            n += 1;
        }
    }
    match n {
        0 | 1 => true,
        2 => axes[0] != axes[1],
        _ => false,
    }
}

/// Cells or throats per gather block: the loads of a block are issued before its arithmetic.
const BLOCK: usize = 32;

/// Pores or throats per thread and round of the pore and throat passes: a round's pores or
/// throats (and their encoded bytes when they go to a file) are all that is held besides the
/// plan, ~16 MB per thread, instead of every throat (1.7 GB at 1e6 spheres).
pub(crate) const CHUNK: usize = 1 << 16;

/// `pore_of` a cell that is no pore (a cell with the infinite vertex or only walls). A named
/// sentinel rather than an `Option`: the table has one entry per cell (6.5e6 at 1e6 spheres)
/// and `Option<u32>` would double it; pore ids stay below it (`u32` throat and pore ids).
pub(crate) const NO_PORE: u32 = u32::MAX;

/// Whether a cell with these vertex ids (triangulation input indices; `n_spheres` spheres, then
/// the six walls, then the infinite vertex) is a pore: no infinite vertex and at least one
/// real sphere.
pub(crate) fn is_pore_cell(ids: [u32; 4], n_spheres: u32) -> bool {
    let n_points = n_spheres + 6;
    !(ids.iter().any(|&v| v >= n_points) || ids.iter().all(|&v| v >= n_spheres))
}

/// One throat to build: the facet of its lower pore's cell (opposite vertex `facet`) and the
/// two pores.
#[derive(Clone, Copy, Debug, PartialEq)]
struct PlannedThroat {
    pores: (u32, u32),
    facet: u8,
}

/// What the pore and throat passes need from the triangulation, so that it can be dropped
/// before them: which cells are pores (their vertex ids, in cell order), each pore's throat
/// slots, and the throats to build in id order (ids as in a single loop over the cells, each
/// throat seen from its lower pore).
#[cfg_attr(test, derive(Debug, PartialEq))]
pub(crate) struct Plan {
    /// Vertex ids of each pore's cell: spheres by their rank in `spheres`, walls by their
    /// triangulation input index.
    vertices: Vec<[u32; 4]>,
    /// The triangulation input index of each sphere rank: spheres ranked as the pores meet
    /// them first (see [`Ctx::ranked`]).
    spheres: Vec<u32>,
    /// Throat across the facet opposite each vertex of each pore.
    slots: Vec<[Option<ThroatId>; 4]>,
    /// The throats, in id order.
    throats: Vec<PlannedThroat>,
}

impl Plan {
    /// The plan of the cells of a triangulation of `n_spheres` spheres followed by the six
    /// walls: memory access only, with the neighbours' loads gathered per block so their cache
    /// misses overlap. After the pore of each cell, the pores' vertex ids and sphere ranks and
    /// the throats and slots are two independent sequential passes, run side by side when
    /// `threads > 1` (the same result: each pass is the same loop either way).
    pub(crate) fn new<C: CellLike + Sync>(cells: &[C], n_spheres: u32, threads: usize) -> Self {
        let mut pore_of = vec![NO_PORE; cells.len()];
        let mut n_pores = 0u32;
        for (c, cell) in cells.iter().enumerate() {
            if is_pore_cell(cell.vertex_ids(), n_spheres) {
                pore_of[c] = n_pores;
                n_pores += 1;
            }
        }
        let parts = balanced_parts(cells, &pore_of, threads.max(1));
        // The first pore of each part, or after it if it has none (pores are numbered in
        // cell order).
        let first_pores: Vec<u32> = parts
            .iter()
            .map(|r| {
                pore_of[r.start..]
                    .iter()
                    .find(|&&p| p != NO_PORE)
                    .map_or(n_pores, |&p| p)
            })
            .collect();
        let pore_of = &pore_of;
        let ((vertices, spheres), (slots, throats)) = side_by_side(
            threads > 1,
            || ranked_vertices(cells, pore_of, n_spheres, n_pores as usize),
            || planned_throats(cells, pore_of, n_spheres, &parts, &first_pores),
        );
        Plan {
            vertices,
            spheres,
            slots,
            throats,
        }
    }

    /// Number of pores.
    pub(crate) fn pores(&self) -> usize {
        self.vertices.len()
    }

    /// Number of throats.
    pub(crate) fn throats(&self) -> usize {
        self.throats.len()
    }
}

/// Cells of the plan's parts sampled to balance them: every `PLAN_SAMPLE`-th.
const PLAN_SAMPLE: usize = 16;
/// Planning work of a pore and of each throat it owns, in the same (arbitrary) unit: measured
/// at 1e6 spheres, ~0.095 us per pore (its gathers) and ~0.06 us per owned throat.
const PORE_WORK: u64 = 3;
const OWNED_THROAT_WORK: u64 = 2;

/// The cells split into `parts` contiguous ranges of whole gather blocks with about the same
/// planning work. A throat belongs to its lower pore, and a cell's neighbours can be anywhere
/// in the cell order, so the first cells own most throats (70 % in the first half at 1e6
/// spheres): the work is estimated from a sample of the cells. Only the speed depends on the
/// split (the plan is the same for any split, tested).
fn balanced_parts<C: CellLike>(
    cells: &[C],
    pore_of: &[u32],
    parts: usize,
) -> Vec<std::ops::Range<usize>> {
    let blocks = cells.len().div_ceil(BLOCK);
    if parts <= 1 || blocks < parts {
        return split_ranges(blocks, parts)
            .into_iter()
            .map(|r| (r.start * BLOCK)..(r.end * BLOCK).min(cells.len()))
            .collect();
    }
    // Estimated work before each sampled cell.
    let mut before = Vec::with_capacity(cells.len() / PLAN_SAMPLE + 1);
    let mut work = 0u64;
    for c in (0..cells.len()).step_by(PLAN_SAMPLE) {
        before.push(work);
        let pa = pore_of[c];
        if pa != NO_PORE {
            let owned = cells[c]
                .neighbour_ids()
                .iter()
                .flatten()
                .filter(|n| {
                    let pb = pore_of[n.index()];
                    pb != NO_PORE && pb > pa
                })
                .count() as u64;
            work += PORE_WORK + OWNED_THROAT_WORK * owned;
        }
    }
    let mut bounds = vec![0];
    for k in 1..parts {
        let target = work * k as u64 / parts as u64;
        let sample = before.partition_point(|&w| w < target);
        let block = (sample * PLAN_SAMPLE).div_ceil(BLOCK).min(blocks);
        bounds.push(block.max(bounds[k - 1]));
    }
    bounds.push(blocks);
    bounds
        .windows(2)
        .map(|w| (w[0] * BLOCK)..(w[1] * BLOCK).min(cells.len()))
        .collect()
}

/// The vertex ids of each pore's cell (`pore_of`: the pore of each cell, `n_pores` of them),
/// spheres by their rank, and the triangulation input index of each rank: spheres ranked in
/// the order the pores meet them first.
fn ranked_vertices<C: CellLike>(
    cells: &[C],
    pore_of: &[u32],
    n_spheres: u32,
    n_pores: usize,
) -> (Vec<[u32; 4]>, Vec<u32>) {
    let mut vertices = Vec::with_capacity(n_pores);
    // Sphere ranks in order of first use (`NO_PORE`: not met yet).
    let mut rank = vec![NO_PORE; n_spheres as usize];
    let mut spheres = Vec::with_capacity(n_spheres as usize);
    for (cell, &pore) in cells.iter().zip(pore_of) {
        if pore == NO_PORE {
            continue;
        }
        let mut ids = cell.vertex_ids();
        for id in &mut ids {
            if *id < n_spheres {
                let r = &mut rank[*id as usize];
                if *r == NO_PORE {
                    *r = spheres.len() as u32;
                    spheres.push(*id);
                }
                *id = *r;
            }
        }
        vertices.push(ids);
    }
    (vertices, spheres)
}

/// Each pore's throat slots and the throats in id order (ids as in a single loop over the
/// cells, each throat seen from its lower pore; `pore_of` as in [`ranked_vertices`]), planned
/// per part of the cells (`parts`, whose first pores are `first_pores`), each part on its own
/// thread when there are several. A part numbers its throats from 0 and writes the slots of its
/// own pores; the slots of later pores that its throats fill (their other side) are written
/// after the parts are joined, when each part's first throat id is known: the same slots and
/// throats as one loop over all cells.
fn planned_throats<C: CellLike + Sync>(
    cells: &[C],
    pore_of: &[u32],
    n_spheres: u32,
    parts: &[std::ops::Range<usize>],
    first_pores: &[u32],
) -> (Vec<[Option<ThroatId>; 4]>, Vec<PlannedThroat>) {
    let n_pores = pore_of.iter().filter(|&&p| p != NO_PORE).count();
    let mut slots = vec![[None; 4]; n_pores];
    // The slots of each part's pores.
    let mut own = Vec::with_capacity(parts.len());
    let mut rest = slots.as_mut_slice();
    for (k, _) in parts.iter().enumerate() {
        let end = first_pores.get(k + 1).map_or(n_pores, |&p| p as usize);
        let start = first_pores[k] as usize;
        let (mine, later) = rest.split_at_mut(end - start);
        own.push(mine);
        rest = later;
    }
    let jobs: Vec<_> = parts
        .iter()
        .zip(first_pores)
        .zip(own)
        .map(|((range, &first), own)| (range.clone(), first, own))
        .collect();
    let planned = map_parallel(jobs, |(range, first, own)| {
        plan_part(cells, pore_of, n_spheres, range, first, own)
    });
    let mut throats: Vec<PlannedThroat> =
        Vec::with_capacity(planned.iter().map(|p| p.0.len()).sum());
    let mut later_slots = Vec::new();
    for (k, (part_throats, later)) in planned.into_iter().enumerate() {
        let offset = throats.len() as u32;
        if offset > 0 {
            let start = first_pores[k] as usize;
            let end = first_pores.get(k + 1).map_or(n_pores, |&p| p as usize);
            for slot in slots[start..end].iter_mut().flatten().flatten() {
                *slot = ThroatId::new(slot.index() as u32 + offset).unwrap_or(*slot);
            }
        }
        later_slots.extend(
            later
                .into_iter()
                .map(|(pore, k, id)| (pore, k, id + offset)),
        );
        throats.extend_from_slice(&part_throats);
    }
    for (pore, k, id) in later_slots {
        slots[pore as usize][k as usize] = ThroatId::new(id);
    }
    (slots, throats)
}

/// The throats of the cells in `range` (ids from 0) and the slots of their pores, the pores
/// from `first` on whose slots are `own`; the slots of later pores they fill come back as
/// (pore, slot, throat id).
#[allow(clippy::type_complexity)]
fn plan_part<C: CellLike>(
    cells: &[C],
    pore_of: &[u32],
    n_spheres: u32,
    range: std::ops::Range<usize>,
    first: u32,
    own: &mut [[Option<ThroatId>; 4]],
) -> (Vec<PlannedThroat>, Vec<(u32, u8, u32)>) {
    let end = first as usize + own.len();
    // Each throat fills two of the 4 slots per pore: at most 2 per pore.
    let mut throats: Vec<PlannedThroat> = Vec::with_capacity(2 * own.len());
    let mut later = Vec::new();
    let mut owned: Vec<(CellId, u32, u32)> = Vec::with_capacity(4 * BLOCK);
    let cells_of_part = &cells[range.clone()];
    for (b, block) in cells_of_part.chunks(BLOCK).enumerate() {
        let first_cell = range.start + b * BLOCK;
        // Gather the neighbours' pores (independent loads: the misses overlap).
        let mut neighbour_pore = [[NO_PORE; 4]; BLOCK];
        for (k, cell) in block.iter().enumerate() {
            for (j, n) in cell.neighbour_ids().into_iter().enumerate() {
                if let Some(n) = n {
                    neighbour_pore[k][j] = pore_of[n.index()];
                }
            }
        }
        // The throats this block owns (seen from their lower pore), in cell order.
        owned.clear();
        for (k, cell) in block.iter().enumerate() {
            let c = first_cell + k;
            let pa = pore_of[c];
            if pa == NO_PORE {
                continue;
            }
            let ids = cell.vertex_ids();
            let neighbours = cell.neighbour_ids();
            for j in 0..4 {
                let pb = neighbour_pore[k][j];
                let Some(n) = neighbours[j] else {
                    continue;
                };
                if pb == NO_PORE || pb <= pa {
                    continue;
                }
                let facet_ids = [ids[(j + 1) % 4], ids[(j + 2) % 4], ids[(j + 3) % 4]];
                if !is_throat_facet(facet_ids, n_spheres) {
                    continue;
                }
                let id = throats.len() as u32;
                own[(pa - first) as usize][j] = ThroatId::new(id);
                owned.push((n, c as u32, id));
                throats.push(PlannedThroat {
                    pores: (pa, pb),
                    facet: j as u8,
                });
            }
        }
        // The other pore's side: which of the neighbour's facets faces this cell.
        let mut back = [[None; 4]; 4 * BLOCK];
        for (slot, &(n, _, _)) in back.iter_mut().zip(&owned) {
            *slot = cells[n.index()].neighbour_ids();
        }
        for (nb, &(n, c, id)) in back.iter().zip(&owned) {
            if let Some(k) = nb.iter().position(|&x| x == CellId::new(c)) {
                let pb = pore_of[n.index()];
                if (pb as usize) < end {
                    own[(pb - first) as usize][k] = ThroatId::new(id);
                } else {
                    later.push((pb, k as u8, id));
                }
            }
        }
    }
    (throats, later)
}

/// A run of consecutive pores or throats, with their bytes in the network file when the sink
/// [`Sink::encodes`]. The passes reuse their chunks from round to round (`in_rounds`), so the
/// vectors keep their capacity and their pages.
pub(crate) struct Chunk<T> {
    /// The items, in id order.
    pub items: Vec<T>,
    /// Their encoding (empty unless the sink encodes).
    pub encoded: Vec<u8>,
}

impl<T> Default for Chunk<T> {
    fn default() -> Self {
        Chunk {
            items: Vec::new(),
            encoded: Vec::new(),
        }
    }
}

/// Where the assembly puts the pores and then the throats, chunk by chunk in id order: a
/// network in memory ([`Collect`]) or the network file (`network::stream`).
pub(crate) trait Sink {
    /// Whether the chunks are to be encoded for the network file (done on the worker
    /// threads).
    fn encodes(&self) -> bool;
    /// The numbers of pores and throats, before the first chunk.
    fn begin(&mut self, pores: usize, throats: usize) -> Result<(), NetworkError>;
    /// The next pores (with their throat slots).
    fn pores(&mut self, chunk: &Chunk<Pore>) -> Result<(), NetworkError>;
    /// The next throats.
    fn throats(&mut self, chunk: &Chunk<Throat>) -> Result<(), NetworkError>;
}

/// The sink of the network in memory: every pore and throat kept (reserved exactly, so the
/// vectors never reallocate).
#[derive(Default)]
pub(crate) struct Collect {
    pub pores: Vec<Pore>,
    pub throats: Vec<Throat>,
}

impl Sink for Collect {
    fn encodes(&self) -> bool {
        false
    }
    fn begin(&mut self, pores: usize, throats: usize) -> Result<(), NetworkError> {
        self.pores.reserve_exact(pores);
        self.throats.reserve_exact(throats);
        Ok(())
    }
    fn pores(&mut self, chunk: &Chunk<Pore>) -> Result<(), NetworkError> {
        self.pores.extend_from_slice(&chunk.items);
        Ok(())
    }
    fn throats(&mut self, chunk: &Chunk<Throat>) -> Result<(), NetworkError> {
        self.throats.extend_from_slice(&chunk.items);
        Ok(())
    }
}

/// What the assembly counted besides its pores and throats.
pub(crate) struct Tally {
    pub min_length: f64,
    pub floored_lengths: u64,
    pub degenerate_cells: u64,
    pub counts: EntryRadiusCounts,
}

/// Contiguous ranges splitting `0..n` into `parts` nearly equal pieces.
pub(crate) fn split_ranges(n: usize, parts: usize) -> Vec<std::ops::Range<usize>> {
    let parts = parts.max(1);
    (0..parts)
        .map(|k| (k * n / parts)..((k + 1) * n / parts))
        .collect()
}

/// Runs `f` on each item, on its own scoped thread when there is more than one, and returns
/// the results in item order (so the output does not depend on the thread count).
pub(crate) fn map_parallel<I: Send, T: Send>(items: Vec<I>, f: impl Fn(I) -> T + Sync) -> Vec<T> {
    if items.len() <= 1 {
        return items.into_iter().map(&f).collect();
    }
    std::thread::scope(|scope| {
        let f = &f;
        let handles: Vec<_> = items
            .into_iter()
            .map(|item| scope.spawn(move || f(item)))
            .collect();
        handles
            .into_iter()
            .map(|h| match h.join() {
                Ok(v) => v,
                Err(panic) => std::panic::resume_unwind(panic),
            })
            .collect()
    })
}

/// Runs `a` and `b`, `a` on a scoped thread of its own when `parallel`, one after the other
/// otherwise, and returns both results (the two must be independent, so the results are the
/// same either way).
pub(crate) fn side_by_side<A: Send, B>(
    parallel: bool,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B,
) -> (A, B) {
    if !parallel {
        return (a(), b());
    }
    std::thread::scope(|scope| {
        let a = scope.spawn(a);
        let b = b();
        match a.join() {
            Ok(a) => (a, b),
            Err(panic) => std::panic::resume_unwind(panic),
        }
    })
}

/// Items per piece of the passes' work queue (`in_rounds`): a few milliseconds of work, so that
/// a thread that finishes early takes the next piece instead of waiting at a barrier.
const PIECE: usize = 1 << 12;

/// Runs `work` over `0..n` in contiguous pieces of at most `chunk.min(PIECE)` items, each
/// filling a [`Chunk`], on `threads` scoped workers (on the calling thread alone when
/// `threads` is 1), and hands the chunks with `work`'s other results to `consume`, on the
/// calling thread, in piece order: the order, and so the result, does not depend on the
/// thread count or the piece size. The workers take the next piece from a shared queue as
/// they become free (no barrier per round: a round waited for its slowest thread, and on a
/// shared machine one thread is often slowed), and the calling thread consumes finished
/// pieces as they come (it sleeps in between and while the file write blocks, so the workers
/// keep the cores busy). At most
/// `2 threads chunk` items are computed and not yet consumed (the memory of two rounds of the
/// earlier round-by-round passes); a consumed chunk goes back to the queue for reuse (fresh
/// pages cost a page fault each). An error from `work` or `consume` stops the queue and is
/// returned, the first in piece order; a panic of any thread is resumed on the caller.
fn in_rounds<T: Send, E: Send>(
    n: usize,
    (threads, chunk): (usize, usize),
    work: impl Fn(std::ops::Range<usize>, &mut Chunk<T>) -> Result<E, NetworkError> + Sync,
    mut consume: impl FnMut(&Chunk<T>, E) -> Result<(), NetworkError>,
) -> Result<(), NetworkError> {
    let threads = threads.max(1);
    let chunk = chunk.max(1);
    let piece = chunk.min(PIECE);
    let pieces = n.div_ceil(piece);
    let range = |k: usize| (k * piece)..((k + 1) * piece).min(n);
    let run = |k: usize, part: &mut Chunk<T>| {
        part.items.clear();
        part.encoded.clear();
        work(range(k), part)
    };
    if threads == 1 || pieces <= 1 {
        let mut part = Chunk::default();
        for k in 0..pieces {
            let extra = run(k, &mut part)?;
            consume(&part, extra)?;
        }
        return Ok(());
    }
    let window = (2 * threads * chunk / piece).max(threads + 1);
    let queue = Queue {
        state: std::sync::Mutex::new(QueueState {
            next: 0,
            consumed: 0,
            done: (0..window).map(|_| None).collect(),
            spare: Vec::new(),
            stop: false,
            panic: None,
        }),
        changed: std::sync::Condvar::new(),
    };
    let claim = |st: &mut QueueState<T, E>| -> Option<(usize, Chunk<T>)> {
        (!st.stop && st.next < pieces && st.next < st.consumed + window).then(|| {
            st.next += 1;
            (st.next - 1, st.spare.pop().unwrap_or_default())
        })
    };
    // Computes piece `k` outside the lock and files it (or the panic) for the consumer.
    let compute = |k: usize, mut part: Chunk<T>| {
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(k, &mut part)));
        let mut st = queue.lock();
        match result {
            Ok(extra) => st.done[k % window] = Some((part, extra)),
            Err(panic) => {
                st.stop = true;
                st.panic.get_or_insert(panic);
            }
        }
        drop(st);
        queue.changed.notify_all();
    };
    let outcome = std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                let mut st = queue.lock();
                while !st.stop && st.next < pieces {
                    match claim(&mut st) {
                        Some((k, part)) => {
                            drop(st);
                            compute(k, part);
                            st = queue.lock();
                        }
                        None => st = queue.wait(st),
                    }
                }
            });
        }
        // Stops the workers if the consumer unwinds (they would wait for it forever).
        let _stop = StopOnDrop(&queue);
        let mut st = queue.lock();
        let mut outcome = Ok(());
        while st.consumed < pieces && st.panic.is_none() {
            let slot = st.consumed % window;
            if let Some((part, extra)) = st.done[slot].take() {
                drop(st);
                let result = extra.and_then(|extra| consume(&part, extra));
                st = queue.lock();
                st.spare.push(part);
                st.consumed += 1;
                if result.is_err() {
                    st.stop = true;
                    outcome = result;
                }
                queue.changed.notify_all();
                if outcome.is_err() {
                    break;
                }
            } else {
                st = queue.wait(st);
            }
        }
        st.stop = true;
        let panic = st.panic.take();
        drop(st);
        queue.changed.notify_all();
        (outcome, panic)
    });
    match outcome {
        (_, Some(panic)) => std::panic::resume_unwind(panic),
        (outcome, None) => outcome,
    }
}

/// The work queue of [`in_rounds`]: its state behind a lock, and the condition its threads
/// wait on (a piece done, consumed, or the queue stopped).
struct Queue<T, E> {
    state: std::sync::Mutex<QueueState<T, E>>,
    changed: std::sync::Condvar,
}

/// A computed piece: its chunk and the rest of `work`'s result.
type Computed<T, E> = (Chunk<T>, Result<E, NetworkError>);

/// What [`Queue`] guards.
struct QueueState<T, E> {
    /// Next piece to compute.
    next: usize,
    /// Pieces consumed (all before `consumed`, in order).
    consumed: usize,
    /// Computed pieces not yet consumed, piece `k` at `k % window`.
    done: Vec<Option<Computed<T, E>>>,
    /// Consumed chunks, for reuse.
    spare: Vec<Chunk<T>>,
    /// No further pieces are to be claimed (an error, a panic, or the end).
    stop: bool,
    /// The first panic of a thread's work.
    panic: Option<Box<dyn std::any::Any + Send>>,
}

impl<T, E> Queue<T, E> {
    /// The state (a panic while it was held is already filed: the state stays usable).
    fn lock(&self) -> std::sync::MutexGuard<'_, QueueState<T, E>> {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Waits for a change of the state.
    fn wait<'a>(
        &self,
        st: std::sync::MutexGuard<'a, QueueState<T, E>>,
    ) -> std::sync::MutexGuard<'a, QueueState<T, E>> {
        self.changed
            .wait(st)
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// Stops a [`Queue`] when dropped.
struct StopOnDrop<'a, T, E>(&'a Queue<T, E>);

impl<T, E> Drop for StopOnDrop<'_, T, E> {
    fn drop(&mut self) {
        self.0.lock().stop = true;
        self.0.changed.notify_all();
    }
}

/// [`assemble`] on up to `threads` threads. The pores and the throats are computed per
/// contiguous range of pores / planned throats and concatenated in order, so the network is
/// bit-identical for every thread count.
///
/// Stages: the `Plan` (which cells are pores, which facets throats, their ids, the pores'
/// throat lists: memory access only); pores (power centre, volumes); throats: one pass over the
/// plan computing facet geometry, normal, length and entry radius together (the MS-P solve
/// reuses the facet's edges and angles). `timings.throats` covers the plan and the throat pass.
pub fn assemble_with_threads<C: CellLike + Sync>(
    lay: &Layout,
    cells: &[C],
    hidden: &[u32],
    cfg: &NetworkConfig,
    timings: &mut StageTimings,
    threads: usize,
) -> Result<PoreNetwork, NetworkError> {
    let t = Instant::now();
    let plan = Plan::new(cells, lay.spheres.len() as u32, threads);
    timings.plan = t.elapsed().as_secs_f64();
    timings.throats = timings.plan;
    let mut sink = Collect::default();
    let tally = emit(lay, plan, cfg, timings, (threads, CHUNK), &mut sink)?;
    Ok(finish(
        lay,
        Parts {
            pores: sink.pores,
            throats: sink.throats,
            hidden,
            min_length: tally.min_length,
            floored_lengths: tally.floored_lengths,
            degenerate_cells: tally.degenerate_cells,
            counts: tally.counts,
        },
    ))
}

/// The pore pass and the throat pass of `plan` on `rounds` = (up to `threads` threads, `chunk`
/// items per thread and round) (the result does not depend on either), into `sink`; adds their wall
/// times to `timings.pores` and `timings.throats` (the sink's work included).
pub(crate) fn emit<S: Sink>(
    lay: &Layout,
    plan: Plan,
    cfg: &NetworkConfig,
    timings: &mut StageTimings,
    rounds: (usize, usize),
    sink: &mut S,
) -> Result<Tally, NetworkError> {
    if plan.pores() == 0 {
        return Err(NetworkError::Empty);
    }
    let encode = sink.encodes();
    sink.begin(plan.pores(), plan.throats())?;
    let Plan {
        vertices,
        spheres,
        slots,
        throats: planned,
    } = plan;
    let ctx = Ctx::ranked(lay, &spheres);

    // Pores, per range of pores; the positions are kept for the throat lengths.
    let t = Instant::now();
    let mut positions: Vec<Vec3> = Vec::with_capacity(vertices.len());
    let mut degenerate_cells = 0u64;
    in_rounds(
        vertices.len(),
        rounds,
        |range, part: &mut Chunk<Pore>| {
            let pores = &mut part.items;
            pores.reserve(range.len());
            let mut degenerate = 0u64;
            for block in vertices[range.clone()]
                .chunks(BLOCK)
                .zip(slots[range].chunks(BLOCK))
            {
                // Gather first: independent loads, so the cache misses overlap.
                let mut balls = [[(Vec3::zeros(), 0.0); 4]; BLOCK];
                for (k, &ids) in block.0.iter().enumerate() {
                    balls[k] = ctx.balls_of(ids);
                }
                for (k, (&ids, &throat_slots)) in block.0.iter().zip(block.1).enumerate() {
                    let (mut pore, flat) = ctx.cell_pore(ids, &balls[k]);
                    pore.throats = throat_slots;
                    pores.push(pore);
                    degenerate += u64::from(flat);
                }
            }
            if encode {
                super::binary::encode_items(&part.items, &mut part.encoded);
            }
            Ok(degenerate)
        },
        |part, degenerate| {
            positions.extend(part.items.iter().map(|p| Vec3::from(p.position)));
            degenerate_cells += degenerate;
            sink.pores(part)
        },
    )?;
    drop(slots);
    timings.pores += t.elapsed().as_secs_f64();

    // Throats, per range of the plan.
    let t = Instant::now();
    let min_length = min_throat_length(lay, cfg);
    let mut counts = EntryRadiusCounts::default();
    let mut floored_lengths = 0u64;
    in_rounds(
        planned.len(),
        rounds,
        |range, part: &mut Chunk<Throat>| {
            let throats = &mut part.items;
            throats.reserve(range.len());
            let mut counts = EntryRadiusCounts::default();
            let mut floored = 0u64;
            for block in planned[range].chunks(BLOCK) {
                // Gather first: independent loads, so the cache misses overlap.
                let mut ids = [[0u32; 4]; BLOCK];
                let mut pos = [(Vec3::zeros(), Vec3::zeros()); BLOCK];
                for (k, p) in block.iter().enumerate() {
                    ids[k] = vertices[p.pores.0 as usize];
                    pos[k] = (positions[p.pores.0 as usize], positions[p.pores.1 as usize]);
                }
                let mut balls = [[(Vec3::zeros(), 0.0); 4]; BLOCK];
                for k in 0..block.len() {
                    balls[k] = ctx.balls_of(ids[k]);
                }
                for (k, p) in block.iter().enumerate() {
                    let (mut throat, source) =
                        ctx.throat(ids[k], &balls[k], p.facet as usize, p.pores, pos[k], cfg);
                    // Floor the length: cospherical cells share a power centre.
                    if throat.length < min_length {
                        throat.length = min_length;
                        floored += 1;
                    }
                    counts.count(source);
                    throats.push(throat);
                }
            }
            if encode {
                super::binary::encode_items(&part.items, &mut part.encoded);
            }
            Ok((counts, floored))
        },
        |part, (c, floored): (EntryRadiusCounts, u64)| {
            counts.add(&c);
            floored_lengths += floored;
            sink.throats(part)
        },
    )?;
    timings.throats += t.elapsed().as_secs_f64();
    Ok(Tally {
        min_length,
        floored_lengths,
        degenerate_cells,
        counts,
    })
}

/// The throat-length floor: `min_throat_length_factor` x the mean radius of the main spheres.
pub(crate) fn min_throat_length(lay: &Layout, cfg: &NetworkConfig) -> f64 {
    let mean_radius = lay.spheres[..lay.main_count]
        .iter()
        .map(|s| s.radius)
        .sum::<f64>()
        / lay.main_count.max(1) as f64;
    cfg.min_throat_length_factor * mean_radius
}

impl EntryRadiusCounts {
    /// Counts one entry radius obtained by `source`.
    pub(crate) fn count(&mut self, source: EntryRadiusSource) {
        match source {
            EntryRadiusSource::Root => self.root += 1,
            EntryRadiusSource::LowerBound => self.lower_bound += 1,
            EntryRadiusSource::UpperBound => self.upper_bound += 1,
            EntryRadiusSource::Inscribed => self.inscribed += 1,
        }
    }

    /// Adds the counts of another part of the network.
    fn add(&mut self, other: &EntryRadiusCounts) {
        self.root += other.root;
        self.lower_bound += other.lower_bound;
        self.upper_bound += other.upper_bound;
        self.inscribed += other.inscribed;
    }
}

/// What an assembly computed, besides the layout.
pub(crate) struct Parts<'a> {
    pub pores: Vec<Pore>,
    pub throats: Vec<Throat>,
    /// Triangulation input indices without a power cell (any order).
    pub hidden: &'a [u32],
    pub min_length: f64,
    pub floored_lengths: u64,
    pub degenerate_cells: u64,
    pub counts: EntryRadiusCounts,
}

/// The network of the layout and the assembled parts.
pub(crate) fn finish(lay: &Layout, parts: Parts) -> PoreNetwork {
    let mut hidden_spheres = parts.hidden.to_vec();
    hidden_spheres.sort_unstable();
    PoreNetwork {
        pores: parts.pores,
        throats: parts.throats,
        spheres: lay.spheres.clone(),
        main_sphere_count: lay.main_count as u32,
        box_min: lay.box_min,
        box_max: lay.box_max,
        aggregate_bottom: lay.aggregate_bottom,
        aggregate_height: lay.aggregate_height,
        boundary_layer_thickness: lay.bl_thickness,
        hidden_spheres,
        min_throat_length: parts.min_length,
        floored_lengths: parts.floored_lengths,
        degenerate_cells: parts.degenerate_cells,
        entry_radius_counts: parts.counts,
    }
}

/// Centroid of the real vertices projected onto the cell's wall planes (fallback position).
pub(crate) fn centroid(v: &[Vertex; 4]) -> Vec3 {
    let mut c = Vec3::zeros();
    let mut n: f64 = 0.0;
    for x in v {
        if let Vertex::Sphere { centre, .. } = *x {
            c += centre;
            n += 1.0;
        }
    }
    let mut c = c * (1.0 / n.max(1.0));
    for x in v {
        if let Vertex::Wall { axis, plane, .. } = *x {
            c[axis] = plane;
        }
    }
    c
}

/// Entry radius of a facet: MS-P for three real spheres, inscribed radius with walls.
pub fn entry_radius_of_facet(fv: &[Vertex; 3], tol: f64) -> (f64, EntryRadiusSource) {
    let mut spheres = [(Vec3::zeros(), 0.0); 3];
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
    let dist = |p: Vec3, (axis, plane, side): (usize, f64, f64)| side * (plane - p[axis]);
    match nw {
        0 => TriangleThroat::from_centres(
            [
                spheres[0].0.into(),
                spheres[1].0.into(),
                spheres[2].0.into(),
            ],
            [spheres[0].1, spheres[1].1, spheres[2].1],
        )
        .entry_radius(tol),
        1 => {
            let w = walls[0];
            let (a, b) = (spheres[0], spheres[1]);
            let mut along = b.0 - a.0;
            along[w.0] = 0.0;
            let r =
                inscribed_radius_one_wall([a.1, b.1], [dist(a.0, w), dist(b.0, w)], along.norm());
            (r, EntryRadiusSource::Inscribed)
        }
        _ => {
            let a = spheres[0];
            let r = inscribed_radius_two_walls(a.1, [dist(a.0, walls[0]), dist(a.0, walls[1])]);
            (r, EntryRadiusSource::Inscribed)
        }
    }
}

#[cfg(test)]
mod queue_tests {
    use super::*;
    use crate::network::fixtures::relaxed_random_packing;

    /// The plan is the same for any number of parts (threads), with and without a boundary
    /// layer (wall vertices, throats whose other side is in a later part).
    #[test]
    fn plan_is_the_same_for_any_thread_count() {
        let packing = relaxed_random_packing(400, [3e-3, 3e-3, 4.5e-3], 0.45, 300, 300);
        for boundary_layer in [true, false] {
            let cfg = NetworkConfig {
                boundary_layer,
                ..NetworkConfig::default()
            };
            let (lay, tri, _) = layout_and_triangulate(&packing, &cfg, None).unwrap();
            let n = lay.spheres.len() as u32;
            let one = Plan::new(&tri.cells, n, 1);
            assert!(one.throats() > 1000);
            for threads in [2, 3, 7, 1000] {
                assert!(
                    Plan::new(&tri.cells, n, threads) == one,
                    "{boundary_layer} {threads}"
                );
            }
        }
    }

    /// Squares of `range` into the chunk; `Err` for the piece holding `fail`.
    fn squares(
        range: std::ops::Range<usize>,
        part: &mut Chunk<u64>,
        fail: Option<usize>,
    ) -> Result<usize, NetworkError> {
        if fail.is_some_and(|f| range.contains(&f)) {
            return Err(NetworkError::Empty);
        }
        part.items.extend(range.clone().map(|i| (i * i) as u64));
        Ok(range.start)
    }

    /// Every item reaches `consume` once, in id order, with its piece's other result, for any
    /// thread count and piece size (pieces that do not divide `n`, more threads than pieces,
    /// no items at all).
    #[test]
    fn queue_consumes_every_piece_in_order() {
        for n in [0, 1, 5, 1000, 20_001] {
            for (threads, chunk) in [(1, 7), (2, 1), (2, 7), (2, 1 << 16), (3, 13), (8, 5)] {
                let mut seen = Vec::new();
                in_rounds(
                    n,
                    (threads, chunk),
                    |range, part| squares(range, part, None),
                    |part, start| {
                        assert_eq!(start, seen.len(), "{n} {threads} {chunk}");
                        seen.extend_from_slice(&part.items);
                        Ok(())
                    },
                )
                .unwrap();
                let expected: Vec<u64> = (0..n).map(|i| (i * i) as u64).collect();
                assert!(seen == expected, "{n} {threads} {chunk}");
            }
        }
    }

    /// An error of `work` or of `consume` is returned, after every piece before it was
    /// consumed and none after it.
    #[test]
    fn queue_stops_at_the_first_error_in_order() {
        for (threads, chunk) in [(1, 7), (2, 7), (3, 100)] {
            let mut consumed = 0;
            let r = in_rounds(
                5000,
                (threads, chunk),
                |range, part| squares(range, part, Some(3000)),
                |part, _| {
                    consumed += part.items.len();
                    Ok(())
                },
            );
            assert!(matches!(r, Err(NetworkError::Empty)));
            // The pieces before the one holding item 3000, no more.
            let piece = chunk.min(PIECE);
            assert_eq!(consumed, 3000 / piece * piece, "{threads} {chunk}");
            let mut consumed = 0;
            let r = in_rounds(
                5000,
                (threads, chunk),
                |range, part| squares(range, part, None),
                |part, _| {
                    consumed += part.items.len();
                    if consumed > 2000 {
                        Err(NetworkError::Empty)
                    } else {
                        Ok(())
                    }
                },
            );
            assert!(matches!(r, Err(NetworkError::Empty)));
            assert!(consumed > 2000 && consumed <= 2000 + chunk, "{consumed}");
        }
    }

    /// A panic of a worker reaches the caller (the queue does not wait for it forever).
    #[test]
    fn queue_resumes_a_workers_panic() {
        let r = std::panic::catch_unwind(|| {
            in_rounds(
                10_000,
                (2, 10),
                |range, part| {
                    if range.contains(&5_000) {
                        panic!("piece 500");
                    }
                    squares(range, part, None)
                },
                |_, _| Ok(()),
            )
        });
        let panic = r.unwrap_err();
        assert_eq!(panic.downcast_ref::<&str>(), Some(&"piece 500"));
    }
}
