//! Pore network of a sphere packing (thesis 3.1-3.2, 3.4, 4.2; model.md sections 1-5).
//!
//! Every finite cell of the regular triangulation of the spheres and the six box walls is a pore;
//! every facet shared by two pores is a throat. Modules, in the order a reader needs them:
//!
//! - [`VertexId`], [`Wall`], [`ThroatId`]: the typed ids pores and throats refer to.
//! - [`geometry`]: power centres, cell and solid volumes, facet areas, cross-sections.
//! - [`entry_radius`]: MS-P entry capillary radius and the inscribed radius of wall facets.
//! - [`layout`]: the points handed to the triangulation (main, boundary-layer, wall spheres).
//! - [`build`]: assembling pores and throats from the triangulation.
//! - [`statistics`]: the numbers of thesis Tab. 4.5 and 4.9.
//! - [`binary`]: the versioned binary network file, and [`consistency`]: the structure a
//!   network read from it must have (ids in range, numbers finite).
//! - [`stream`]: the build written straight into that file (what `pnm-proc network` runs: the
//!   whole network is never held in memory).
//! - [`update`]: the network following moved spheres (two-way coupling), and [`compare`]:
//!   two networks cell by cell (the update against the from-scratch build).
//!
//! The unit tests build their packings with `fixtures` (a seeded relaxed random packing; not
//! part of the API: outside this crate the tests use real packings, `configs/packings/`).

pub mod binary;
pub mod build;
pub mod compare;
pub mod consistency;
mod direct_file;
pub mod entry_radius;
#[cfg(test)]
pub(crate) mod fixtures;
pub mod geometry;
mod ids;
pub mod layout;
#[cfg(test)]
mod reference;
pub mod statistics;
pub mod stream;
pub mod update;

pub use build::StageTimings;
pub use ids::{ThroatId, VertexId, Wall};
pub use statistics::{NetworkStatistics, Summary};

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Which part of the network a pore belongs to (model.md sec. 5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Region {
    /// A cell whose vertices are main-aggregate spheres or walls.
    Main,
    /// A cell with at least one boundary-layer sphere (gas forever).
    BoundaryLayer,
}

impl Region {
    /// Name used in `pores.csv`: `main` or `bl`.
    pub fn name(self) -> &'static str {
        match self {
            Region::Main => "main",
            Region::BoundaryLayer => "bl",
        }
    }
}

/// A sphere of the network: main spheres keep their packing ids `0..N`, boundary-layer spheres
/// follow.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NetworkSphere {
    /// Centre (m).
    pub centre: [f64; 3],
    /// Radius (m).
    pub radius: f64,
    /// Main or boundary layer.
    pub region: Region,
    /// Id in the packing it comes from (the main packing, or the BL source packing).
    pub source_id: u32,
}

/// A pore: one cell of the triangulation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pore {
    /// Power centre of the cell (m); on the wall plane for boundary cells.
    pub position: [f64; 3],
    /// Total cell volume (m^3).
    pub cell_volume: f64,
    /// Void volume = cell volume - solid volume (m^3); can be negative only where spheres
    /// overlap strongly.
    pub void_volume: f64,
    /// Number of wall vertices (0-3).
    pub walls: u8,
    /// Main network or boundary layer.
    pub region: Region,
    /// Boundary-layer pore touching the top wall: holds the ambient vapour pressure.
    pub ambient: bool,
    /// The cell's vertices: spheres or walls.
    pub vertices: [VertexId; 4],
    /// Throat across the facet opposite `vertices[j]`; `None` where the facet borders no pore
    /// (the outside, or a facet without area).
    #[serde(with = "ids::throat_slots")]
    pub throats: [Option<ThroatId>; 4],
}

/// A throat: the facet shared by two pores.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Throat {
    /// The two pores, `pores[0] < pores[1]`.
    pub pores: [u32; 2],
    /// Number of wall vertices of the facet (0-2).
    pub walls: u8,
    /// Entry capillary radius r_ce (m): MS-P for interior facets, inscribed radius for wall
    /// facets.
    pub entry_radius: f64,
    /// Facet area |S| (m^2): the default mass-exchange area.
    pub facet_area: f64,
    /// Void (fluid) area A_f (m^2).
    pub void_area: f64,
    /// Distance between the two power centres, floored (m).
    pub length: f64,
    /// Unit facet normal, oriented from `pores[0]` to `pores[1]`.
    pub normal: [f64; 3],
    /// The facet's vertices: spheres or walls.
    pub spheres: [VertexId; 3],
    /// Cross-section cs_k of each sphere in the facet (m^2; zero for walls).
    pub cross_sections: [f64; 3],
    /// Contact-line length l_k = r_k theta_k (m; zero for walls).
    pub contact_lines: [f64; 3],
}

/// Counts of how the entry radii were obtained.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EntryRadiusCounts {
    /// MS-P root found in the bracket.
    pub root: u64,
    /// MS-P without sign change, lower bound taken.
    pub lower_bound: u64,
    /// MS-P without sign change, upper bound taken.
    pub upper_bound: u64,
    /// Wall facets (inscribed radius).
    pub inscribed: u64,
}

