//! [`generate`]: the whole generation, and the `packing.json` summary it produces.

use super::{
    compact, initial_radii, place_randomly, sphere_volume, CompactionOutcome, TilingReport,
};
use crate::engine::{Inertia, Material, Particles, Simulation, Walls};
use crate::error::GenerationError;
use protocol::packing::{Packing, Sphere};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use run_config::{DemConfig, PackingConfig};
use serde::Serialize;

/// A porosity with the volume it refers to.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Porosity {
    /// 1 - V_solid / V (-).
    pub value: f64,
    /// Which V.
    pub definition: &'static str,
}

/// Contents of `packing.json`.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct PackingReport {
    /// Seed of the run.
    pub seed: u64,
    /// `mono`, `bidisperse` or `polydisperse`.
    pub distribution: &'static str,
    /// Requested box W, D, H (m); with `packing.tiles` = n, n times the tile's.
    pub box_size: [f64; 3],
    /// Final wall planes: lower corner (m).
    pub walls_lo: [f64; 3],
    /// Final wall planes: upper corner (m).
    pub walls_hi: [f64; 3],
    /// Sphere extents min(x - r): lower corner (m).
    pub extents_lo: [f64; 3],
    /// Sphere extents max(x + r): upper corner (m).
    pub extents_hi: [f64; 3],
    /// Porosity in the final wall box.
    pub porosity: Porosity,
    /// Porosity in the box of the sphere extents (the PNM's default walls).
    pub porosity_extents: Porosity,
    /// Number of spheres.
    pub particles: usize,
    /// Bidisperse: coarse spheres.
    pub coarse_particles: Option<usize>,
    /// Bidisperse: fine spheres.
    pub fine_particles: Option<usize>,
    /// Bidisperse: final volume fraction of fine spheres Q_f (-).
    pub fine_volume_fraction: Option<f64>,
    /// Arithmetic mean radius (m).
    pub mean_radius: f64,
    /// Smallest radius (m).
    pub min_radius: f64,
    /// Largest radius (m).
    pub max_radius: f64,
    /// Radius below which half the solid volume lies (m).
    pub volume_median_radius: f64,
    /// 2 x particle-particle bonds / N at detection factor 1.0 (walls not counted), at the end;
    /// `compaction.growth.census` has the same after the growth stage.
    pub coordination_number: f64,
    /// Particle pairs with centre distance <= 1.0 (R1 + R2): the bonds `dem-proc serve` makes
    /// with the default detection factor.
    pub bonds_at_detection_factor_1: usize,
    /// Particles without any particle contact (rattlers): they get no bond.
    pub rattlers: usize,
    /// `rattlers` / N (-).
    pub rattler_share: f64,
    /// Porosity of the loose cloud actually placed (-): `initial_porosity` unless the cloud had
    /// to be shrunk to fit.
    pub initial_porosity_used: f64,
    /// Steps, stresses, xi, inertial number and contacts of the two compaction stages (of the
    /// tile when `packing.tiles` > 1).
    pub compaction: CompactionOutcome,
    /// With `packing.tiles` > 1: the tile, the copies put together and their relaxation; every
    /// field above except `compaction` and `initial_porosity_used` then describes the tiled box.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tiling: Option<TilingReport>,
    /// The `[packing]` section used.
    pub packing_config: PackingConfig,
    /// The `[dem]` section (stiffness, density, damping, time step) used.
    pub dem_config: DemConfig,
}

/// A generated packing and its report.
#[derive(Clone, Debug)]
pub struct Generated {
    /// The spheres, ids in placement order (largest first).
    pub packing: Packing,
    /// The summary written as `packing.json`.
    pub report: PackingReport,
}

/// Factor applied to all radii of a cloud that could not be placed (see
/// `packing.placement_min_scale`).
const PLACEMENT_SHRINK: f64 = 0.95;

