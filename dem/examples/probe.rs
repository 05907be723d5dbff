use dem::BondedAggregate;
use protocol::packing::Packing;
use run_config::RunConfig;
fn main() {
    let dir = std::path::Path::new("/work/baseline/results/default");
    let cfg = RunConfig::read(&dir.join("config.toml")).unwrap();
    let packing = Packing::read(&dir.join("packing/packing.csv")).unwrap();
    let bytes = std::fs::read("/tmp/w17/m100.bin").unwrap();
    let n = packing.len();
    let forces: Vec<f64> = bytes[..3 * n * 8]
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
        .collect();
    for iters in [1u64, 2, 3, 4, 5, 6, 8, 10, 20] {
        let mut dem = cfg.dem.clone();
        dem.max_iterations = iters;
        let mut agg = BondedAggregate::new(&packing, &dem).unwrap();
        let before = agg.positions().to_vec();
        agg.set_external_forces(&forces).unwrap();
        let out = agg.relax();
        let moved = agg
            .positions()
            .iter()
            .zip(&before)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        println!(
            "{iters}: xi {:.3e} mean res {:.3e} mean F {:.3e} fact {} max moved {:.3e}",
            out.unbalanced_force_ratio,
            out.mean_unbalanced_force,
            out.mean_interaction_force,
            out.factorizations,
            moved
        );
    }
}
