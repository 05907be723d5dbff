//! Big boxes from a generated tile (issue 17): n x n x n copies of a settled box, every other
//! copy mirrored, relaxed by the servo-wall stage.
//!
//! Growing a box directly costs steps x particles that rise about as N^1.9 (Mono 4000 takes
//! 434 s CPU), so 1e5 particles would take ~1e5 s. A generated box is not periodic: its faces
//! are walls, and its spheres lie flat against them. Copies shifted by the box size would meet
//! at random across each seam (gaps, or overlaps no force history explains). Mirrored copies
//! meet their own images instead: a sphere that pressed on a wall with overlap delta presses on
//! its image with overlap 2 delta, and the pair stiffness of two equal spheres, E R, is half
//! the wall's 2 E R, so the seam pair carries exactly the wall force it replaces (model.md 7:
//! walls are frictionless, so the seam pairs start without shear, as the wall contacts had
//! none). The copies put together are therefore at the tile's equilibrium, seams included,
//! up to the shear forces a packing file does not keep; stage 2 of the generator (servo walls,
//! same stress and xi criteria) relaxes the whole from there. What stays: the seams are planes
//! of symmetry of the structure, with the wall layering of the tile (spheres flat against a
//! plane) on both sides.

use super::compaction::settle;
use super::report::{generation_inertia, summarise, Composition, Summary};
use super::{ContactCensus, FinalStage, Generated, GenerationStage};
use crate::engine::{Material, Particles, Simulation, Walls};
use crate::error::GenerationError;
use nalgebra::Vector3;
use run_config::{DemConfig, PackingConfig};
use serde::Serialize;

/// Touching pairs (centre distance <= R_i + R_j) across the seams against those within a copy.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SeamContacts {
    /// Touching pairs whose spheres belong to different copies.
    pub seam_pairs: usize,
    /// Touching pairs within one copy.
    pub interior_pairs: usize,
    /// Largest overlap R_i + R_j - d of a seam pair (m).
    pub max_seam_overlap: f64,
    /// Mean overlap of the seam pairs (m).
    pub mean_seam_overlap: f64,
    /// Largest overlap of a pair within a copy (m).
    pub max_interior_overlap: f64,
    /// Mean overlap of the pairs within a copy (m).
    pub mean_interior_overlap: f64,
}

/// What the tiling did (`packing.json` `tiling`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TilingReport {
    /// Copies per axis (-).
    pub tiles: u32,
    /// Particles of one copy.
    pub tile_particles: usize,
    /// Final wall box of the tile: lower corner (m).
    pub tile_walls_lo: [f64; 3],
    /// Final wall box of the tile: upper corner (m).
    pub tile_walls_hi: [f64; 3],
    /// Contacts of the tile at the end of its generation (walls not counted).
    pub tile_census: ContactCensus,
    /// Sphere-wall contacts of the tile per face, order x-, x+, y-, y+, z-, z+.
    pub tile_wall_contacts: [usize; 6],
    /// Seam pairs the mirror images give: every wall contact of the tile on a face that
    /// becomes a seam, once per seam.
    pub mirror_pairs_expected: usize,
    /// Contacts of the copies put together, before the relaxation.
    pub mirrored_census: ContactCensus,
    /// Seam contacts before the relaxation.
    pub seams_mirrored: SeamContacts,
    /// The servo-wall relaxation of the tiled box (stage 2 of the generator).
    pub relaxation: FinalStage,
    /// Seam contacts after the relaxation.
    pub seams_relaxed: SeamContacts,
}

/// Coordinate along one axis of a tile point `x` in copy `t` of a tile spanning `lo..hi`:
/// even copies are shifted by t L, odd ones mirrored about their lower face, so that copies
/// t and t + 1 meet with the same face of the tile (L = hi - lo).
fn copy_coordinate(x: f64, t: u32, lo: f64, hi: f64) -> f64 {
    let shift = f64::from(t) * (hi - lo);
    if t.is_multiple_of(2) {
        x + shift
    } else {
        (lo + hi + shift) - x
    }
}

