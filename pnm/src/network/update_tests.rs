//! The update against the from-scratch build (the oracle) and against the builder's assembly
//! of the same cells.

use super::*;
use crate::network::build::assemble;
use crate::network::compare::compare;
use crate::network::fixtures::relaxed_random_packing;
use geometry::random::SplitMix64;

fn network(n: usize, seed: u64) -> (PoreNetwork, NetworkConfig) {
    let packing = relaxed_random_packing(n, [1.5e-3, 1.5e-3, 2.0e-3], 0.5, seed, 2000);
    let cfg = NetworkConfig::default();
    (PoreNetwork::build(&packing, &cfg, None).unwrap(), cfg)
}

fn mean_radius(net: &PoreNetwork) -> f64 {
    let main = &net.spheres[..net.main_sphere_count as usize];
    main.iter().map(|s| s.radius).sum::<f64>() / main.len() as f64
}

/// `amplitude` x mean radius random moves of a `fraction` of the main spheres, inside the box.
fn moved(net: &PoreNetwork, rng: &mut SplitMix64, fraction: f64, amplitude: f64) -> Vec<f64> {
    let r = mean_radius(net);
    let mut out = Vec::new();
    for s in &net.spheres[..net.main_sphere_count as usize] {
        let go = rng.next_f64() < fraction;
        for k in 0..3 {
            let d = if go {
                rng.uniform(-amplitude, amplitude) * r
            } else {
                0.0
            };
            out.push((s.centre[k] + d).clamp(net.box_min[k], net.box_max[k]));
        }
    }
    out
}

impl NetworkUpdater {
    /// The builder's assembly of the updater's current cells.
    fn assembled(&self) -> PoreNetwork {
        let tri = self.triangulation.triangulation();
        assemble(
            &self.layout,
            &tri.cells,
            &tri.hidden,
            &self.cfg,
            &mut StageTimings::default(),
        )
        .unwrap()
    }
}

/// After every update the network is bit for bit the builder's assembly of the updated
/// cells, and the from-scratch network of the moved spheres to 1e-12 relative, through
/// in-place updates, flips and rebuilds.
#[test]
fn updates_equal_the_builders_assembly_and_the_scratch_build() {
    let (mut net, cfg) = network(60, 23);
    let mut up = NetworkUpdater::new(&net, &cfg, 0.0).unwrap();
    let mut rng = SplitMix64::new(4);
    let (mut in_place, mut flipped, mut rebuilt) = (0, 0, 0);
    let mut worst = 0.0f64;
    for round in 0..24 {
        let amplitude = [1e-4, 2e-2, 0.3][round / 8];
        let positions = moved(&net, &mut rng, 0.4, amplitude);
        let before = net.clone();
        let u = up.update(&mut net, &positions).unwrap();
        assert!(u.moved_spheres > 0);
        assert_eq!(
            net,
            up.assembled(),
            "round {round}: not the builder's assembly"
        );
        let scratch = from_scratch(&net, &cfg).unwrap();
        let d = compare(&net, &scratch).unwrap_or_else(|e| panic!("round {round}: {e}"));
        assert!(d.relative < 1e-12, "round {round}: {d:?}");
        worst = worst.max(d.relative);
        assert_eq!(net.hidden_spheres, scratch.hidden_spheres);
        assert_eq!(net.entry_radius_counts, scratch.entry_radius_counts);
        assert_eq!(net.floored_lengths, scratch.floored_lengths);
        assert_eq!(net.degenerate_cells, scratch.degenerate_cells);
        match (&u.origins, u.rebuild) {
            (None, _) => {
                in_place += 1;
                assert_eq!(net.pores.len(), before.pores.len());
                assert_eq!(u.topology_changes(), 0);
            }
            (Some(origins), reason) => {
                if reason.is_some() {
                    rebuilt += 1;
                } else {
                    flipped += 1;
                }
                assert_eq!(origins.len(), net.pores.len());
                // A kept pore has the vertex set of its old pore; the count of new and gone
                // pores adds up.
                let mut kept = 0;
                for (p, o) in origins.iter().enumerate() {
                    if let PoreOrigin::Kept(q) = o {
                        let mut a = net.pores[p].vertices.map(|v| format!("{v:?}"));
                        let mut b = before.pores[*q as usize].vertices.map(|v| format!("{v:?}"));
                        a.sort();
                        b.sort();
                        assert_eq!(a, b);
                        kept += 1;
                    }
                }
                assert_eq!(u.created_pores, net.pores.len() - kept);
                assert_eq!(u.removed_pores, before.pores.len() - kept);
                assert!(u.topology_changes() > 0);
            }
        }
    }
    eprintln!(
        "{in_place} in place, {flipped} flipped, {rebuilt} rebuilt; largest difference {worst:e}"
    );
    assert!(
        in_place > 0 && flipped > 0 && rebuilt > 0,
        "{in_place} {flipped} {rebuilt}"
    );
}