/// A stage of [`generate_with`] that has just ended (for callers that time the stages).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GenerationStage {
    /// The box of `[packing]` is generated (radii, placement, growth, servo walls): the whole
    /// generation when `packing.tiles` is 1, the tile otherwise.
    Box,
    /// The tile's copies are put together (`packing.tiles` > 1).
    Mirror,
    /// The tiled box is relaxed by the servo-wall stage (`packing.tiles` > 1).
    Relaxation,
}

impl GenerationStage {
    /// Short name for logs and timing files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Box => "box",
            Self::Mirror => "mirror",
            Self::Relaxation => "relaxation",
        }
    }
}

/// Generates a packing as thesis 4.1 from `[packing]` and the stiffness/density/damping of
/// `[dem]`, seeded with `seed` (ChaCha8); with `packing.tiles` > 1, the box is a tile of the
/// result (see [`super::tiling`]). Same inputs, bit-identical spheres.
pub fn generate(
    cfg: &PackingConfig,
    dem: &DemConfig,
    seed: u64,
) -> Result<Generated, GenerationError> {
    generate_with(cfg, dem, seed, &mut |_| {})
}

/// [`generate`], calling `on_stage` at the end of each stage (the caller times them; the
/// generation itself does no I/O).
pub fn generate_with(
    cfg: &PackingConfig,
    dem: &DemConfig,
    seed: u64,
    on_stage: &mut dyn FnMut(GenerationStage),
) -> Result<Generated, GenerationError> {
    cfg.validate()?;
    dem.validate()?;
    let generated = generate_box(cfg, dem, seed)?;
    on_stage(GenerationStage::Box);
    if cfg.tiles == 1 {
        return Ok(generated);
    }
    super::tiling::tile(generated, cfg, dem, on_stage)
}

/// The box of `[packing]` alone (validated config).
fn generate_box(
    cfg: &PackingConfig,
    dem: &DemConfig,
    seed: u64,
) -> Result<Generated, GenerationError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let sizes = initial_radii(cfg, &mut rng)?;
    let size = [cfg.width, cfg.depth, cfg.height];
    // Shrink the cloud until it can be placed (see `placement_min_scale`).
    let mut scale = 1.0;
    let (centres, radii) = loop {
        let radii: Vec<f64> = sizes.radii.iter().map(|r| r * scale).collect();
        match place_randomly(&radii, size, cfg.placement_attempts, &mut rng) {
            Ok(c) => break (c, radii),
            Err(e) if scale * PLACEMENT_SHRINK < cfg.placement_min_scale => return Err(e),
            Err(_) => scale *= PLACEMENT_SHRINK,
        }
    };
    let initial_porosity_used =
        1.0 - radii.iter().map(|&r| sphere_volume(r)).sum::<f64>() / cfg.box_volume();
    let r_mean0 = sizes.radii.iter().sum::<f64>() / sizes.radii.len() as f64;
    let mut sim = Simulation::new(
        Particles::new(centres, radii),
        Walls::box_faces([0.0; 3], size, true),
        Material::from_config(dem, cfg.compaction_friction_deg.to_radians().tan()),
        generation_inertia(cfg, dem),
        dem.local_damping,
        dem.neighbour_skin * r_mean0,
    );
    let compaction = compact(&mut sim, cfg, dem)?;
    let census = compaction.final_stage.census.clone();
    let composition = match sizes.coarse {
        Some(nc) => {
            let radii = &sim.particles.radius;
            let fine: f64 = radii[nc..].iter().map(|&r| sphere_volume(r)).sum();
            let solid: f64 = radii.iter().map(|&r| sphere_volume(r)).sum();
            Some(Composition {
                coarse: nc,
                fine: radii.len() - nc,
                fine_volume_fraction: fine / solid,
            })
        }
        None => None,
    };
    summarise(
        &sim,
        Summary {
            seed,
            box_size: size,
            census,
            composition,
            initial_porosity_used,
            compaction,
            cfg,
            dem,
        },
    )
}

/// The masses of generation: `[dem]`'s, density-scaled as `[packing] density_scaling` says.
pub(super) fn generation_inertia(cfg: &PackingConfig, dem: &DemConfig) -> Inertia {
    Inertia {
        density_scaling: cfg.density_scaling,
        ..Inertia::from_config(dem)
    }
}

