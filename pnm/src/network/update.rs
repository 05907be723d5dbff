//! The network following the particles (two-way coupling, model.md section 9).
//!
//! [`NetworkUpdater`] keeps the regular triangulation of a network's spheres and walls and,
//! given the DEM's centres of the main spheres, makes the network that of the new centres:
//! walls and boundary-layer spheres stay where the initial packing put them. A main sphere
//! counts as moved when its DEM centre is farther than the displacement threshold
//! (`[network] displacement_threshold_m`) from its centre in the network; only moved spheres
//! take their new centre, so the network is always exactly the network of the centres it
//! holds, each within the threshold of the DEM's.
//!
//! Per update:
//! 1. the triangulation checks the cells around the moved spheres with the builder's exact
//!    predicates and repairs them by flips, or builds from scratch (`geometry::MovingTriangulation`);
//! 2. topology unchanged: the pores of the cells around moved spheres and all their throats are
//!    recomputed in place, with the builder's own kernels, so the network is bit for bit what
//!    `build::assemble` gives for the same cells; ids do not change;
//! 3. topology changed: pores and throats are renumbered in the order the builder would give
//!    them for the new cells (the same plan pass), unchanged ones copied, the others computed;
//!    each new pore gets its [`PoreOrigin`] for the liquid state transfer
//!    (`drying::transfer`): the old pore with the same vertex set, or the old pore containing
//!    its centroid.
//!
//! [`from_scratch`] is the oracle: the network `pnm-proc network` builds for the current
//! centres with the same walls and boundary layer.

use super::build::{
    assemble, default_threads, finish, is_throat_facet, layout_points, map_parallel,
    min_throat_length, split_ranges, Ctx, Parts, NO_PORE,
};
use super::entry_radius::EntryRadiusSource;
use super::geometry::Vec3;
use super::layout::{box_walls, Layout};
use super::{EntryRadiusCounts, NetworkError, Pore, PoreNetwork, Throat, ThroatId};
use crate::network::build::{triangulate_layout, StageTimings};
use geometry::{CellId, MovingTriangulation, RebuildReason};
use run_config::NetworkConfig;
use std::time::Instant;

/// Where a pore of the updated network takes its liquid state from (model.md section 9).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoreOrigin {
    /// The old pore with the same vertex set (its id before the update).
    Kept(u32),
    /// A pore the update created: the old pore whose cell contains this pore's centroid.
    Contained(u32),
}

impl PoreOrigin {
    /// The old pore id.
    pub fn old_pore(self) -> u32 {
        match self {
            Self::Kept(p) | Self::Contained(p) => p,
        }
    }
}

/// Wall-clock seconds of one update, by part.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateTimings {
    /// Orientation and local regularity checks around the moved spheres, hidden spheres.
    pub checks: f64,
    /// Flips, or the triangulation from scratch.
    pub repair: f64,
    /// Pores and throats recomputed (or renumbered and copied), pore origins located.
    pub geometry: f64,
}

/// What one [`NetworkUpdater::update`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NetworkUpdate {
    /// Main spheres that took their new centre (farther than the threshold).
    pub moved_spheres: usize,
    /// Largest distance between a DEM centre and the network centre it left in place (below
    /// the threshold), m.
    pub largest_lag: f64,
    /// Facets whose local regularity was tested.
    pub checked_facets: usize,
    /// 2-3 and 3-2 flips.
    pub flips: usize,
    /// Why the triangulation was built from scratch, if it was.
    pub rebuild: Option<RebuildReason>,
    /// Pores whose vertex set did not exist before.
    pub created_pores: usize,
    /// Old pores whose vertex set is gone.
    pub removed_pores: usize,
    /// Pores whose geometry was recomputed.
    pub recomputed_pores: usize,
    /// Throats whose geometry was recomputed.
    pub recomputed_throats: usize,
    /// New pores whose centroid no old pore's cell contained (then the nearest old pore by
    /// power centre gives the state).
    pub location_fallbacks: usize,
    /// For each pore of the updated network, where its state comes from; `None` when the
    /// topology did not change (every pore keeps its id).
    pub origins: Option<Vec<PoreOrigin>>,
    /// Seconds by part.
    pub timings: UpdateTimings,
}

impl NetworkUpdate {
    /// True when cells changed (pores may have new ids).
    pub fn topology_changed(&self) -> bool {
        self.origins.is_some()
    }