/// The pore network of a packing with its boundary layer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoreNetwork {
    /// Pores (cells).
    pub pores: Vec<Pore>,
    /// Throats (facets between two pores).
    pub throats: Vec<Throat>,
    /// Spheres: main (ids `0..main_sphere_count`) then boundary layer.
    pub spheres: Vec<NetworkSphere>,
    /// Number of main-aggregate spheres (= particles of the packing).
    pub main_sphere_count: u32,
    /// Lower box corner (wall planes) (m).
    pub box_min: [f64; 3],
    /// Upper box corner (wall planes) (m).
    pub box_max: [f64; 3],
    /// Bottom of the main aggregate, min(z - r) (m).
    pub aggregate_bottom: f64,
    /// Aggregate height H = max(z + r) - min(z - r) of the main spheres (m).
    pub aggregate_height: f64,
    /// Boundary-layer thickness used (m); zero without BL.
    pub boundary_layer_thickness: f64,
    /// Sphere ids without a power cell (never silently lost).
    pub hidden_spheres: Vec<u32>,
    /// Floor applied to throat lengths (m).
    pub min_throat_length: f64,
    /// Number of throats whose length was raised to the floor.
    pub floored_lengths: u64,
    /// Cells whose power centre could not be solved (flat); the centroid is used instead.
    pub degenerate_cells: u64,
    /// How the entry radii were obtained.
    pub entry_radius_counts: EntryRadiusCounts,
}

/// Why a network could not be built, read or written.
#[derive(Debug, thiserror::Error)]
pub enum NetworkError {
    /// A sphere lies (partly) outside the configured box.
    #[error(
        "{packing} packing row {row} (particle {id}): sphere at {centre:?} r = {radius} is outside the box {box_min:?}..{box_max:?}"
    )]
    SphereOutsideBox {
        /// `main` or `boundary-layer`.
        packing: &'static str,
        /// 1-based file row (header is row 1).
        row: usize,
        /// Particle id.
        id: usize,
        /// Centre.
        centre: [f64; 3],
        /// Radius.
        radius: f64,
        /// Box lower corner.
        box_min: [f64; 3],
        /// Box upper corner.
        box_max: [f64; 3],
    },
    /// The box (from the config or the sphere extents) is empty on some axis.
    #[error("the box {box_min:?}..{box_max:?} is empty on some axis")]
    EmptyBox {
        /// Box lower corner.
        box_min: [f64; 3],
        /// Box upper corner.
        box_max: [f64; 3],
    },
    /// The regular triangulation of the spheres and walls failed.
    #[error("regular triangulation failed")]
    Triangulation(#[from] ::geometry::TriangulationError),
    /// The network has no pore (should not happen for a valid packing).
    #[error("the network has no pore")]
    Empty,
    /// A network file could not be read or written.
    #[error("{}: cannot read or write the network file", path.display())]
    Io {
        /// File path.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The network could not be encoded (a programming error: every field is plain data).
    #[error("cannot encode the network")]
    Encode(#[source] bincode::error::EncodeError),
    /// The file is not a network file of this format version.
    #[error(
        "{}: not a valid pore network file of format {:?} version {}",
        path.display(),
        String::from_utf8_lossy(binary::MAGIC),
        binary::FORMAT_VERSION
    )]
    Format {
        /// File path.
        path: PathBuf,
        /// What was wrong.
        #[source]
        source: binary::FormatError,
    },
}

impl PoreNetwork {
    /// Builds the network of `packing` (and of the boundary layer made from `bl_source`, the main
    /// packing when `None`, if `cfg.boundary_layer`). See [`build::build_timed`].
    pub fn build(
        packing: &protocol::packing::Packing,
        cfg: &run_config::NetworkConfig,
        bl_source: Option<&protocol::packing::Packing>,
    ) -> Result<Self, NetworkError> {
        build::build_timed(packing, cfg, bl_source).map(|(net, _)| net)
    }

    /// Writes the binary network file (see [`binary`]).
    pub fn write_binary(&self, path: &std::path::Path) -> Result<(), NetworkError> {
        binary::write(self, path)
    }

    /// Reads a binary network file written by [`PoreNetwork::write_binary`].
    pub fn read_binary(path: &std::path::Path) -> Result<Self, NetworkError> {
        binary::read(path)
    }

    /// The statistics of thesis Tab. 4.5 and 4.9 over the main network.
    pub fn statistics(&self) -> NetworkStatistics {
        statistics::compute(self)
    }

    /// Number of pores of the main network.
    pub fn main_pore_count(&self) -> usize {
        self.pores
            .iter()
            .filter(|p| p.region == Region::Main)
            .count()
    }

    /// True when both pores of the throat are in the main network.
    pub fn is_main_throat(&self, t: &Throat) -> bool {
        t.pores
            .iter()
            .all(|&p| self.pores[p as usize].region == Region::Main)
    }
}
#[cfg(test)]
mod tests;
