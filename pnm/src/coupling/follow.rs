//! Two-way coupling on the PNM side (model.md section 9): the network follows the DEM's
//! centres (`network::update`), the liquid is carried over to it (`drying::transfer`), and the
//! mass ledger initial = remaining + evaporated + adjustment is checked after every update and
//! every drying step.

use super::followed::LastUpdate;
use super::{CouplingError, PnmSide};
use crate::drying::{from_pore_network, PoreSource, Slices};
use crate::network::update::{NetworkUpdate, NetworkUpdater, PoreOrigin};
use run_config::NetworkConfig;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// What following the particles did over a run (two-way coupling): `network_updates.json`
/// and the summaries of `run.json` and `damage.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateTotals {
    /// Displacement threshold, m: a sphere farther than this from its network centre moves.
    pub displacement_threshold_m: f64,
    /// Coupling steps whose positions changed the network.
    pub updates: u64,
    /// Of these, updates that changed the topology (flips or a rebuild).
    pub topology_updates: u64,
    /// Sphere moves applied (summed over the updates).
    pub moved_spheres: u64,
    /// Facets whose local regularity was tested.
    pub checked_facets: u64,
    /// 2-3 and 3-2 flips.
    pub flips: u64,
    /// Triangulations built from scratch.
    pub rebuilds: u64,
    /// Pores created plus pores removed.
    pub topology_changes: u64,
    /// Pores recomputed.
    pub recomputed_pores: u64,
    /// Throats recomputed.
    pub recomputed_throats: u64,
    /// New pores located by nearest power centre (no old cell contained their centroid).
    pub location_fallbacks: u64,
    /// Liquid mass at the start of the run, kg.
    pub initial_liquid_kg: f64,
    /// Liquid mass the transfers booked, kg, signed and cumulative (model.md section 9).
    pub liquid_adjustment_kg: f64,
    /// |adjustment| / initial liquid mass.
    pub liquid_adjustment_relative: f64,
    /// Transfers in which a draining pore was clamped.
    pub clamped_transfers: u64,
    /// Old clusters no new pore inherited (their liquid booked), summed over the transfers.
    pub vanished_clusters: u64,
    /// Largest |initial - remaining - evaporated - adjustment| / initial seen after any
    /// update or drying step.
    pub largest_balance_error: f64,
    /// Largest distance between a DEM centre and the network centre left in place, m.
    pub largest_lag_m: f64,
    /// Seconds: regularity checks, flips or rebuilds, pore and throat geometry, state transfer
    /// (the dryer rebuilt on the new network, its vapour system solved).
    pub seconds: UpdateSeconds,
}

/// Wall-clock seconds of the updates, by part.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateSeconds {
    /// Orientation and local regularity checks.
    pub checks: f64,
    /// Flips or rebuilds.
    pub repair: f64,
    /// Pores and throats.
    pub geometry: f64,
    /// Liquid state transfer and the dryer on the new network.
    pub transfer: f64,
}

/// The geometry following of two-way coupling.
pub(super) struct Follow {
    pub(super) updater: NetworkUpdater,
    pub(super) totals: UpdateTotals,
    /// Topology changes of the updates not yet reported with a drying step.
    pub(super) unreported: u64,
    /// What the dryer of the last update was built from (checkpoints, `followed.rs`).
    pub(super) last_update: Option<LastUpdate>,
}

impl PnmSide {
    /// From now on [`PnmSide::set_positions`] makes the network the network of the DEM's
    /// centres (spheres farther than `cfg.displacement_threshold_m` from their network centre
    /// move) and carries the liquid over (two-way coupling, model.md section 9). `cfg` must be
    /// the `[network]` configuration the network was built with (checked).
    pub fn follow_positions(&mut self, cfg: &NetworkConfig) -> Result<(), CouplingError> {
        let threshold = cfg.displacement_threshold_m;
        let updater = NetworkUpdater::new(&self.network, cfg, threshold)?;
        self.follow = Some(Follow {
            updater,
            totals: UpdateTotals {
                displacement_threshold_m: threshold,
                initial_liquid_kg: self.dryer.initial_liquid_mass(),
                ..UpdateTotals::default()
            },
            unreported: 0,
            last_update: None,
        });
        Ok(())
    }

    /// What following the particles did so far; `None` without [`PnmSide::follow_positions`].
    pub fn update_totals(&self) -> Option<&UpdateTotals> {
        self.follow.as_ref().map(|f| &f.totals)
    }

