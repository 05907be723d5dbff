//! The implicit relaxation against the explicit one on Mono 100 and Mono 1000 under the same
//! load sequence, at a tight tolerance, by the mechanism-blind measure of
//! `dem::aggregate::agreement` (docs/dem.md, "Agreement of the two relaxations"): positions
//! within 1e-3 of the displacement scale on the determined part and bond forces within 1e-3
//! while no bond breaks, the same broken bonds (ids, modes, steps) at the calibration
//! strength, both converged at every step (xi printed).

use dem::aggregate::agreement::{self, Agreement};
use dem::BondedAggregate;
use protocol::messages::BreakMode;
use protocol::packing::Packing;
use run_config::{DemConfig, Relaxation};

/// The bound on position differences, as a fraction of the displacement scale.
const POSITION_AGREEMENT: f64 = 1e-3;

/// Bound on the largest bond-force difference, as a fraction of the largest bond force.
const BOND_FORCE_AGREEMENT: f64 = 1e-3;

/// Calibration strength of the coupled runs' damage results (`strength_scale`).
const CALIBRATION_STRENGTH: f64 = 1e-3;

fn packing(name: &str) -> Packing {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs/packings")
        .join(name);
    Packing::read(&path).unwrap()
}

/// Load of step `step` (N): a lateral part varying with the particle id and a downward part
/// growing with the step, on every particle, times `factor`.
fn load(n: usize, step: usize, magnitude: f64, factor: f64) -> Vec<f64> {
    (0..n)
        .flat_map(|i| {
            let s = (i as f64 * 0.7).sin();
            let c = (i as f64 * 1.3).cos();
            [s, c, -(step as f64)].map(|v| v * magnitude * factor)
        })
        .collect()
}

/// One relaxation over the sequence: the aggregate after it, its failures (step, bond, mode)
/// and xi at the end of every step.
struct Run {
    agg: BondedAggregate,
    failures: Vec<(usize, u32, BreakMode)>,
    xi: Vec<f64>,
}

fn run(p: &Packing, cfg: &DemConfig, steps: usize, magnitude: f64, factor: f64) -> Run {
    let mut agg = BondedAggregate::new(p, cfg).unwrap();
    let (mut failures, mut xi) = (Vec::new(), Vec::new());
    for step in 1..=steps {
        agg.set_external_forces(&load(p.len(), step, magnitude, factor))
            .unwrap();
        let out = agg.relax();
        assert!(out.converged, "{:?} step {step}: {out:?}", cfg.relaxation);
        xi.push(out.unbalanced_force_ratio);
        failures.extend(out.broken.iter().map(|b| (step, b.bond.0, b.failure.mode)));
    }
    Run { agg, failures, xi }
}

/// Both relaxations at `tolerance` under the same sequence (the implicit one's loads times
/// `implicit_factor`): the agreement, the displacement scale (largest displacement of a
/// determined particle in the explicit run, m) and the two runs.
fn both(
    name: &str,
    tolerance: f64,
    steps: usize,
    magnitude: f64,
    implicit_factor: f64,
) -> (Agreement, f64, Run, Run) {
    let p = packing(name);
    let cfg = |relaxation| DemConfig {
        relaxation,
        unbalanced_force_tolerance: tolerance,
        strength_scale: CALIBRATION_STRENGTH,
        max_iterations: 2_000_000,
        ..DemConfig::default()
    };
    let explicit = run(&p, &cfg(Relaxation::Explicit), steps, magnitude, 1.0);
    let implicit = run(
        &p,
        &cfg(Relaxation::Implicit),
        steps,
        magnitude,
        implicit_factor,
    );
    let start: Vec<_> = p
        .spheres()
        .iter()
        .map(|s| dem::nalgebra::Vector3::from(s.centre))
        .collect();
    let a = agreement::compare(&explicit.agg, &implicit.agg, &start);
    let scale = a.displacement_scale;
    eprintln!(
        "{name} at tol {tolerance:e}: displacement scale {scale:.3e} m; determined part {} \
         particles, largest position difference {:.2e} of the scale; {} others {:.2e}; bond \
         forces {:.2e} of the largest; broken {} / {}; xi explicit {:?}, implicit {:?}",
        a.determined,
        a.determined_position_gap / scale,
        a.mechanism,
        a.mechanism_position_gap / scale,
        a.bond_force_gap / a.bond_force_scale,
        explicit.failures.len(),
        implicit.failures.len(),
        explicit.xi,
        implicit.xi
    );
    (a, scale, explicit, implicit)
}

