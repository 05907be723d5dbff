//! Statistics of a network in the form of thesis Tab. 4.5 (counts, porosity) and Tab. 4.9
//! (mean, SD, COV of pore and throat radii), over the main network.

use super::build::side_by_side;
use super::{EntryRadiusCounts, NetworkSphere, Pore, PoreNetwork, Region, Throat};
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
        Self::of_slice(&values.into_iter().collect::<Vec<f64>>())
    }

    /// Summary of the values of a slice (all zero for an empty one).
    pub fn of_slice(values: &[f64]) -> Self {
        let mut first = FirstPass::new();
        for &v in values {
            first.push(v);
        }
        first.summary(values)
    }
}

/// The first pass of [`Summary::of_slice`] (count, sum, smallest and largest value), value by
/// value, so that a sample gathered in pieces needs only the second pass (the deviations from
/// the mean) once it is whole: the same operations in the same order, so the same bits.
#[derive(Clone, Copy, Debug)]
pub(crate) struct FirstPass {
    n: u64,
    sum: f64,
    min: f64,
    max: f64,
}

impl FirstPass {
    /// No values yet.
    pub(crate) fn new() -> Self {
        FirstPass {
            n: 0,
            sum: 0.0,
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
        }
    }

    /// The next value.
    #[inline]
    pub(crate) fn push(&mut self, v: f64) {
        self.n += 1;
        self.sum += v;
        self.min = self.min.min(v);
        self.max = self.max.max(v);
    }

    /// The summary of `values`, the values pushed, in order (the second pass).
    pub(crate) fn summary(&self, values: &[f64]) -> Summary {
        let n = self.n;
        if n == 0 {
            return Summary::default();
        }
        let mean = self.sum / n as f64;
        let mut sum2 = 0.0;
        for &v in values {
            sum2 += (v - mean) * (v - mean);
        }
        let sd = (sum2 / n as f64).sqrt();
        Summary {
            count: n,
            mean,
            sd,
            cov_percent: if mean != 0.0 { 100.0 * sd / mean } else { 0.0 },
            min: self.min,
            max: self.max,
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
    let mut acc = Accumulator::new();
    acc.pores(&net.pores);
    acc.throats(&net.throats);
    acc.finish(
        &Totals {
            spheres: &net.spheres,
            main_sphere_count: net.main_sphere_count,
            hidden_spheres: net.hidden_spheres.len(),
            box_min: net.box_min,
            box_max: net.box_max,
            aggregate_height: net.aggregate_height,
            entry_radius_counts: net.entry_radius_counts,
            floored_lengths: net.floored_lengths,
            degenerate_cells: net.degenerate_cells,
        },
        1,
    )
}

/// The fields of the network the statistics need besides its pores and throats.
pub(crate) struct Totals<'a> {
    pub spheres: &'a [NetworkSphere],
    pub main_sphere_count: u32,
    pub hidden_spheres: usize,
    pub box_min: [f64; 3],
    pub box_max: [f64; 3],
    pub aggregate_height: f64,
    pub entry_radius_counts: EntryRadiusCounts,
    pub floored_lengths: u64,
    pub degenerate_cells: u64,
}

/// The statistics gathered from the pores and then the throats, in id order and in any number
/// of slices (the streamed build feeds them chunk by chunk): the sums run in id order and the
/// summaries keep their samples, so the numbers are those of one pass over the whole network,
/// bit for bit.
pub(crate) struct Accumulator {
    /// Each pore's region (the throats are classified by their pores').
    regions: Vec<Region>,
    ambient_pores: u64,
    main_cell_volume: f64,
    main_void_volume: f64,
    /// Main pores' volume-equivalent radii.
    pore_radius: Vec<f64>,
    total_throats: u64,
    interface_throats: u64,
    /// Main throats' entry radii, those of the main throats without a wall vertex, void-area
    /// and mass-transfer radii.
    entry_radius: Vec<f64>,
    interior_entry_radius: Vec<f64>,
    void_area_radius: Vec<f64>,
    mass_transfer_radius: Vec<f64>,
    /// The first passes of the summaries of the samples above, in their order.
    first: [FirstPass; 5],
}

/// The samples' indices in [`Accumulator::first`].
const PORE: usize = 0;
const ENTRY: usize = 1;
const INTERIOR: usize = 2;
const VOID_AREA: usize = 3;
const MASS_TRANSFER: usize = 4;

impl Accumulator {
    /// Nothing gathered yet.
    pub(crate) fn new() -> Self {
        // The starting value of `Iterator::sum` for f64, so the running sums are its sums.
        let zero: f64 = std::iter::empty::<f64>().sum();
        Accumulator {
            regions: Vec::new(),
            ambient_pores: 0,
            main_cell_volume: zero,
            main_void_volume: zero,
            pore_radius: Vec::new(),
            total_throats: 0,
            interface_throats: 0,
            entry_radius: Vec::new(),
            interior_entry_radius: Vec::new(),
            void_area_radius: Vec::new(),
            mass_transfer_radius: Vec::new(),
            first: [FirstPass::new(); 5],
        }
    }