    /// The topology changes of the network updates not yet taken (0 without any): the caller
    /// reports them with the next drying step.
    pub fn take_topology_changes(&mut self) -> u64 {
        self.follow
            .as_mut()
            .map_or(0, |f| std::mem::take(&mut f.unreported))
    }

    /// |initial - remaining - evaporated - adjustment| / initial of the dryer now.
    pub fn balance_error(&self) -> f64 {
        let d = &self.dryer;
        let remaining = d.liquid_volumes().iter().sum::<f64>() * d.constants().liquid_density;
        let initial = d.initial_liquid_mass();
        (initial - remaining - d.evaporated_mass() - d.liquid_adjustment_mass()).abs() / initial
    }

    /// Two-way: records the balance error after a drying step (nothing in one-way runs).
    pub(super) fn check_balance(&mut self) {
        if self.follow.is_some() {
            let e = self.balance_error();
            if let Some(f) = self.follow.as_mut() {
                f.totals.largest_balance_error = f.totals.largest_balance_error.max(e);
            }
        }
    }

    /// [`PnmSide::set_positions`] in two-way mode (`values` already checked): the displacement
    /// from the packing, then the network of the new centres and the liquid carried over.
    pub(super) fn follow_to(&mut self, values: &[f64]) -> Result<(), CouplingError> {
        let Some(follow) = self.follow.as_mut() else {
            return Ok(());
        };
        let packing = follow.updater.packing_centres();
        for ((p, x), c) in self
            .positions
            .iter_mut()
            .zip(values.chunks_exact(3))
            .zip(packing)
        {
            *p = [x[0], x[1], x[2]];
            let d = [0, 1, 2].map(|i| x[i] - c[i]);
            let distance = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            self.largest_displacement = self.largest_displacement.max(distance);
        }
        let update = follow.updater.update(&mut self.network, values)?;
        let t = &mut follow.totals;
        t.largest_lag_m = t.largest_lag_m.max(update.largest_lag);
        if !update.changed() {
            return Ok(());
        }
        t.updates += 1;
        t.topology_updates += u64::from(update.topology_changed());
        t.moved_spheres += update.moved_spheres as u64;
        t.checked_facets += update.checked_facets as u64;
        t.flips += update.flips as u64;
        t.rebuilds += u64::from(update.rebuild.is_some());
        t.topology_changes += update.topology_changes() as u64;
        t.recomputed_pores += update.recomputed_pores as u64;
        t.recomputed_throats += update.recomputed_throats as u64;
        t.location_fallbacks += update.location_fallbacks as u64;
        t.seconds.checks += update.timings.checks;
        t.seconds.repair += update.timings.repair;
        t.seconds.geometry += update.timings.geometry;
        follow.unreported += update.topology_changes() as u64;
        self.carry_over(&update)
    }

    /// Applies a network update: the dryer on the new network with the liquid carried over,
    /// the profile slices of the new pores.
    fn carry_over(&mut self, update: &NetworkUpdate) -> Result<(), CouplingError> {
        let start = Instant::now();
        let sources = pore_sources(update);
        let (dryer, transfer) = self
            .dryer
            .carry_over(
                from_pore_network(&self.network),
                sources.as_deref(),
                &self.drying,
            )
            .map_err(CouplingError::Transfer)?;
        self.dryer = dryer;
        // The slices of the new power centres and void volumes.
        self.slices = Slices::bottom_up(self.dryer.network(), self.drying.profile_slices);
        let balance = self.balance_error();
        let adjustment = self.dryer.liquid_adjustment_mass();
        if let Some(f) = self.follow.as_mut() {
            let t = &mut f.totals;
            t.liquid_adjustment_kg = adjustment;
            t.liquid_adjustment_relative = adjustment.abs() / t.initial_liquid_kg;
            t.clamped_transfers += u64::from(transfer.clamped_clusters > 0);
            t.vanished_clusters += transfer.vanished_clusters as u64;
            t.largest_balance_error = t.largest_balance_error.max(balance);
            t.seconds.transfer += start.elapsed().as_secs_f64();
            f.record_update(&self.dryer, &transfer, &self.profiles);
        }
        Ok(())
    }
}

