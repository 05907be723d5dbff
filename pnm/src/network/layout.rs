//! The spheres and walls a network is built from: main spheres, the boundary-layer (BL) copy on
//! top (thesis 3.4, 4.2; model.md sec. 5), the box, and the six walls (model.md sec. 1).

use super::geometry::Vertex;
use super::{NetworkError, NetworkSphere, Region};
use protocol::packing::Packing;
use run_config::NetworkConfig;

/// Everything the triangulation and the assembly need besides the cells. Serialised without
/// its walls, which follow from the box ([`LayoutFields`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(from = "LayoutFields", into = "LayoutFields")]
pub struct Layout {
    /// Main spheres (packing ids) then BL spheres.
    pub spheres: Vec<NetworkSphere>,
    /// Number of main spheres.
    pub main_count: usize,
    /// Lower box corner (wall planes).
    pub box_min: [f64; 3],
    /// Upper box corner (wall planes).
    pub box_max: [f64; 3],
    /// Bottom of the main aggregate.
    pub aggregate_bottom: f64,
    /// Height H of the main aggregate.
    pub aggregate_height: f64,
    /// BL thickness used (0 without BL).
    pub bl_thickness: f64,
    /// Walls as geometry vertices, index = wall number (the order of
    /// [`geometry::wall_spheres`]: x lo, x hi, y lo, y hi, z lo, z hi).
    pub walls: [Vertex; 6],
}

/// The serialised fields of a [`Layout`]: all but the walls, made again from the box.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct LayoutFields {
    spheres: Vec<NetworkSphere>,
    main_count: usize,
    box_min: [f64; 3],
    box_max: [f64; 3],
    aggregate_bottom: f64,
    aggregate_height: f64,
    bl_thickness: f64,
}

impl From<Layout> for LayoutFields {
    fn from(l: Layout) -> Self {
        Self {
            spheres: l.spheres,
            main_count: l.main_count,
            box_min: l.box_min,
            box_max: l.box_max,
            aggregate_bottom: l.aggregate_bottom,
            aggregate_height: l.aggregate_height,
            bl_thickness: l.bl_thickness,
        }
    }
}

impl From<LayoutFields> for Layout {
    fn from(f: LayoutFields) -> Self {
        Self {
            walls: box_walls(f.box_min, f.box_max),
            spheres: f.spheres,
            main_count: f.main_count,
            box_min: f.box_min,
            box_max: f.box_max,
            aggregate_bottom: f.aggregate_bottom,
            aggregate_height: f.aggregate_height,
            bl_thickness: f.bl_thickness,
        }
    }
}

fn extents(spheres: &[NetworkSphere]) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for s in spheres {
        for k in 0..3 {
            lo[k] = lo[k].min(s.centre[k] - s.radius);
            hi[k] = hi[k].max(s.centre[k] + s.radius);
        }
    }
    (lo, hi)
}

/// Checks every sphere lies inside the box (touching allowed, with a relative slack for
/// rounding of the extents).
fn check_inside(
    spheres: &[NetworkSphere],
    packing: &'static str,
    lo: [f64; 3],
    hi: [f64; 3],
) -> Result<(), NetworkError> {
    let slack = 1e-12 * (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    for s in spheres {
        let outside = (0..3).any(|k| {
            s.centre[k] - s.radius < lo[k] - slack || s.centre[k] + s.radius > hi[k] + slack
        });
        if outside {
            let id = s.source_id as usize;
            return Err(NetworkError::SphereOutsideBox {
                packing,
                row: id + 2,
                id,
                centre: s.centre,
                radius: s.radius,
                box_min: lo,
                box_max: hi,
            });
        }
    }
    Ok(())
}

/// Builds the layout: BL spheres are the `bl_source` spheres (default: the main packing) shifted
/// so the source's bottom sits on the main aggregate's top, kept where the shifted centre is
/// below bottom + H + delta. Walls are the config box or the sphere extents; with a BL the top
/// wall is raised to the top of the BL spheres and the sides widened to cover them.
pub fn layout(
    packing: &Packing,
    bl_source: Option<&Packing>,
    cfg: &NetworkConfig,
) -> Result<Layout, NetworkError> {
    let main: Vec<NetworkSphere> = packing
        .spheres()
        .iter()
        .enumerate()
        .map(|(id, s)| NetworkSphere {
            centre: s.centre,
            radius: s.radius,
            region: Region::Main,
            source_id: id as u32,
        })
        .collect();
    let (main_lo, main_hi) = extents(&main);
    let bottom = main_lo[2];
    let height = main_hi[2] - main_lo[2];
    let (mut lo, mut hi) = (
        cfg.box_min.unwrap_or(main_lo),
        cfg.box_max.unwrap_or(main_hi),
    );
    if (0..3).any(|k| lo[k] >= hi[k]) {
        return Err(NetworkError::EmptyBox {
            box_min: lo,
            box_max: hi,
        });
    }
    check_inside(&main, "main", lo, hi)?;
    let mut spheres = main;
    let main_count = spheres.len();
    let mut bl_thickness = 0.0;
    if cfg.boundary_layer {
        let src = bl_source.unwrap_or(packing);
        let (src_lo, _) = src.extents();
        let shift = bottom + height - src_lo[2];
        let top = bottom + height + cfg.boundary_layer_thickness;
        let bl: Vec<NetworkSphere> = src
            .spheres()
            .iter()
            .enumerate()
            .filter(|(_, s)| s.centre[2] + shift < top)
            .map(|(id, s)| NetworkSphere {
                centre: [s.centre[0], s.centre[1], s.centre[2] + shift],
                radius: s.radius,
                region: Region::BoundaryLayer,
                source_id: id as u32,
            })
            .collect();
        if !bl.is_empty() {
            let (bl_lo, bl_hi) = extents(&bl);
            hi[2] = hi[2].max(bl_hi[2]);
            if cfg.box_min.is_none() {
                lo[0] = lo[0].min(bl_lo[0]);
                lo[1] = lo[1].min(bl_lo[1]);
            }
            if cfg.box_max.is_none() {
                hi[0] = hi[0].max(bl_hi[0]);
                hi[1] = hi[1].max(bl_hi[1]);
            }
            check_inside(&bl, "boundary-layer", lo, hi)?;
        }
        bl_thickness = cfg.boundary_layer_thickness;
        spheres.extend(bl);
    }
    Ok(Layout {
        spheres,
        main_count,
        box_min: lo,
        box_max: hi,
        aggregate_bottom: bottom,
        aggregate_height: height,
        bl_thickness,
        walls: box_walls(lo, hi),
    })
}

/// The six walls of the box `[lo, hi]` as geometry vertices, in wall order.
pub(crate) fn box_walls(lo: [f64; 3], hi: [f64; 3]) -> [Vertex; 6] {
    std::array::from_fn(|w| {
        let axis = w / 2;
        if w % 2 == 1 {
            Vertex::Wall {
                axis,
                plane: hi[axis],
                side: 1.0,
            }
        } else {
            Vertex::Wall {
                axis,
                plane: lo[axis],
                side: -1.0,
            }
        }
    })
}