    /// The next pores (all pores before the first throat).
    pub(crate) fn pores(&mut self, pores: &[Pore]) {
        for p in pores {
            self.regions.push(p.region);
            self.ambient_pores += u64::from(p.ambient);
            if p.region == Region::Main {
                self.main_cell_volume += p.cell_volume;
                self.main_void_volume += p.void_volume;
                let r = (3.0 * p.void_volume.max(0.0) / (4.0 * PI)).cbrt();
                self.pore_radius.push(r);
                self.first[PORE].push(r);
            }
        }
    }

    /// Room for `pores` pores' and `throats` throats' samples (virtual memory only until
    /// written; saves the vectors' regrowth copies).
    pub(crate) fn reserve(&mut self, pores: usize, throats: usize) {
        self.regions.reserve_exact(pores);
        self.pore_radius.reserve_exact(pores);
        self.entry_radius.reserve_exact(throats);
        self.interior_entry_radius.reserve_exact(throats);
        self.void_area_radius.reserve_exact(throats);
        self.mass_transfer_radius.reserve_exact(throats);
    }

    /// The next throats.
    pub(crate) fn throats(&mut self, throats: &[Throat]) {
        for t in throats {
            self.total_throats += 1;
            let r = t.pores.map(|p| self.regions[p as usize]);
            if r[0] != r[1] {
                self.interface_throats += 1;
            } else if r[0] == Region::Main {
                let (void, mass) = ((t.void_area / PI).sqrt(), (t.facet_area / PI).sqrt());
                self.entry_radius.push(t.entry_radius);
                self.first[ENTRY].push(t.entry_radius);
                if t.walls == 0 {
                    self.interior_entry_radius.push(t.entry_radius);
                    self.first[INTERIOR].push(t.entry_radius);
                }
                self.void_area_radius.push(void);
                self.first[VOID_AREA].push(void);
                self.mass_transfer_radius.push(mass);
                self.first[MASS_TRANSFER].push(mass);
            }
        }
    }

    /// The statistics of the network with these other fields; the summaries on up to
    /// `threads` threads (each summary is one sequential pass whichever thread runs it, so the
    /// numbers do not depend on the count).
    pub(crate) fn finish(self, net: &Totals, threads: usize) -> NetworkStatistics {
        let particles = u64::from(net.main_sphere_count);
        let main_pores = self.pore_radius.len();
        let main_throats = self.entry_radius.len();
        let (cell, void) = (self.main_cell_volume, self.main_void_volume);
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
        // The second passes in two groups of about the same number of samples.
        let first = &self.first;
        let entry = || {
            [
                first[PORE].summary(&self.pore_radius),
                first[ENTRY].summary(&self.entry_radius),
                first[INTERIOR].summary(&self.interior_entry_radius),
            ]
        };
        let areas = || {
            [
                first[VOID_AREA].summary(&self.void_area_radius),
                first[MASS_TRANSFER].summary(&self.mass_transfer_radius),
            ]
        };
        let (
            [void_area_radius, mass_transfer_radius],
            [pore_radius, entry_radius, entry_radius_interior],
        ) = side_by_side(threads > 1, areas, entry);
        NetworkStatistics {
            particles,
            boundary_layer_spheres: (net.spheres.len() as u64).saturating_sub(particles),
            hidden_spheres: net.hidden_spheres as u64,
            main_pores: main_pores as u64,
            main_throats: main_throats as u64,
            boundary_layer_pores: (self.regions.len() - main_pores) as u64,
            ambient_pores: self.ambient_pores,
            interface_throats: self.interface_throats,
            total_pores: self.regions.len() as u64,
            total_throats: self.total_throats,
            pores_per_particle: per(main_pores),
            throats_per_particle: per(main_throats),
            main_cell_volume: cell,
            main_void_volume: void,
            network_porosity: if cell > 0.0 { void / cell } else { 0.0 },
            aggregate_volume,
            void_porosity: fraction_of_aggregate(void),
            solid_porosity: 1.0 - fraction_of_aggregate(solid),
            aggregate_height: net.aggregate_height,
            pore_radius,
            entry_radius,
            void_area_radius,
            mass_transfer_radius,
            entry_radius_interior,
            entry_radius_counts: net.entry_radius_counts,
            floored_lengths: net.floored_lengths,
            degenerate_cells: net.degenerate_cells,
        }
    }
}