/// Coarse and fine spheres of a bidisperse packing.
#[derive(Clone, Copy, Debug)]
pub(super) struct Composition {
    /// Coarse spheres.
    pub coarse: usize,
    /// Fine spheres.
    pub fine: usize,
    /// Volume fraction of the fine spheres (-).
    pub fine_volume_fraction: f64,
}

/// What [`summarise`] takes besides the simulation.
pub(super) struct Summary<'a> {
    /// Seed of the run.
    pub seed: u64,
    /// Requested box (m).
    pub box_size: [f64; 3],
    /// Contacts at the end.
    pub census: super::ContactCensus,
    /// Bidisperse counts.
    pub composition: Option<Composition>,
    /// Porosity of the loose cloud placed (-).
    pub initial_porosity_used: f64,
    /// The compaction stages.
    pub compaction: CompactionOutcome,
    /// `[packing]`.
    pub cfg: &'a PackingConfig,
    /// `[dem]`.
    pub dem: &'a DemConfig,
}

/// The packing of `sim` (closed box) and its report.
pub(super) fn summarise(sim: &Simulation, s: Summary<'_>) -> Result<Generated, GenerationError> {
    let spheres: Vec<Sphere> = sim
        .particles
        .pos
        .iter()
        .zip(&sim.particles.radius)
        .map(|(centre, &radius)| Sphere {
            centre: (*centre).into(),
            radius,
        })
        .collect();
    let packing = Packing::new(spheres)?;
    let n = packing.len();
    let radii = &sim.particles.radius;
    let solid: f64 = radii.iter().map(|&r| sphere_volume(r)).sum();
    let (walls_lo, walls_hi) = sim.walls.bounds().ok_or(GenerationError::OpenBox {
        walls: sim.walls.list.len(),
    })?;
    let wall_box: f64 = (0..3).map(|k| walls_hi[k] - walls_lo[k]).product();
    let (extents_lo, extents_hi) = packing.extents();
    let extents_box: f64 = (0..3).map(|k| extents_hi[k] - extents_lo[k]).product();
    let mut by_size = radii.clone();
    by_size.sort_by(f64::total_cmp);
    let mut acc = 0.0;
    let mut volume_median_radius = by_size[0];
    for &r in &by_size {
        acc += sphere_volume(r);
        if acc >= 0.5 * solid {
            volume_median_radius = r;
            break;
        }
    }
    let census = s.census;
    let report = PackingReport {
        seed: s.seed,
        distribution: s.cfg.distribution_name(),
        box_size: s.box_size,
        walls_lo,
        walls_hi,
        extents_lo,
        extents_hi,
        porosity: Porosity {
            value: 1.0 - solid / wall_box,
            definition:
                "1 - sum(4/3 pi r^3) / V, V = volume of the final wall box (walls_lo..walls_hi)",
        },
        porosity_extents: Porosity {
            value: 1.0 - solid / extents_box,
            definition:
                "1 - sum(4/3 pi r^3) / V, V = box of the sphere extents (extents_lo..extents_hi)",
        },
        particles: n,
        coarse_particles: s.composition.map(|c| c.coarse),
        fine_particles: s.composition.map(|c| c.fine),
        fine_volume_fraction: s.composition.map(|c| c.fine_volume_fraction),
        mean_radius: radii.iter().sum::<f64>() / n as f64,
        min_radius: by_size[0],
        max_radius: by_size[n - 1],
        volume_median_radius,
        coordination_number: census.coordination_number,
        bonds_at_detection_factor_1: census.contacts,
        rattlers: census.rattlers,
        rattler_share: census.rattler_share,
        initial_porosity_used: s.initial_porosity_used,
        compaction: s.compaction,
        tiling: None,
        packing_config: s.cfg.clone(),
        dem_config: s.dem.clone(),
    };
    Ok(Generated { packing, report })
}