/// Where each pore of an updated network takes its liquid state from (`None`: the same pores
/// as before the update).
fn pore_sources(update: &NetworkUpdate) -> Option<Vec<PoreSource>> {
    update.origins.as_ref().map(|o| {
        o.iter()
            .map(|&x| match x {
                PoreOrigin::Kept(p) => PoreSource::Kept(p),
                PoreOrigin::Contained(p) => PoreSource::Contained(p),
            })
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::super::StepForces;
    use super::*;
    use crate::drying::StepRecord;
    use crate::forces::ForceOptions;
    use crate::network::compare::compare;
    use crate::network::fixtures::relaxed_random_packing;
    use crate::network::update::from_scratch;
    use crate::network::PoreNetwork;
    use geometry::random::SplitMix64;
    use run_config::DryingConfig;

    fn side(cfg: &NetworkConfig) -> PnmSide {
        let packing = relaxed_random_packing(40, [1.5e-3, 1.5e-3, 2.0e-3], 0.5, 23, 2000);
        let net = PoreNetwork::build(&packing, cfg, None).unwrap();
        PnmSide::new(net, &DryingConfig::default(), ForceOptions::default()).unwrap()
    }

    fn centres(s: &PnmSide) -> Vec<f64> {
        s.positions().iter().flatten().copied().collect()
    }

    /// Runs to dry, handing `positions(step)` in before every drain, as `pnm-proc serve` does.
    fn run(
        s: &mut PnmSide,
        mut positions: impl FnMut(&PnmSide, u64) -> Vec<f64>,
        mut after: impl FnMut(&PnmSide),
    ) -> (Vec<StepRecord>, Vec<StepForces>) {
        let (mut records, mut forces) = (Vec::new(), vec![s.forces().unwrap()]);
        let mut k = 1;
        while !s.dryer().is_dry() {
            let x = positions(s, k);
            s.set_positions(&x).unwrap();
            after(s);
            records.extend(s.drain(0.0).unwrap());
            after(s);
            forces.push(s.forces().unwrap());
            k += 1;
        }
        (records, forces)
    }

    /// Positions that never leave the packing: following them is the one-way run, step by step
    /// and bit for bit (drying steps, profiles, forces), with no update and an empty ledger.
    #[test]
    fn unmoved_positions_give_the_one_way_run() {
        let cfg = NetworkConfig::default();
        let mut one = side(&cfg);
        let mut two = side(&cfg);
        two.follow_positions(&cfg).unwrap();
        let packing = centres(&one);
        let a = run(&mut one, |_, _| packing.clone(), |_| {});
        let b = run(&mut two, |_, _| packing.clone(), |_| {});
        assert_eq!(a, b);
        assert_eq!(one.profiles().profiles, two.profiles().profiles);
        let t = two.update_totals().unwrap();
        assert_eq!((t.updates, t.liquid_adjustment_kg), (0, 0.0));
        assert_eq!(two.take_topology_changes(), 0);
        assert!(one.update_totals().is_none());
    }

    /// Random moves of a growing share of a sphere radius during the whole drying: after every
    /// update the network is the from-scratch network of the moved centres (1e-12 relative),
    /// the ledger balances the liquid to 1e-9 after every update and every drying step, cells
    /// flip, and the booked mass stays a small share of the liquid.
    #[test]
    fn moved_spheres_give_the_scratch_network_and_the_ledger_balances() {
        let cfg = NetworkConfig {
            displacement_threshold_m: 0.0,
            ..NetworkConfig::default()
        };
        let mut s = side(&cfg);
        s.follow_positions(&cfg).unwrap();
        let packing = centres(&s);
        let net0 = s.network().clone();
        let radius = net0.spheres[0].radius;
        let mut rng = SplitMix64::new(9);
        // Each sphere drifts along its own direction, up to 0.15 radius by the end.
        let dir: Vec<f64> = packing.iter().map(|_| rng.uniform(-1.0, 1.0)).collect();
        let pores = net0.main_pore_count() as f64;
        let mut worst_network = 0.0f64;
        let mut worst_balance = 0.0f64;
        let mut updates = 0;
        run(
            &mut s,
            |_, k| {
                let share = 0.15 * (k as f64 / pores).min(1.0);
                packing
                    .iter()
                    .zip(&dir)
                    .enumerate()
                    .map(|(i, (x, d))| {
                        let lo = net0.box_min[i % 3];
                        let hi = net0.box_max[i % 3];
                        (x + share * radius * d).clamp(lo, hi)
                    })
                    .collect()
            },
            |s| {
                worst_balance = worst_balance.max(s.balance_error());
                let t = s.update_totals().unwrap();
                if t.updates > updates {
                    updates = t.updates;
                    let scratch = from_scratch(s.network(), &cfg).unwrap();
                    let d = compare(s.network(), &scratch).unwrap();
                    worst_network = worst_network.max(d.relative);
                    assert_eq!(s.dryer().network().pores.len(), s.network().pores.len());
                }
            },
        );
        let t = s.update_totals().unwrap();
        eprintln!("{t:#?}\nnetwork {worst_network:e}, balance {worst_balance:e}");
        assert!(worst_network < 1e-12, "{worst_network:e}");
        assert!(worst_balance < 1e-9, "{worst_balance:e}");
        assert!(t.largest_balance_error < 1e-9);
        assert!(t.flips + t.rebuilds > 0 && t.topology_changes > 0, "{t:?}");
        assert!(t.updates > 10);
        assert!(t.liquid_adjustment_relative < 1e-2, "{t:?}");
        assert_eq!(
            t.liquid_adjustment_kg,
            s.dryer().liquid_adjustment_mass(),
            "the totals carry the dryer's ledger"
        );
        // Dry: everything is evaporated or booked.
        let initial = s.dryer().initial_liquid_mass();
        let rest = initial - s.dryer().evaporated_mass() - t.liquid_adjustment_kg;
        assert!(rest.abs() < 1e-9 * initial);
    }

    /// On a real network following drifting spheres (cells flip on the way), the transfer
    /// that keeps the dryer's topology-only part gives, at every update, the dryer a full
    /// rebuild gives bit for bit (state bytes, field, rates), and every later step of both
    /// agrees at some of them: what two-way checkpoints rely on (docs/two-way.md).
    #[test]
    fn the_in_place_transfer_equals_the_rebuild_on_a_moving_network() {
        use crate::drying::transfer::{assert_same_dryer, assert_same_to_dry};
        use crate::drying::Dryer;
        let cfg = NetworkConfig {
            displacement_threshold_m: 0.0,
            ..NetworkConfig::default()
        };
        let dcfg = DryingConfig::default();
        let packing = relaxed_random_packing(40, [1.5e-3, 1.5e-3, 2.0e-3], 0.5, 23, 2000);
        let mut net = PoreNetwork::build(&packing, &cfg, None).unwrap();
        let mut updater = NetworkUpdater::new(&net, &cfg, 0.0).unwrap();
        let mut dryer = Dryer::new(from_pore_network(&net), &dcfg).unwrap();
        let start: Vec<f64> = net.spheres[..net.main_sphere_count as usize]
            .iter()
            .flat_map(|s| s.centre)
            .collect();
        let radius = net.spheres[0].radius;
        let mut rng = SplitMix64::new(5);
        let dir: Vec<f64> = start.iter().map(|_| rng.uniform(-1.0, 1.0)).collect();
        let (mut kept, mut flipped, mut k) = (0, 0, 0);
        while !dryer.is_dry() {
            k += 1;
            let share = 0.15 * (k as f64 / 150.0).min(1.0);
            let x: Vec<f64> = start
                .iter()
                .zip(&dir)
                .enumerate()
                .map(|(i, (x, d))| {
                    (x + share * radius * d).clamp(net.box_min[i % 3], net.box_max[i % 3])
                })
                .collect();
            let update = updater.update(&mut net, &x).unwrap();
            let sources = pore_sources(&update);
            flipped += usize::from(sources.is_some());
            let new = from_pore_network(&net);
            let (fast, _) = dryer
                .carry_over(new.clone(), sources.as_deref(), &dcfg)
                .unwrap();
            let (full, _) = dryer
                .carry_over_rebuilt(new, sources.as_deref(), &dcfg)
                .unwrap();
            kept += usize::from(std::sync::Arc::ptr_eq(fast.pattern(), dryer.pattern()));
            if k == 30 || k == 90 {
                let (again, _) = dryer
                    .carry_over(from_pore_network(&net), sources.as_deref(), &dcfg)
                    .unwrap();
                assert_same_to_dry(again, full);
            } else {
                assert_same_dryer(&fast, &full);
            }
            dryer = fast;
            if let Some(r) = dryer.step() {
                r.unwrap();
            }
        }
        assert!(flipped > 0, "the drift flips cells");
        assert!(
            kept > k / 2,
            "the topology-only part is kept: {kept} of {k}"
        );
    }

    /// A two-way run of the packing mapped by x -> `scale` x + `shift` (box, walls and
    /// boundary layer follow: they come from the packing's extents and the thickness), with
    /// the same drift field mapped alike: drying steps, forces and the ledger.
    fn mapped_run(scale: f64, shift: [f64; 3]) -> (Vec<StepRecord>, Vec<StepForces>, f64) {
        let packing = relaxed_random_packing(40, [1.5e-3, 1.5e-3, 2.0e-3], 0.5, 23, 2000);
        let spheres: Vec<protocol::packing::Sphere> = packing
            .spheres()
            .iter()
            .map(|s| protocol::packing::Sphere {
                centre: [0, 1, 2].map(|k| scale * s.centre[k] + shift[k]),
                radius: scale * s.radius,
            })
            .collect();
        let packing = protocol::packing::Packing::new(spheres).unwrap();
        let cfg = NetworkConfig {
            displacement_threshold_m: 0.0,
            boundary_layer_thickness: scale * NetworkConfig::default().boundary_layer_thickness,
            ..NetworkConfig::default()
        };
        let net = PoreNetwork::build(&packing, &cfg, None).unwrap();
        let mut s = PnmSide::new(net, &DryingConfig::default(), ForceOptions::default()).unwrap();
        s.follow_positions(&cfg).unwrap();
        let start = centres(&s);
        let radius = s.network().spheres[0].radius;
        let mut rng = SplitMix64::new(9);
        let dir: Vec<f64> = start.iter().map(|_| rng.uniform(-1.0, 1.0)).collect();
        let (records, forces) = run(
            &mut s,
            |_, k| {
                let share = 0.1 * (k as f64 / 200.0).min(1.0);
                start
                    .iter()
                    .zip(&dir)
                    .map(|(x, d)| x + share * radius * d)
                    .collect()
            },
            |_| {},
        );
        let t = s.update_totals().unwrap();
        assert!(t.topology_changes > 0, "the drift flips cells: {t:?}");
        (records, forces, t.liquid_adjustment_kg)
    }

    fn close(a: f64, b: f64, scale: f64) -> bool {
        (a - b).abs() <= 1e-9 * scale.abs()
    }

    /// Moving every sphere (so the walls and the boundary layer) by one vector changes the
    /// two-way run only by rounding: the same pores empty in the same order, times, forces and
    /// ledger agree to 1e-9 of their scale.
    #[test]
    fn a_translated_two_way_run_is_the_same_run() {
        let (ra, fa, la) = mapped_run(1.0, [0.0; 3]);
        let (rb, fb, lb) = mapped_run(1.0, [0.7e-3, -1.3e-3, 2.1e-3]);
        assert_eq!(ra.len(), rb.len());
        for (a, b) in ra.iter().zip(&rb) {
            assert_eq!(a.invaded_pore, b.invaded_pore, "step {}", a.step);
            assert!(close(a.time, b.time, a.time), "step {}", a.step);
            assert!(close(a.saturation, b.saturation, 1.0));
        }
        let fmax = fa.iter().map(|f| f.statistics.max).fold(0.0, f64::max);
        for (a, b) in fa.iter().zip(&fb) {
            for (x, y) in a.forces.main.iter().zip(&b.forces.main) {
                assert!(close(*x, *y, fmax), "{x:e} vs {y:e}");
            }
        }
        let rho_v = DryingConfig::default().liquid_density_kg_m3 * 1e-9;
        assert!(close(la, lb, rho_v), "{la:e} vs {lb:e}");
    }

    /// Scaling every length by 2 (a power of two, so every product, sum and square root of
    /// the geometry scales without rounding and the exact predicates see the same signs):
    /// the same invaded-pore sequence, drying time x 4 (liquid ~ l^3, conductance A / L ~ l),
    /// forces x 2 (pressure ~ 1 / l over areas ~ l^2), ledger x 8.
    #[test]
    fn a_two_way_run_scaled_by_two_dries_four_times_longer() {
        let (ra, fa, la) = mapped_run(1.0, [0.0; 3]);
        let (rb, fb, lb) = mapped_run(2.0, [0.0; 3]);
        assert_eq!(ra.len(), rb.len());
        for (a, b) in ra.iter().zip(&rb) {
            assert_eq!(a.invaded_pore, b.invaded_pore, "step {}", a.step);
            assert!(close(4.0 * a.time, b.time, b.time), "step {}", a.step);
            assert!(close(a.saturation, b.saturation, 1.0));
        }
        let fmax = fa.iter().map(|f| f.statistics.max).fold(0.0, f64::max);
        for (a, b) in fa.iter().zip(&fb) {
            for (x, y) in a.forces.main.iter().zip(&b.forces.main) {
                assert!(close(2.0 * x, *y, 2.0 * fmax), "{x:e} vs {y:e}");
            }
        }
        assert!(la != 0.0);
        assert!(close(8.0 * la, lb, 8.0 * la), "{la:e} vs {lb:e}");
    }
}