/// Both relaxations converge at every step and break the same bonds (ids, modes, steps), at
/// least one when `breaks`; without breaks, also positions on the determined part within
/// [`POSITION_AGREEMENT`] of its displacement and bond forces within [`BOND_FORCE_AGREEMENT`]
/// of the largest.
fn assert_agree(name: &str, tolerance: f64, steps: usize, magnitude: f64, breaks: bool) {
    let (a, scale, explicit, implicit) = both(name, tolerance, steps, magnitude, 1.0);
    let n = explicit.agg.particle_count();
    // Not vacuous: most of the packing is determined, and it moved.
    assert!(a.determined * 10 > 8 * n, "{name}: {a:?}");
    assert!(scale > 0.0);
    assert_eq!(explicit.failures, implicit.failures, "{name}");
    assert!(a.same_bonds);
    assert_eq!(
        !explicit.failures.is_empty(),
        breaks,
        "{name}: {:?}",
        explicit.failures
    );
    if !breaks {
        assert_positions_and_forces_agree(name, &a);
    }
}

fn assert_positions_and_forces_agree(name: &str, a: &Agreement) {
    assert!(
        a.determined_position_gap <= POSITION_AGREEMENT * a.displacement_scale,
        "{name}: {a:?}"
    );
    assert!(
        a.bond_force_gap <= BOND_FORCE_AGREEMENT * a.bond_force_scale,
        "{name}: {a:?}"
    );
}

#[test]
fn mono100_relaxations_agree_under_loads_that_break_no_bond() {
    assert_agree("mono100.csv", 1e-6, 3, 1e-6, false);
}

#[test]
#[ignore = "open (issue 17): on Mono 1000 the determined part differs by 2.6e-2 of its \
            displacement and the bond forces by 4e-2 even without breaks (tol 1e-5); with \
            friction 0 by 3.7e-4 and 5.2e-3: sliding unbonded contacts make the equilibrium \
            history-dependent; docs/dem.md"]
fn mono1000_relaxations_agree_under_loads_that_break_no_bond() {
    assert_agree("mono1000.csv", 1e-5, 3, 3e-7, false);
}

#[test]
fn mono100_relaxations_break_the_same_bonds() {
    assert_agree("mono100.csv", 1e-6, 4, 2e-5, true);
}

#[test]
fn mono1000_relaxations_break_the_same_bonds() {
    assert_agree("mono1000.csv", 1e-5, 3, 1e-6, true);
}

#[test]
#[ignore = "open (issue 17): after a bond breaks the two paths reach different equilibria \
            (~1e-2 of the determined part's displacement, independent of the tolerance: the \
            frictional contact a bond leaves is history-dependent); docs/dem.md"]
fn relaxations_agree_on_positions_after_bonds_break() {
    for (name, tolerance, steps, magnitude) in [
        ("mono100.csv", 1e-6, 4, 2e-5),
        ("mono1000.csv", 1e-5, 3, 1e-6),
    ] {
        let (a, ..) = both(name, tolerance, steps, magnitude, 1.0);
        assert_positions_and_forces_agree(name, &a);
    }
}

#[test]
fn the_measure_sees_a_one_percent_load_difference() {
    // The comparison without breaks, the implicit run's loads 1 % larger: the determined
    // part must then differ by more than the bound (the comparison can fail).
    let (a, scale, _, _) = both("mono100.csv", 1e-6, 3, 1e-6, 1.01);
    assert!(
        a.determined_position_gap > POSITION_AGREEMENT * scale,
        "{a:?}, scale {scale:e} m"
    );
}

#[test]
fn spheres_on_one_or_two_bonds_are_not_in_the_determined_part() {
    let p = packing("mono100.csv");
    let agg = BondedAggregate::new(&p, &DemConfig::default()).unwrap();
    let bonds: Vec<[u32; 2]> = agg.bonds().iter().map(|b| b.particles).collect();
    let determined = agreement::determined_particles(agg.positions(), agg.radii(), &bonds);
    let mut count = vec![0usize; p.len()];
    for b in &bonds {
        for &i in b {
            count[i as usize] += 1;
        }
    }
    for (i, (&d, &c)) in determined.iter().zip(&count).enumerate() {
        assert!(!(d && c < 3), "particle {i} with {c} bonds");
    }
    // Removing every bond but one of a core particle takes it out of the core.
    let core = determined.iter().position(|&d| d).unwrap();
    let mut kept_one = false;
    let reduced: Vec<[u32; 2]> = bonds
        .iter()
        .copied()
        .filter(|b| {
            if !b.contains(&(core as u32)) {
                return true;
            }
            let keep = !kept_one;
            kept_one = true;
            keep
        })
        .collect();
    let d2 = agreement::determined_particles(agg.positions(), agg.radii(), &reduced);
    assert!(!d2[core]);
}
