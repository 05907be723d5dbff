//! Thesis behaviour of the TPNM drying on a real generated network (thesis 4.3, Fig. 4.11 and
//! 4.13): the Mono 100 packing that dem-proc generates from `configs/mono100.toml` (committed as
//! `configs/packings/mono100.csv`, which is also its boundary-layer source, 2.4 mm thick), its
//! triangulation network, dried to S = 0 with the default (Tab. 4.6) conditions.
//!
//! Asserted, qualitatively as the thesis states it:
//! - a long first drying period: the rate when S passes 0.5 is within 10 % of the rate when S
//!   passes 0.9, and still at least 80 % of the initial rate;
//! - the liquid stays in one main cluster: MLC ratio >= 0.9 at every step while S >= 0.4;
//! - mass balance over the whole run and that the run ends dry.
//!
//! Measured on this network (the packing regenerated for issue 18, docs/packing.md): rate ratio
//! S=0.5 / S=0.9 = 0.97, 0.91 of the initial rate, smallest MLC ratio above S = 0.4 is 0.938,
//! drying time 3.5 h (thesis: around 4.2 h for the small monodisperse aggregates).

use pnm::drying::{Dryer, DryingNetwork};
use pnm::network::PoreNetwork;
use protocol::packing::Packing;
use run_config::RunConfig;
use std::path::Path;

fn mono100_network() -> (DryingNetwork, RunConfig) {
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let cfg = RunConfig::read(&configs.join("mono100.toml")).expect("configs/mono100.toml");
    let packing =
        Packing::read(&configs.join("packings/mono100.csv")).expect("configs/packings/mono100.csv");
    assert_eq!(
        cfg.network.boundary_layer_packing, "packings/mono100.csv",
        "thesis 4.2: the small aggregates' boundary layer is the Mono 100 packing"
    );
    let bl = Packing::read(&configs.join(&cfg.network.boundary_layer_packing)).expect("BL packing");
    let net = PoreNetwork::build(&packing, &cfg.network, Some(&bl)).expect("network");
    (DryingNetwork::from_pore_network(&net), cfg)
}

#[test]
fn mono100_has_a_long_first_drying_period_and_one_main_liquid_cluster() {
    let (net, cfg) = mono100_network();
    let mut dryer = Dryer::new(net, &cfg.drying).expect("dryer");
    let initial_rate = dryer.evaporation_rate();
    let initial_mass = dryer.liquid_total() * cfg.drying.liquid_density_kg_m3;
    let (mut rate_09, mut rate_05) = (None, None);
    let mut min_mlc_above_04 = f64::INFINITY;
    let mut evaporated = 0.0;
    while let Some(r) = dryer.step() {
        let r = r.expect("step");
        evaporated += r.evaporation_rate * r.dt;
        // The rate of the interval during which S passed the mark.
        if r.saturation <= 0.9 && rate_09.is_none() {
            rate_09 = Some(r.evaporation_rate);
        }
        if r.saturation <= 0.5 && rate_05.is_none() {
            rate_05 = Some(r.evaporation_rate);
        }
        if r.saturation >= 0.4 {
            min_mlc_above_04 = min_mlc_above_04.min(r.mlc_ratio);
        }
    }
    assert!(dryer.is_dry());
    assert!(
        (evaporated - initial_mass).abs() <= 1e-9 * initial_mass,
        "mass balance: evaporated {evaporated} kg of {initial_mass} kg"
    );
    let (rate_09, rate_05) = (
        rate_09.expect("S passed 0.9"),
        rate_05.expect("S passed 0.5"),
    );
    eprintln!(
        "Mono 100: {} steps, {:.2} h, rate S=1 {initial_rate:.3e}, S=0.9 {rate_09:.3e}, \
         S=0.5 {rate_05:.3e} kg/s, min MLC ratio for S >= 0.4: {min_mlc_above_04:.3}",
        dryer.steps(),
        dryer.time() / 3600.0
    );
    assert!(
        (rate_05 / rate_09 - 1.0).abs() <= 0.10,
        "first drying period: rate at S = 0.5 {rate_05:e} vs S = 0.9 {rate_09:e}"
    );
    assert!(
        rate_05 >= 0.8 * initial_rate,
        "first drying period: rate at S = 0.5 {rate_05:e} vs initial {initial_rate:e}"
    );
    assert!(
        min_mlc_above_04 >= 0.9,
        "MLC ratio fell to {min_mlc_above_04} while S >= 0.4"
    );
}