/// Centres and radii of `tiles`^3 copies of the spheres `centres`/`radii` of the box
/// `lo..hi`, copy (i, j, k) mirrored along each axis whose index is odd. Copies in (i, j, k)
/// order, k fastest, each in the tile's order: particle p belongs to copy p / tile size.
pub fn mirror_tiles(
    centres: &[Vector3<f64>],
    radii: &[f64],
    (lo, hi): ([f64; 3], [f64; 3]),
    tiles: u32,
) -> (Vec<Vector3<f64>>, Vec<f64>) {
    let copies = (tiles as usize).pow(3);
    let mut out_c = Vec::with_capacity(copies * centres.len());
    let mut out_r = Vec::with_capacity(copies * radii.len());
    for i in 0..tiles {
        for j in 0..tiles {
            for k in 0..tiles {
                let t = [i, j, k];
                out_c.extend(
                    centres.iter().map(|c| {
                        Vector3::from_fn(|a, _| copy_coordinate(c[a], t[a], lo[a], hi[a]))
                    }),
                );
                out_r.extend_from_slice(radii);
            }
        }
    }
    (out_c, out_r)
}

/// Sphere-wall contacts (overlap > 0) of `sim`'s particles with the faces of `lo..hi`, order
/// x-, x+, y-, y+, z-, z+.
fn wall_contacts(sim: &Simulation, (lo, hi): ([f64; 3], [f64; 3])) -> [usize; 6] {
    let mut out = [0usize; 6];
    for (c, &r) in sim.particles.pos.iter().zip(&sim.particles.radius) {
        for a in 0..3 {
            out[2 * a] += usize::from(c[a] - r < lo[a]);
            out[2 * a + 1] += usize::from(c[a] + r > hi[a]);
        }
    }
    out
}

/// Seam pairs the mirror images give: along each axis, between copies t and t + 1 the faces
/// that meet are the tile's upper face for even t and its lower face for odd t, and each of
/// the tiles^2 rows of copies along that axis has such a seam for t = 0 .. tiles - 2.
fn mirror_pairs_expected(walls: &[usize; 6], tiles: u32) -> usize {
    let rows = (tiles as usize).pow(2);
    (0..3)
        .map(|a| {
            (0..tiles.saturating_sub(1))
                .map(|t| walls[2 * a + usize::from(t.is_multiple_of(2))])
                .sum::<usize>()
                * rows
        })
        .sum()
}

/// The seam census of `sim`, copies of `tile` particles each.
fn seam_contacts(sim: &mut Simulation, tile: usize) -> SeamContacts {
    sim.refresh_pairs();
    let mut out = SeamContacts::default();
    let (mut seam_sum, mut interior_sum) = (0.0, 0.0);
    for (i, j, overlap) in sim.touching_pairs(1.0) {
        if i as usize / tile == j as usize / tile {
            out.interior_pairs += 1;
            interior_sum += overlap;
            out.max_interior_overlap = out.max_interior_overlap.max(overlap);
        } else {
            out.seam_pairs += 1;
            seam_sum += overlap;
            out.max_seam_overlap = out.max_seam_overlap.max(overlap);
        }
    }
    out.mean_seam_overlap = seam_sum / out.seam_pairs.max(1) as f64;
    out.mean_interior_overlap = interior_sum / out.interior_pairs.max(1) as f64;
    out
}