    /// True when any geometry changed.
    pub fn changed(&self) -> bool {
        self.moved_spheres > 0
    }

    /// Topology changes: pores created plus pores removed.
    pub fn topology_changes(&self) -> usize {
        self.created_pores + self.removed_pores
    }
}

/// Why an update could not be made.
#[derive(Debug, thiserror::Error)]
pub enum UpdateError {
    /// Not three coordinates per main sphere.
    #[error("{got} position values for {spheres} main spheres (expected 3 per sphere)")]
    PositionCount {
        /// Values given.
        got: usize,
        /// Main spheres.
        spheres: usize,
    },
    /// A centre is NaN or infinite.
    #[error("particle {particle}: position {position:?} is not finite")]
    NotFinite {
        /// Particle (main sphere) id.
        particle: usize,
        /// The position.
        position: [f64; 3],
    },
    /// A centre left the box of the walls.
    #[error(
        "particle {particle}: centre {centre:?} left the network box {box_min:?}..{box_max:?}"
    )]
    OutsideBox {
        /// Particle (main sphere) id.
        particle: usize,
        /// The centre.
        centre: [f64; 3],
        /// Box lower corner.
        box_min: [f64; 3],
        /// Box upper corner.
        box_max: [f64; 3],
    },
    /// The regular triangulation could not be built or repaired.
    #[error("regular triangulation of the moved spheres")]
    Triangulation(#[from] geometry::TriangulationError),
    /// The network given is not the network of its own spheres and walls under this
    /// `[network]` configuration (another wall radius factor or entry-radius tolerance?).
    #[error("the network is not the network of its spheres with this [network] configuration: {what} differs")]
    NotTheNetwork {
        /// What differs first.
        what: String,
    },
}

/// Keeps a network equal to the network of its current centres (see the module docs).
/// Serialisable for the checkpoints of two-way runs (`pnm::coupling`, docs/restart.md).
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub struct NetworkUpdater {
    /// The main spheres' centres in the network the updater started from.
    initial: Vec<[f64; 3]>,
    layout: Layout,
    cfg: NetworkConfig,
    triangulation: MovingTriangulation,
    state: Assembly,
    threshold: f64,
    min_length: f64,
}

/// The per-item bookkeeping of an assembled network: which cell is which pore, and what the
/// network's counters were made of.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
struct Assembly {
    pore_of_cell: Vec<u32>,
    cell_of_pore: Vec<u32>,
    /// Per pore: the power centre was degenerate (centroid used).
    degenerate: Vec<bool>,
    /// Per throat: how the entry radius was obtained.
    source: Vec<EntryRadiusSource>,
    /// Per throat: the length was raised to the floor.
    floored: Vec<bool>,
}

/// The layout a built network was made from (spheres at their network centres).
pub fn layout_of(net: &PoreNetwork) -> Layout {
    Layout {
        spheres: net.spheres.clone(),
        main_count: net.main_sphere_count as usize,
        box_min: net.box_min,
        box_max: net.box_max,
        aggregate_bottom: net.aggregate_bottom,
        aggregate_height: net.aggregate_height,
        bl_thickness: net.boundary_layer_thickness,
        walls: box_walls(net.box_min, net.box_max),
    }
}

/// The oracle: the network built from scratch (triangulation and assembly) for the spheres
/// of `net` at their current centres, with its walls and boundary layer.
pub fn from_scratch(net: &PoreNetwork, cfg: &NetworkConfig) -> Result<PoreNetwork, NetworkError> {
    let lay = layout_of(net);
    let tri = triangulate_layout(&lay, cfg)?;
    assemble(
        &lay,
        &tri.cells,
        &tri.hidden,
        cfg,
        &mut StageTimings::default(),
    )
}

fn cell_id(i: usize) -> CellId {
    CellId::new(i as u32).unwrap_or_else(|| unreachable!("cell index {i} out of range"))
}

fn uncount(counts: &mut EntryRadiusCounts, source: EntryRadiusSource) {
    match source {
        EntryRadiusSource::Root => counts.root -= 1,
        EntryRadiusSource::LowerBound => counts.lower_bound -= 1,
        EntryRadiusSource::UpperBound => counts.upper_bound -= 1,
        EntryRadiusSource::Inscribed => counts.inscribed -= 1,
    }
}

