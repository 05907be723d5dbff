//! [`generate`]: the whole generation, and the `packing.json` summary it produces.

use super::{compact, initial_radii, place_randomly, sphere_volume, CompactionOutcome};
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
    /// Requested box W, D, H (m).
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
    /// Steps, stresses, xi, inertial number and contacts of the two compaction stages.
    pub compaction: CompactionOutcome,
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

/// Generates a packing as thesis 4.1 from `[packing]` and the stiffness/density/damping of
/// `[dem]`, seeded with `seed` (ChaCha8). Same inputs, bit-identical spheres.
pub fn generate(
    cfg: &PackingConfig,
    dem: &DemConfig,
    seed: u64,
) -> Result<Generated, GenerationError> {
    cfg.validate()?;
    dem.validate()?;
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
    // The masses of generation follow `[packing] density_scaling`, not `[dem]`'s.
    let inertia = Inertia {
        density_scaling: cfg.density_scaling,
        ..Inertia::from_config(dem)
    };
    let mut sim = Simulation::new(
        Particles::new(centres, radii),
        Walls::box_faces([0.0; 3], size, true),
        Material::from_config(dem, cfg.compaction_friction_deg.to_radians().tan()),
        inertia,
        dem.local_damping,
        dem.neighbour_skin * r_mean0,
    );
    let compaction = compact(&mut sim, cfg, dem)?;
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
    let census = compaction.final_stage.census.clone();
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
    let (coarse_particles, fine_particles, fine_volume_fraction) = match sizes.coarse {
        Some(nc) => {
            let fine: f64 = radii[nc..].iter().map(|&r| sphere_volume(r)).sum();
            (Some(nc), Some(n - nc), Some(fine / solid))
        }
        None => (None, None, None),
    };
    let report = PackingReport {
        seed,
        distribution: cfg.distribution_name(),
        box_size: size,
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
        coarse_particles,
        fine_particles,
        fine_volume_fraction,
        mean_radius: radii.iter().sum::<f64>() / n as f64,
        min_radius: by_size[0],
        max_radius: by_size[n - 1],
        volume_median_radius,
        coordination_number: census.coordination_number,
        bonds_at_detection_factor_1: census.contacts,
        rattlers: census.rattlers,
        rattler_share: census.rattler_share,
        initial_porosity_used,
        compaction,
        packing_config: cfg.clone(),
        dem_config: dem.clone(),
    };
    Ok(Generated { packing, report })
}