#[test]
fn spheres_within_the_threshold_stay_and_errors_change_nothing() {
    let (mut net, cfg) = network(30, 5);
    let r = mean_radius(&net);
    let mut up = NetworkUpdater::new(&net, &cfg, 1e-3 * r).unwrap();
    let original = net.clone();
    let mut positions: Vec<f64> = net.spheres[..30].iter().flat_map(|s| s.centre).collect();
    positions[3 * 7] += 0.5e-3 * r;
    let u = up.update(&mut net, &positions).unwrap();
    assert_eq!(u.moved_spheres, 0);
    assert!((u.largest_lag - 0.5e-3 * r).abs() < 1e-9 * r);
    assert_eq!(net, original);
    positions[3 * 7] += 1e-3 * r;
    let u = up.update(&mut net, &positions).unwrap();
    assert_eq!(u.moved_spheres, 1);
    assert_eq!(net.spheres[7].centre[0], positions[21]);
    let before = net.clone();
    let mut bad = positions.clone();
    bad[5] = f64::NAN;
    assert!(matches!(
        up.update(&mut net, &bad),
        Err(UpdateError::NotFinite { particle: 1, .. })
    ));
    bad[5] = net.box_max[2] + 1.0;
    assert!(matches!(
        up.update(&mut net, &bad),
        Err(UpdateError::OutsideBox { particle: 1, .. })
    ));
    assert!(matches!(
        up.update(&mut net, &positions[1..]),
        Err(UpdateError::PositionCount { .. })
    ));
    assert_eq!(net, before);
}

#[test]
fn a_network_of_another_configuration_is_refused() {
    let (net, cfg) = network(30, 5);
    let other = NetworkConfig {
        entry_radius_tolerance: 1e-2,
        ..cfg
    };
    let err = NetworkUpdater::new(&net, &other, 0.0)
        .err()
        .expect("refused");
    assert!(matches!(err, UpdateError::NotTheNetwork { .. }), "{err}");
}

/// The structure check of a restored updater passes what updates made and names the tables a
/// corrupted checkpoint could break.
#[test]
fn the_restored_state_check_passes_updates_and_names_broken_tables() {
    let (mut net, cfg) = network(40, 9);
    let mut up = NetworkUpdater::new(&net, &cfg, 0.0).unwrap();
    let mut rng = SplitMix64::new(2);
    for _ in 0..4 {
        let positions = moved(&net, &mut rng, 0.5, 2e-2);
        up.update(&mut net, &positions).unwrap();
        up.check_structure(&net).unwrap();
    }
    let broken = |f: &dyn Fn(&mut NetworkUpdater)| {
        let mut copy = up.clone();
        f(&mut copy);
        copy.check_structure(&net).unwrap_err()
    };
    let err = broken(&|u| u.state.cell_of_pore.swap(0, 1));
    assert!(
        matches!(err, RestoredStateError::CellOfPore { .. }),
        "{err}"
    );
    let err = broken(&|u| u.state.pore_of_cell[0] = 1 << 30);
    assert!(
        matches!(err, RestoredStateError::CellOfPore { .. }),
        "{err}"
    );
    let err = broken(&|u| {
        u.state.source.pop();
    });
    assert!(matches!(err, RestoredStateError::Length { .. }), "{err}");
    let err = broken(&|u| {
        u.initial.push([0.0; 3]);
    });
    assert!(matches!(err, RestoredStateError::Length { .. }), "{err}");
    let mut other = net.clone();
    other.pores.pop();
    let err = up.check_structure(&other).unwrap_err();
    assert!(
        matches!(
            err,
            RestoredStateError::Length { .. } | RestoredStateError::Network(_)
        ),
        "{err}"
    );
}