/// What the assembly may copy from the network before a topology change.
struct Reuse<'a> {
    old: &'a PoreNetwork,
    state: &'a Assembly,
    /// Per new cell: the old pore it is unchanged from (same vertex array, no vertex moved),
    /// `NO_PORE` otherwise.
    same_pore: Vec<u32>,
}

/// Why an updater read back from a checkpoint cannot go on: its parts do not fit together
/// (a file whose digest holds but whose contents were made by hand or by another build).
#[derive(Debug, thiserror::Error)]
pub enum RestoredStateError {
    /// The triangulation is not sound.
    #[error("its triangulation: {0}")]
    Triangulation(#[from] geometry::StructureError),
    /// The network names pores, throats or spheres it does not have.
    #[error("its network: {0}")]
    Network(#[from] super::consistency::Inconsistency),
    /// A table has the wrong length for the spheres, cells, pores or throats.
    #[error("{what}: {got} entries for {expected}")]
    Length {
        /// The table.
        what: &'static str,
        /// Its entries.
        got: usize,
        /// What it must have.
        expected: usize,
    },
    /// A pore and its cell do not name each other.
    #[error("pore {pore} and cell {cell} do not name each other")]
    CellOfPore {
        /// The pore.
        pore: usize,
        /// The cell.
        cell: usize,
    },
}

impl NetworkUpdater {
    /// Checks that this updater (read back from a checkpoint) and `net`, the network it
    /// follows, fit together: a sound triangulation of the layout's spheres and walls, a
    /// consistent network, and cell/pore maps and per-pore/per-throat tables that match —
    /// everything the next update indexes with. One made by [`NetworkUpdater::new`] and
    /// [`NetworkUpdater::update`] has it by construction.
    pub fn check_structure(&self, net: &PoreNetwork) -> Result<(), RestoredStateError> {
        self.triangulation.check_structure()?;
        super::consistency::check(net)?;
        let cells = self.triangulation.triangulation().cells.len();
        let (pores, throats) = (net.pores.len(), net.throats.len());
        let st = &self.state;
        let tables: [(&'static str, usize, usize); 8] = [
            (
                "triangulation points",
                self.triangulation.points().len(),
                self.layout.spheres.len() + 6,
            ),
            (
                "layout spheres",
                self.layout.spheres.len(),
                net.spheres.len(),
            ),
            (
                "packing centres",
                self.initial.len(),
                self.layout.main_count,
            ),
            ("pore of each cell", st.pore_of_cell.len(), cells),
            ("cell of each pore", st.cell_of_pore.len(), pores),
            ("degenerate flags", st.degenerate.len(), pores),
            ("entry-radius sources", st.source.len(), throats),
            ("floored lengths", st.floored.len(), throats),
        ];
        if let Some(&(what, got, expected)) =
            tables.iter().find(|(_, got, expected)| got != expected)
        {
            return Err(RestoredStateError::Length {
                what,
                got,
                expected,
            });
        }
        for (pore, &cell) in st.cell_of_pore.iter().enumerate() {
            if st.pore_of_cell.get(cell as usize) != Some(&(pore as u32)) {
                return Err(RestoredStateError::CellOfPore {
                    pore,
                    cell: cell as usize,
                });
            }
        }
        for (cell, &pore) in st.pore_of_cell.iter().enumerate() {
            if pore != NO_PORE && st.cell_of_pore.get(pore as usize) != Some(&(cell as u32)) {
                return Err(RestoredStateError::CellOfPore {
                    pore: pore as usize,
                    cell,
                });
            }
        }
        Ok(())
    }

    /// Starts following `net`, the network of its spheres under `cfg` (checked: its pores and
    /// throats must be what the builder gives for them), with `threshold` m as the displacement
    /// below which a sphere counts as unmoved.
    pub fn new(
        net: &PoreNetwork,
        cfg: &NetworkConfig,
        threshold: f64,
    ) -> Result<Self, UpdateError> {
        let layout = layout_of(net);
        let triangulation = MovingTriangulation::build(layout_points(&layout, cfg))?;
        let min_length = min_throat_length(&layout, cfg);
        let (rebuilt, state) = assemble_reusing(
            &layout,
            triangulation.triangulation(),
            cfg,
            min_length,
            None,
        );
        let differs = |what: &str| UpdateError::NotTheNetwork { what: what.into() };
        if rebuilt.pores.len() != net.pores.len() {
            return Err(differs("the number of pores"));
        }
        if let Some(p) = (0..net.pores.len()).find(|&p| rebuilt.pores[p] != net.pores[p]) {
            return Err(differs(&format!("pore {p}")));
        }
        if rebuilt.throats.len() != net.throats.len() {
            return Err(differs("the number of throats"));
        }
        if let Some(t) = (0..net.throats.len()).find(|&t| rebuilt.throats[t] != net.throats[t]) {
            return Err(differs(&format!("throat {t}")));
        }
        if rebuilt.hidden_spheres != net.hidden_spheres {
            return Err(differs("the hidden spheres"));
        }
        Ok(Self {
            initial: layout.spheres[..layout.main_count]
                .iter()
                .map(|s| s.centre)
                .collect(),
            layout,
            cfg: cfg.clone(),
            triangulation,
            state,
            threshold,
            min_length,
        })
    }

    /// The main spheres' centres in the network the updater started from (the packing's).
    pub fn packing_centres(&self) -> &[[f64; 3]] {
        &self.initial
    }

    /// The displacement threshold, m.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// Takes the DEM centres `positions` (`[x0, y0, z0, x1, ...]`, m) of the main spheres and
    /// makes `net` the network of the centres of the moved ones (see the module docs).
    /// Nothing changes on error.
    pub fn update(
        &mut self,
        net: &mut PoreNetwork,
        positions: &[f64],
    ) -> Result<NetworkUpdate, UpdateError> {
        let main = self.layout.main_count;
        if positions.len() != 3 * main {
            return Err(UpdateError::PositionCount {
                got: positions.len(),
                spheres: main,
            });
        }
        let (lo, hi) = (self.layout.box_min, self.layout.box_max);
        let mut moves: Vec<(u32, [f64; 3])> = Vec::new();
        let mut out = NetworkUpdate::default();
        for (i, x) in positions.chunks_exact(3).enumerate() {
            let p = [x[0], x[1], x[2]];
            if !p.iter().all(|v| v.is_finite()) {
                return Err(UpdateError::NotFinite {
                    particle: i,
                    position: p,
                });
            }
            if (0..3).any(|k| p[k] < lo[k] || p[k] > hi[k]) {
                return Err(UpdateError::OutsideBox {
                    particle: i,
                    centre: p,
                    box_min: lo,
                    box_max: hi,
                });
            }
            let c = self.layout.spheres[i].centre;
            if p == c {
                continue;
            }
            let d = (Vec3::from(p) - Vec3::from(c)).norm();
            if self.threshold == 0.0 || d > self.threshold {
                moves.push((i as u32, p));
            } else {
                out.largest_lag = out.largest_lag.max(d);
            }
        }
        if moves.is_empty() {
            return Ok(out);
        }
        let moved = self.triangulation.move_points(&moves)?;
        out.moved_spheres = moves.len();
        out.checked_facets = moved.checked_facets;
        out.flips = moved.flips();
        out.rebuild = moved.rebuild;
        out.timings.checks = moved.check_seconds;
        out.timings.repair = moved.repair_seconds;
        let start = Instant::now();
        for &(i, p) in &moves {
            self.layout.spheres[i as usize].centre = p;
            net.spheres[i as usize].centre = p;
        }
        let mut hidden = self.triangulation.triangulation().hidden.clone();
        hidden.sort_unstable();
        match &moved.previous {
            None => self.update_in_place(net, &moved.changed_cells, &mut out),
            Some(previous) => {
                let mut is_moved = vec![false; self.layout.spheres.len() + 6];
                for &(i, _) in &moves {
                    is_moved[i as usize] = true;
                }
                self.renumber(net, previous, &is_moved, &mut out);
            }
        }
        net.hidden_spheres = hidden;
        out.timings.geometry = start.elapsed().as_secs_f64();
        Ok(out)
    }

    /// Topology unchanged: recompute the pores of `changed` cells and all their throats. The
    /// kernels run on up to [`default_threads`] threads over fixed ranges and are written back
    /// in order, so the network does not depend on the thread count (as the builder's).
    fn update_in_place(
        &mut self,
        net: &mut PoreNetwork,
        changed: &[CellId],
        out: &mut NetworkUpdate,
    ) {
        let ctx = Ctx::new(&self.layout);
        let cells = &self.triangulation.triangulation().cells;
        let st = &mut self.state;
        let threads = default_threads();
        let jobs: Vec<(u32, [u32; 4])> = changed
            .iter()
            .filter_map(|c| {
                let p = st.pore_of_cell[c.index()];
                (p != NO_PORE).then(|| (p, cells[c.index()].vertices))
            })
            .collect();
        let made = map_parallel(split_ranges(jobs.len(), threads), |range| {
            jobs[range]
                .iter()
                .map(|&(_, ids)| ctx.pore(ids, &ctx.balls_of(ids)))
                .collect::<Vec<_>>()
        });
        // Up to four throats per recomputed pore, deduplicated below.
        let mut throats: Vec<u32> = Vec::with_capacity(4 * jobs.len());
        for (&(p, _), made) in jobs.iter().zip(made.into_iter().flatten()) {
            let Some((mut pore, flat)) = made else {
                continue;
            };
            let slot = &mut net.pores[p as usize];
            pore.throats = slot.throats;
            *slot = pore;
            if st.degenerate[p as usize] != flat {
                if flat {
                    net.degenerate_cells += 1;
                } else {
                    net.degenerate_cells -= 1;
                }
                st.degenerate[p as usize] = flat;
            }
            out.recomputed_pores += 1;
            throats.extend(slot.throats.iter().flatten().map(|t| t.index() as u32));
        }
        throats.sort_unstable();
        throats.dedup();
        // (throat, its cell's vertices, facet, pores, power centres, how its MS-P ended)
        type ThroatJob = (
            u32,
            [u32; 4],
            usize,
            (u32, u32),
            (Vec3, Vec3),
            EntryRadiusSource,
        );
        let jobs: Vec<ThroatJob> = throats
            .iter()
            .filter_map(|&t| {
                let [pa, pb] = net.throats[t as usize].pores;
                let c = st.cell_of_pore[pa as usize] as usize;
                let j = net.pores[pa as usize]
                    .throats
                    .iter()
                    .position(|&x| x == ThroatId::new(t))?;
                let pos = (
                    Vec3::from(net.pores[pa as usize].position),
                    Vec3::from(net.pores[pb as usize].position),
                );
                let previous = st.source[t as usize];
                Some((t, cells[c].vertices, j, (pa, pb), pos, previous))
            })
            .collect();
        let cfg = &self.cfg;
        let made = map_parallel(split_ranges(jobs.len(), threads), |range| {
            jobs[range]
                .iter()
                .map(|&(_, ids, j, pores, pos, previous)| {
                    // The same facet as before the move (the topology stayed).
                    let balls = ctx.balls_of(ids);
                    ctx.throat_after(ids, &balls, j, pores, pos, cfg, Some(previous))
                })
                .collect::<Vec<_>>()
        });
        for (&(t, ..), (mut throat, source)) in jobs.iter().zip(made.into_iter().flatten()) {
            let floored = throat.length < self.min_length;
            if floored {
                throat.length = self.min_length;
            }
            let ti = t as usize;
            uncount(&mut net.entry_radius_counts, st.source[ti]);
            net.entry_radius_counts.count(source);
            st.source[ti] = source;
            if st.floored[ti] != floored {
                if floored {
                    net.floored_lengths += 1;
                } else {
                    net.floored_lengths -= 1;
                }
                st.floored[ti] = floored;
            }
            net.throats[ti] = throat;
        }
        out.recomputed_throats = throats.len();
    }

    /// Topology changed: the network of the new cells, copying what did not change, and the
    /// pore origins.
    fn renumber(
        &mut self,
        net: &mut PoreNetwork,
        previous: &geometry::PreviousTopology,
        is_moved: &[bool],
        out: &mut NetworkUpdate,
    ) {
        let lay = &self.layout;
        let tri = self.triangulation.triangulation();
        let old_cells = &previous.triangulation.cells;
        let same_pore: Vec<u32> = tri
            .cells
            .iter()
            .zip(&previous.origin)
            .map(|(cell, o)| match o {
                Some(o)
                    if old_cells[o.index()].vertices == cell.vertices
                        && !cell.vertices.iter().any(|&v| is_moved[v as usize]) =>
                {
                    self.state.pore_of_cell[o.index()]
                }
                _ => NO_PORE,
            })
            .collect();
        let reuse = Reuse {
            old: net,
            state: &self.state,
            same_pore,
        };
        let (new_net, state) = assemble_reusing(lay, tri, &self.cfg, self.min_length, Some(&reuse));
        out.recomputed_pores = new_net
            .pores
            .len()
            .saturating_sub(reuse.same_pore.iter().filter(|&&p| p != NO_PORE).count());
        // Origins: the old pore of the same vertex set, else the old pore containing the
        // centroid.
        let mut origins = Vec::with_capacity(new_net.pores.len());
        let mut kept = 0usize;
        for &c in &state.cell_of_pore {
            let cell = tri.cells[c as usize];
            let same = previous.origin[c as usize]
                .map(|o| self.state.pore_of_cell[o.index()])
                .filter(|&o| o != NO_PORE);
            if let Some(o) = same {
                origins.push(PoreOrigin::Kept(o));
                kept += 1;
                continue;
            }
            let q = location_point(lay, cell.vertices);
            let near = cell
                .vertices
                .iter()
                .copied()
                .find(|&v| (v as usize) < lay.spheres.len())
                .unwrap_or(cell.vertices[0]);
            let located = previous
                .locate(&q.into(), near)
                .map(|o| self.state.pore_of_cell[o.index()])
                .filter(|&o| o != NO_PORE);
            let o = match located {
                Some(o) => o,
                None => {
                    out.location_fallbacks += 1;
                    nearest_pore(net, q)
                }
            };
            origins.push(PoreOrigin::Contained(o));
        }
        out.created_pores = origins.len() - kept;
        out.removed_pores = net.pores.len() - kept;
        out.recomputed_throats =
            new_net.throats.len() - count_copied_throats(&reuse, &new_net, &state);
        net.pores = new_net.pores;
        net.throats = new_net.throats;
        net.floored_lengths = new_net.floored_lengths;
        net.degenerate_cells = new_net.degenerate_cells;
        net.entry_radius_counts = new_net.entry_radius_counts;
        self.state = state;
        out.origins = Some(origins);
    }
}

/// Throats of `new` copied from the old network (both cells unchanged).
fn count_copied_throats(reuse: &Reuse, new: &PoreNetwork, state: &Assembly) -> usize {
    new.throats
        .iter()
        .filter(|t| {
            let [a, b] = t.pores;
            reuse.same_pore[state.cell_of_pore[a as usize] as usize] != NO_PORE
                && reuse.same_pore[state.cell_of_pore[b as usize] as usize] != NO_PORE
        })
        .count()
}

/// The point a new pore is located by in the old cells: the centroid of the cell as it tiles
/// the box (a wall vertex stands for the projection of the cell's real centroid on the wall).
fn location_point(lay: &Layout, ids: [u32; 4]) -> Vec3 {
    let n_spheres = lay.spheres.len() as u32;
    let mut real = Vec3::zeros();
    let mut n = 0.0;
    for &v in &ids {
        if v < n_spheres {
            real += Vec3::from(lay.spheres[v as usize].centre);
            n += 1.0;
        }
    }
    let real = real / f64::max(n, 1.0);
    let mut sum = Vec3::zeros();
    for &v in &ids {
        if v < n_spheres {
            sum += Vec3::from(lay.spheres[v as usize].centre);
        } else if let super::geometry::Vertex::Wall { axis, plane, .. } =
            lay.walls[(v - n_spheres) as usize]
        {
            let mut p = real;
            p[axis] = plane;
            sum += p;
        }
    }
    sum / 4.0
}

/// The old pore whose power centre is nearest to `q` (lowest id on a tie).
fn nearest_pore(net: &PoreNetwork, q: Vec3) -> u32 {
    let mut best = (f64::INFINITY, 0u32);
    for (i, p) in net.pores.iter().enumerate() {
        let d = (Vec3::from(p.position) - q).norm_squared();
        if d < best.0 {
            best = (d, i as u32);
        }
    }
    best.1
}

/// The network of the cells of `tri` for the spheres of `ctx`, in the builder's order (pores
/// in cell order, throats in the plan order of `build::assemble_with_threads`), copying the
/// pores and throats `reuse` says are unchanged and computing the others with the builder's
/// kernels; with the bookkeeping of the new network.
fn assemble_reusing(
    lay: &Layout,
    tri: &geometry::Triangulation,
    cfg: &NetworkConfig,
    min_length: f64,
    reuse: Option<&Reuse>,
) -> (PoreNetwork, Assembly) {
    let ctx = Ctx::new(lay);
    let cells = &tri.cells;
    let n_spheres = lay.spheres.len() as u32;
    let mut st = Assembly {
        pore_of_cell: vec![NO_PORE; cells.len()],
        ..Assembly::default()
    };
    let mut pores: Vec<Pore> = Vec::with_capacity(cells.len());
    let mut degenerate_cells = 0u64;
    for (c, cell) in cells.iter().enumerate() {
        let ids = cell.vertices;
        let copied = reuse.and_then(|r| {
            let o = r.same_pore[c];
            (o != NO_PORE).then(|| (r.old.pores[o as usize], r.state.degenerate[o as usize]))
        });
        let made = match copied {
            Some((mut pore, flat)) => {
                pore.throats = [None; 4];
                Some((pore, flat))
            }
            None => ctx.pore(ids, &ctx.balls_of(ids)),
        };
        if let Some((pore, flat)) = made {
            st.pore_of_cell[c] = pores.len() as u32;
            st.cell_of_pore.push(c as u32);
            st.degenerate.push(flat);
            degenerate_cells += u64::from(flat);
            pores.push(pore);
        }
    }
    // The plan: the builder's single loop over the cells.
    let mut plan: Vec<(u32, u8, u32, u32)> = Vec::with_capacity(2 * pores.len());
    for (c, cell) in cells.iter().enumerate() {
        let pa = st.pore_of_cell[c];
        if pa == NO_PORE {
            continue;
        }
        let ids = cell.vertices;
        for j in 0..4 {
            let Some(n) = cell.neighbours[j] else {
                continue;
            };
            let pb = st.pore_of_cell[n.index()];
            if pb == NO_PORE || pb <= pa {
                continue;
            }
            let facet_ids = [ids[(j + 1) % 4], ids[(j + 2) % 4], ids[(j + 3) % 4]];
            if !is_throat_facet(facet_ids, n_spheres) {
                continue;
            }
            let id = ThroatId::new(plan.len() as u32);
            pores[pa as usize].throats[j] = id;
            if let Some(k) = cells[n.index()]
                .neighbours
                .iter()
                .position(|&x| x == Some(cell_id(c)))
            {
                pores[pb as usize].throats[k] = id;
            }
            plan.push((c as u32, j as u8, pa, pb));
        }
    }
    let mut throats: Vec<Throat> = Vec::with_capacity(plan.len());
    let mut counts = EntryRadiusCounts::default();
    let mut floored_lengths = 0u64;
    for &(c, j, pa, pb) in &plan {
        let cell = cells[c as usize];
        let copied = reuse.and_then(|r| {
            let (oa, ob) = (r.same_pore[c as usize], {
                let n = cell.neighbours[j as usize]?;
                r.same_pore[n.index()]
            });
            if oa == NO_PORE || ob == NO_PORE {
                return None;
            }
            let t = r.old.pores[oa as usize].throats[j as usize]?;
            let old = r.old.throats[t.index()];
            (old.pores == [oa, ob]).then(|| {
                (
                    Throat {
                        pores: [pa, pb],
                        ..old
                    },
                    r.state.source[t.index()],
                    r.state.floored[t.index()],
                )
            })
        });
        let (throat, source, floored) = match copied {
            Some(x) => x,
            None => {
                let ids = cell.vertices;
                let pos = (
                    Vec3::from(pores[pa as usize].position),
                    Vec3::from(pores[pb as usize].position),
                );
                let (mut throat, source) =
                    ctx.throat(ids, &ctx.balls_of(ids), j as usize, (pa, pb), pos, cfg);
                let floored = throat.length < min_length;
                if floored {
                    throat.length = min_length;
                }
                (throat, source, floored)
            }
        };
        counts.count(source);
        floored_lengths += u64::from(floored);
        st.source.push(source);
        st.floored.push(floored);
        throats.push(throat);
    }
    // As the builder reports them (sorted input indices).
    let net = finish(
        lay,
        Parts {
            pores,
            throats,
            hidden: &tri.hidden,
            min_length,
            floored_lengths,
            degenerate_cells,
            counts,
        },
    );
    (net, st)
}

#[cfg(test)]
#[path = "update_tests.rs"]
mod tests;
