//! Statistics of a network in the form of thesis Tab. 4.5 (counts, porosity) and Tab. 4.9
//! (mean, SD, COV of pore and throat radii), over the main network.

use super::{EntryRadiusCounts, PoreNetwork, Region};
use serde::Serialize;
use std::f64::consts::PI;

/// Mean, standard deviation and coefficient of variation of a sample.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Summary {
    /// Sample size.
    pub count: u64,
    /// Arithmetic mean.
    pub mean: f64,
    /// Population standard deviation (divides by n).
    pub sd: f64,
    /// SD / mean in percent.
    pub cov_percent: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Summary {
    /// Summary of the values (all zero for an empty sample).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Self {
        let (mut n, mut sum, mut sum2) = (0u64, 0.0, 0.0);
        let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
        let values: Vec<f64> = values.into_iter().collect();
        for &v in &values {
            n += 1;
            sum += v;
            min = min.min(v);
            max = max.max(v);
        }
        if n == 0 {
            return Self::default();
        }
        let mean = sum / n as f64;
        for &v in &values {
            sum2 += (v - mean) * (v - mean);
        }
        let sd = (sum2 / n as f64).sqrt();
        Self {
            count: n,
            mean,
            sd,
            cov_percent: if mean != 0.0 { 100.0 * sd / mean } else { 0.0 },
            min,
            max,
        }
    }
}

/// Network statistics (SI units); radii are equivalent radii as in thesis Tab. 4.9.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct NetworkStatistics {
    /// Particles of the main packing.
    pub particles: u64,
    /// Boundary-layer spheres.
    pub boundary_layer_spheres: u64,
    /// Spheres without a power cell.
    pub hidden_spheres: u64,
    /// Pores of the main network (Tab. 4.5).
    pub main_pores: u64,
    /// Throats between two main pores (Tab. 4.5).
    pub main_throats: u64,
    /// Pores of the boundary layer.
    pub boundary_layer_pores: u64,
    /// Ambient (top) boundary-layer pores.
    pub ambient_pores: u64,
    /// Throats between a main and a BL pore (the drying interface).
    pub interface_throats: u64,
    /// All pores.
    pub total_pores: u64,
    /// All throats.
    pub total_throats: u64,
    /// Main pores per particle.
    pub pores_per_particle: f64,
    /// Main throats per particle.
    pub throats_per_particle: f64,
    /// Sum of main cell volumes (m^3).
    pub main_cell_volume: f64,
    /// Sum of main void volumes (m^3): the initial liquid volume.
    pub main_void_volume: f64,
    /// Network porosity = main void volume / main cell volume.
    pub network_porosity: f64,
    /// Volume of the aggregate box: box width x depth x aggregate height H (m^3), the volume
    /// thesis 4.2 uses for porosity (H from the bottom and top spheres).
    pub aggregate_volume: f64,
    /// Main-network void volume / aggregate volume (-): Tab. 4.5's porosity read as the pore
    /// volume of the main network (cells touching a boundary-layer sphere are not main, so the
    /// void at the top surface is not counted).
    pub void_porosity: f64,
    /// 1 - (sum of the main spheres' volumes) / aggregate volume (-), for comparison.
    pub solid_porosity: f64,
    /// Aggregate height H (m).
    pub aggregate_height: f64,
    /// Main pores' volume-equivalent radius (3 V / 4 pi)^(1/3) of the void volume (m).
    pub pore_radius: Summary,
    /// Main throats' entry capillary radius (m).
    pub entry_radius: Summary,
    /// Main throats' void-area-equivalent radius sqrt(A_f / pi) (m).
    pub void_area_radius: Summary,
    /// Main throats' mass-transfer radius sqrt(|S| / pi) (m): Tab. 4.9's "mass transfer".
    pub mass_transfer_radius: Summary,
    /// Main interior throats only (no wall vertex): entry radius (m).
    pub entry_radius_interior: Summary,
    /// How all entry radii were obtained (whole network).
    pub entry_radius_counts: EntryRadiusCounts,
    /// Throat lengths raised to the floor.
    pub floored_lengths: u64,
    /// Cells with an unsolvable power centre.
    pub degenerate_cells: u64,
}

/// Computes the statistics of `net`.
pub fn compute(net: &PoreNetwork) -> NetworkStatistics {
    let main_pores: Vec<_> = net
        .pores
        .iter()
        .filter(|p| p.region == Region::Main)
        .collect();
    let main_throats: Vec<_> = net
        .throats
        .iter()
        .filter(|t| net.is_main_throat(t))
        .collect();
    let interface = net
        .throats
        .iter()
        .filter(|t| {
            let r = t.pores.map(|p| net.pores[p as usize].region);
            r[0] != r[1]
        })
        .count();
    let particles = u64::from(net.main_sphere_count);
    let cell: f64 = main_pores.iter().map(|p| p.cell_volume).sum();
    let void: f64 = main_pores.iter().map(|p| p.void_volume).sum();
    let aggregate_volume = (net.box_max[0] - net.box_min[0])
        * (net.box_max[1] - net.box_min[1])
        * net.aggregate_height;
    let solid: f64 = net.spheres[..net.main_sphere_count as usize]
        .iter()
        .map(|s| 4.0 / 3.0 * PI * s.radius.powi(3))
        .sum();
    let fraction_of_aggregate = |v: f64| {
        if aggregate_volume > 0.0 {
            v / aggregate_volume
        } else {
            0.0
        }
    };
    let per = |n: usize| {
        if particles > 0 {
            n as f64 / particles as f64
        } else {
            0.0
        }
    };
    NetworkStatistics {
        particles,
        boundary_layer_spheres: (net.spheres.len() as u64).saturating_sub(particles),
        hidden_spheres: net.hidden_spheres.len() as u64,
        main_pores: main_pores.len() as u64,
        main_throats: main_throats.len() as u64,
        boundary_layer_pores: (net.pores.len() - main_pores.len()) as u64,
        ambient_pores: net.pores.iter().filter(|p| p.ambient).count() as u64,
        interface_throats: interface as u64,
        total_pores: net.pores.len() as u64,
        total_throats: net.throats.len() as u64,
        pores_per_particle: per(main_pores.len()),
        throats_per_particle: per(main_throats.len()),
        main_cell_volume: cell,
        main_void_volume: void,
        network_porosity: if cell > 0.0 { void / cell } else { 0.0 },
        aggregate_volume,
        void_porosity: fraction_of_aggregate(void),
        solid_porosity: 1.0 - fraction_of_aggregate(solid),
        aggregate_height: net.aggregate_height,
        pore_radius: Summary::of(
            main_pores
                .iter()
                .map(|p| (3.0 * p.void_volume.max(0.0) / (4.0 * PI)).cbrt()),
        ),
        entry_radius: Summary::of(main_throats.iter().map(|t| t.entry_radius)),
        void_area_radius: Summary::of(main_throats.iter().map(|t| (t.void_area / PI).sqrt())),
        mass_transfer_radius: Summary::of(main_throats.iter().map(|t| (t.facet_area / PI).sqrt())),
        entry_radius_interior: Summary::of(
            main_throats
                .iter()
                .filter(|t| t.walls == 0)
                .map(|t| t.entry_radius),
        ),
        entry_radius_counts: net.entry_radius_counts,
        floored_lengths: net.floored_lengths,
        degenerate_cells: net.degenerate_cells,
    }
}
