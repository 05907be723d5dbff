//! Adapter from the network stage's [`PoreNetwork`] to the drying stage's [`DryingNetwork`].
//!
//! Pores keep their ids (so `Dryer::liquid_pressures` lines up with the network's pores for the
//! force stage); throats keep their order. Mapping: pore void volume, power-centre z, region and
//! ambient flag; throat pores, entry radius, facet area, void area and length; height = the main
//! aggregate height H.
//!
//! Void volume is cell minus solid volume and goes negative where spheres overlap strongly
//! (docs/network.md); a pore cannot hold negative liquid, so such pores get volume 0 (they empty
//! in a zero-length step). [`negative_void_pores`] counts them so callers can report it.

use super::network::{DryingNetwork, DryingPore, DryingThroat};
use crate::network::PoreNetwork;

/// The drying view of `net` (see the module docs).
pub fn from_pore_network(net: &PoreNetwork) -> DryingNetwork {
    let pores = net
        .pores
        .iter()
        .map(|p| DryingPore {
            volume: p.void_volume.max(0.0),
            position: p.position,
            region: p.region,
            ambient: p.ambient,
        })
        .collect();
    let throats = net
        .throats
        .iter()
        .map(|t| DryingThroat {
            pores: t.pores,
            entry_radius: t.entry_radius,
            facet_area: t.facet_area,
            void_area: t.void_area,
            length: t.length,
        })
        .collect();
    DryingNetwork {
        pores,
        throats,
        height: net.aggregate_height,
    }
}

/// Number of pores whose void volume is negative (set to 0 by [`from_pore_network`]).
pub fn negative_void_pores(net: &PoreNetwork) -> usize {
    net.pores.iter().filter(|p| p.void_volume < 0.0).count()
}

impl DryingNetwork {
    /// The drying view of a built pore network; see [`from_pore_network`].
    pub fn from_pore_network(net: &PoreNetwork) -> Self {
        from_pore_network(net)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drying::{Dryer, PoreState};
    use crate::network::fixtures::relaxed_random_packing;
    use crate::network::Region;
    use run_config::{DryingConfig, NetworkConfig};

    #[test]
    fn adapter_maps_every_pore_and_throat_field() {
        let packing = relaxed_random_packing(30, [1.5e-3, 1.5e-3, 2.0e-3], 0.5, 23, 2000);
        let net = PoreNetwork::build(&packing, &NetworkConfig::default(), None).unwrap();
        let d = from_pore_network(&net);
        assert_eq!(d.pores.len(), net.pores.len());
        assert_eq!(d.throats.len(), net.throats.len());
        assert_eq!(d.height, net.aggregate_height);
        assert!(d.pores.iter().any(|p| p.region == Region::BoundaryLayer));
        assert!(d.pores.iter().any(|p| p.ambient));
        for (a, b) in d.pores.iter().zip(&net.pores) {
            assert_eq!(a.volume, b.void_volume.max(0.0));
            assert_eq!(a.position, b.position);
            assert_eq!(a.ambient, b.ambient);
            assert_eq!(a.region, b.region);
        }
        for (a, b) in d.throats.iter().zip(&net.throats) {
            assert_eq!(a.pores, b.pores);
            assert_eq!(a.entry_radius, b.entry_radius);
            assert_eq!(a.facet_area, b.facet_area);
            assert_eq!(a.void_area, b.void_area);
            assert_eq!(a.length, b.length);
        }
        // Non-overlapping spheres: no void volume is clamped.
        assert_eq!(negative_void_pores(&net), 0);
        d.validate().unwrap();
    }

    /// A Mono 100-like fixture network dries completely, one pore per step, and the evaporated
    /// mass equals the initial liquid mass.
    #[test]
    fn adapted_mono100_fixture_dries_to_zero_with_mass_balance() {
        let packing = relaxed_random_packing(100, [3e-3, 3e-3, 4.5e-3], 0.50, 100, 3000);
        let net = PoreNetwork::build(&packing, &NetworkConfig::default(), None).unwrap();
        let cfg = DryingConfig::default();
        let mut dryer = Dryer::new(from_pore_network(&net), &cfg).unwrap();
        let initial = dryer.main_volume() * cfg.liquid_density_kg_m3;
        assert!(dryer.saturation() == 1.0);
        let mut last_time = 0.0;
        while let Some(r) = dryer.step() {
            let r = r.unwrap();
            assert!(r.time >= last_time && r.saturation >= 0.0);
            last_time = r.time;
        }
        assert!(dryer.is_dry());
        assert_eq!(dryer.saturation(), 0.0);
        assert_eq!(dryer.steps(), net.main_pore_count());
        assert!(dryer.pore_states().iter().all(|s| *s == PoreState::Empty));
        let evaporated = dryer.evaporated_mass();
        assert!(
            (evaporated - initial).abs() <= 1e-9 * initial,
            "evaporated {evaporated} kg vs initial liquid {initial} kg"
        );
        // Drying takes hours, not seconds or weeks (thesis Mono 100: ~4.2 h; model.md ~3.6 h).
        let hours = dryer.time() / 3600.0;
        assert!(hours > 0.5 && hours < 50.0, "drying time {hours} h");
    }
}