/// `packing.tiles`^3 mirrored copies of the generated box `tile`, relaxed by the servo-wall
/// stage of the generator (friction `final_friction_deg`, same stress and xi criteria), with
/// the threads of `[dem]` (bit-identical for any count). `on_stage` is called after the copies
/// are put together and after the relaxation.
pub fn tile(
    tile: Generated,
    cfg: &PackingConfig,
    dem: &DemConfig,
    on_stage: &mut dyn FnMut(GenerationStage),
) -> Result<Generated, GenerationError> {
    let n = cfg.tiles;
    let copies = (n as usize)
        .checked_pow(3)
        .filter(|c| c.checked_mul(tile.packing.len()).is_some())
        .ok_or(GenerationError::TooManyParticles {
            key: "packing.tiles",
            count: f64::from(n).powi(3) * tile.packing.len() as f64,
        })?;
    let bounds = (tile.report.walls_lo, tile.report.walls_hi);
    let (lo, hi) = bounds;
    let centres: Vec<Vector3<f64>> = tile
        .packing
        .spheres()
        .iter()
        .map(|s| Vector3::from(s.centre))
        .collect();
    let radii: Vec<f64> = tile.packing.spheres().iter().map(|s| s.radius).collect();
    let tile_n = radii.len();
    let r_mean = radii.iter().sum::<f64>() / tile_n as f64;
    let (all_c, all_r) = mirror_tiles(&centres, &radii, bounds, n);
    let size = [0, 1, 2].map(|a| f64::from(n) * (hi[a] - lo[a]));
    let top = [0, 1, 2].map(|a| lo[a] + size[a]);
    let material = Material::from_config(dem, cfg.final_friction_deg.to_radians().tan());
    // The tile alone, for its wall contacts (the walls of its final box).
    let tile_sim = Simulation::new(
        Particles::new(centres, radii),
        Walls::box_faces(lo, hi, true),
        material,
        generation_inertia(cfg, dem),
        dem.local_damping,
        dem.neighbour_skin * r_mean,
    );
    let tile_wall_contacts = wall_contacts(&tile_sim, bounds);
    drop(tile_sim);
    let mut sim = Simulation::new(
        Particles::new(all_c, all_r),
        Walls::box_faces(lo, top, true),
        material,
        generation_inertia(cfg, dem),
        dem.local_damping,
        dem.neighbour_skin * r_mean,
    );
    sim.set_threads(dem.threads, dem.parallel_min_particles);
    let mirrored_census = ContactCensus::of(&mut sim);
    let seams_mirrored = seam_contacts(&mut sim, tile_n);
    on_stage(GenerationStage::Mirror);
    let relaxation = settle(&mut sim, cfg, dem)?;
    let seams_relaxed = seam_contacts(&mut sim, tile_n);
    on_stage(GenerationStage::Relaxation);
    let report = tile.report;
    let composition = match (report.coarse_particles, report.fine_particles) {
        (Some(coarse), Some(fine)) => Some(Composition {
            coarse: coarse * copies,
            fine: fine * copies,
            // n^3 copies of the same radii: the tile's fraction.
            fine_volume_fraction: report.fine_volume_fraction.unwrap_or_default(),
        }),
        _ => None,
    };
    let tiling = TilingReport {
        tiles: n,
        tile_particles: tile_n,
        tile_walls_lo: lo,
        tile_walls_hi: hi,
        tile_census: report.compaction.final_stage.census.clone(),
        tile_wall_contacts,
        mirror_pairs_expected: mirror_pairs_expected(&tile_wall_contacts, n),
        mirrored_census,
        seams_mirrored,
        relaxation: relaxation.clone(),
        seams_relaxed,
    };
    let mut out = summarise(
        &sim,
        Summary {
            seed: report.seed,
            box_size: report.box_size.map(|s| s * f64::from(n)),
            census: relaxation.census,
            composition,
            initial_porosity_used: report.initial_porosity_used,
            compaction: report.compaction,
            cfg,
            dem,
        },
    )?;
    out.report.tiling = Some(tiling);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Copies meet with the same face: the image of a point at distance e below the upper face
    /// of copy 0 lies at distance e above it in copy 1, and copy 2 is copy 0 shifted by 2 L.
    #[test]
    fn neighbouring_copies_are_mirror_images_about_their_common_face() {
        let (lo, hi) = (0.5, 2.0);
        let x = 1.9;
        let seam = hi;
        assert!(((copy_coordinate(x, 1, lo, hi) - seam) - (seam - x)).abs() < 1e-15);
        assert_eq!(copy_coordinate(x, 0, lo, hi), x);
        assert!((copy_coordinate(x, 2, lo, hi) - (x + 3.0)).abs() < 1e-15);
        // Copies 1 and 2 meet at lo + 2 L with the tile's lower face.
        let y = 0.6;
        let seam12 = lo + 2.0 * (hi - lo);
        assert!(
            ((seam12 - copy_coordinate(y, 1, lo, hi)) - (copy_coordinate(y, 2, lo, hi) - seam12))
                .abs()
                < 1e-15
        );
    }

    /// A tile with one wall contact on each face gives, for n = 3, 2 seams per row on each
    /// axis and 9 rows: 3 x 2 x 9 = 54 mirror pairs.
    #[test]
    fn mirror_pairs_count_every_seam_of_every_row() {
        assert_eq!(mirror_pairs_expected(&[1; 6], 3), 54);
        assert_eq!(mirror_pairs_expected(&[1; 6], 1), 0);
        // n = 2: one seam per row, the upper faces (x+, y+, z+) meet.
        assert_eq!(mirror_pairs_expected(&[0, 1, 0, 2, 0, 3], 2), 4 * 6);
        assert_eq!(mirror_pairs_expected(&[1, 0, 2, 0, 3, 0], 2), 0);
    }
}
