//! BondedAggregate against statics with known answers.

use dem::contact::{normal_stiffness, wall_stiffness};
use dem::nalgebra::Vector3;
use dem::BondedAggregate;
use protocol::messages::BreakMode;
use protocol::packing::{Packing, Sphere};
use run_config::{ContactAfterBreak, DemConfig, Relaxation};
use std::f64::consts::PI;

/// Both ways of reaching an equilibrium: every statics test runs on each.
const RELAXATIONS: [Relaxation; 2] = [Relaxation::Explicit, Relaxation::Implicit];

/// Spheres stacked on the z axis, each touching the one below, the first on z = 0.
fn column(radii: &[f64]) -> Packing {
    let mut z = 0.0;
    let spheres = radii
        .iter()
        .map(|&r| {
            let s = Sphere {
                centre: [0.0, 0.0, z + r * (1.0 - 1e-9)],
                radius: r,
            };
            z += 2.0 * r * (1.0 - 1e-9);
            s
        })
        .collect();
    Packing::new(spheres).unwrap()
}

/// Centre distance of two packing spheres (m).
fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (Vector3::from(a) - Vector3::from(b)).norm()
}

fn tight() -> DemConfig {
    DemConfig {
        unbalanced_force_tolerance: 1e-6,
        ..DemConfig::default()
    }
}

#[test]
fn loaded_column_reaches_the_analytic_displacement() {
    // Bottom wall, then three bonds in series, with different radii: the top sphere sinks by
    // F (1/k_wall + 1/k_01 + 1/k_12) and the middle one by F (1/k_wall + 1/k_01).
    // Density scaling changes masses only, so both settings must reach the same statics.
    for relaxation in RELAXATIONS {
        for density_scaling in [true, false] {
            let cfg = DemConfig {
                density_scaling,
                relaxation,
                ..tight()
            };
            check_column(&cfg);
        }
    }
}

fn check_column(cfg: &DemConfig) {
    let radii = [0.5e-3, 0.3e-3, 0.4e-3];
    let packing = column(&radii);
    let mut agg = BondedAggregate::new(&packing, cfg).unwrap();
    assert_eq!(agg.bond_count(), 2);
    let before: Vec<Vector3<f64>> = agg.positions().to_vec();
    let f = 0.01;
    let mut forces = vec![0.0; 9];
    forces[8] = -f;
    agg.set_external_forces(&forces).unwrap();
    let out = agg.relax();
    assert!(out.converged, "{out:?}");
    assert!(out.broken.is_empty());
    let e = cfg.young_modulus;
    let kw = wall_stiffness(e, radii[0]);
    let k01 = normal_stiffness(e, radii[0], radii[1]);
    let k12 = normal_stiffness(e, radii[1], radii[2]);
    let expected = [f / kw, f / kw + f / k01, f / kw + f / k01 + f / k12];
    for (k, want) in expected.iter().enumerate() {
        let sink = before[k][2] - agg.positions()[k][2];
        assert!(
            (sink - want).abs() / want < 0.01,
            "sphere {k}: sank {sink:e} m, analytic {want:e} m"
        );
        // No lateral drift under an axial load.
        assert!(agg.positions()[k][0].abs() < 1e-3 * want);
    }
    // The bottom wall carries the whole load.
    let bottom = agg
        .walls()
        .iter()
        .find(|w| w.axis == 2 && !w.upper)
        .unwrap();
    assert!((bottom.force - f).abs() / f < 0.01, "{}", bottom.force);
}

#[test]
fn bond_breaks_in_tension_at_fn_max_under_a_slow_ramp() {
    // Equal and opposite pulls on the two spheres (walls cannot pull): bond tension = load.
    for relaxation in RELAXATIONS {
        tension_ramp(relaxation);
    }
}

fn tension_ramp(relaxation: Relaxation) {
    let r = 0.18e-3;
    let packing = column(&[r, r]);
    let cfg = DemConfig {
        max_iterations: 20_000,
        relaxation,
        ..tight()
    };
    let mut agg = BondedAggregate::new(&packing, &cfg).unwrap();
    assert_eq!(agg.bond_count(), 1);
    let fn_max = cfg.tensile_strength * PI * r * r;
    let weakest = agg.min_tensile_strength().expect("one bond");
    assert!((weakest - fn_max).abs() / fn_max < 1e-12);
    let mut broken_at = None;
    let mut calls = 0;
    let mut iterations = 0;
    // Quasi-static ramp: a step load overshoots its static value, so approach F_n,max in
    // steps of 0.05 up to 0.9, 0.01 up to 0.99, then 1e-4 up to 1.01.
    let coarse = (1..=18).map(|k| 0.05 * k as f64);
    let medium = (1..=9).map(|k| 0.9 + 0.01 * k as f64);
    let fine = (1..=200).map(|k| 0.99 + 1e-4 * k as f64);
    for fraction in coarse.chain(medium).chain(fine) {
        let load = fraction * fn_max;
        agg.set_external_forces(&[0.0, 0.0, -load, 0.0, 0.0, load])
            .unwrap();
        let out = agg.relax();
        calls += 1;
        iterations += out.iterations;
        if let Some(b) = out.broken.first() {
            assert_eq!(b.failure.mode, BreakMode::Tension);
            assert_eq!(b.particles, [0, 1]);
            assert!(
                (-b.failure.normal_force - fn_max).abs() / fn_max < 1e-3,
                "{b:?}"
            );
            broken_at = Some(load);
            break;
        }
        assert!(out.converged, "load {load}: {out:?}");
        assert!(out.max_bond_utilisation <= 1.0 + 1e-9);
    }
    let load = broken_at.expect("the bond must break");
    assert!(
        (load - fn_max).abs() / fn_max < 1e-3,
        "broke at {load} N, F_n,max {fn_max} N"
    );
    let damage = agg.damage();
    assert_eq!(
        (damage.initiated, damage.broken_tension, damage.broken_shear),
        (1, 1, 0)
    );
    assert_eq!(agg.bond_count(), 0);
    // The aggregate's record of its bonds and relaxations agrees with what the calls said.
    assert_eq!(
        agg.bonds(),
        &[dem::BondStatus {
            particles: [0, 1],
            broken: Some(BreakMode::Tension)
        }]
    );
    let r = agg.relaxations();
    assert_eq!((r.relaxations, r.iterations), (calls, iterations));
    assert_eq!(r.unconverged, 0);
}

#[test]
fn a_packing_without_bonds_has_no_weakest_bond_and_no_load_ratio() {
    // Two spheres far apart: nothing to bond, so Pi = max |F| / min F_n,max is undefined.
    let r = 0.3e-3;
    let packing = Packing::new(vec![
        Sphere {
            centre: [0.0, 0.0, r],
            radius: r,
        },
        Sphere {
            centre: [4.0 * r, 0.0, r],
            radius: r,
        },
    ])
    .unwrap();
    let mut agg = BondedAggregate::new(&packing, &tight()).unwrap();
    assert_eq!(agg.bonds_initiated(), 0);
    agg.set_external_forces(&[0.0, 0.0, -1e-4, 0.0, 0.0, -1e-4])
        .unwrap();
    assert_eq!(agg.max_external_force(), 1e-4);
    assert_eq!(agg.min_tensile_strength(), None);
    assert_eq!(agg.load_ratio(), None);
    assert_eq!(agg.damage().damage_fraction, 0.0);
}

#[test]
fn external_forces_are_set_not_accumulated() {
    let packing = column(&[0.3e-3, 0.3e-3, 0.3e-3]);
    let cfg = tight();
    let forces = [0.0, 0.0, -1e-3, 0.0, 0.0, -2e-3, 0.0, 0.0, -3e-3];
    let mut once = BondedAggregate::new(&packing, &cfg).unwrap();
    once.set_external_forces(&forces).unwrap();
    once.relax();
    let mut twice = BondedAggregate::new(&packing, &cfg).unwrap();
    twice.set_external_forces(&forces).unwrap();
    twice.set_external_forces(&forces).unwrap();
    twice.relax();
    assert_eq!(once.positions(), twice.positions());
    // Pi = max |F| / min F_n,max.
    let fn_max = cfg.tensile_strength * PI * 0.3e-3f64.powi(2);
    let pi = once.load_ratio().expect("bonds were made");
    assert!((pi - 3e-3 / fn_max).abs() < 1e-12 * pi.abs().max(1.0));
}

#[test]
fn force_scale_multiplies_the_load() {
    let packing = column(&[0.3e-3, 0.3e-3]);
    let base = tight();
    let scaled = DemConfig {
        force_scale: 2.0,
        ..tight()
    };
    let mut a = BondedAggregate::new(&packing, &base).unwrap();
    let mut b = BondedAggregate::new(&packing, &scaled).unwrap();
    let before = a.positions()[1][2];
    a.set_external_forces(&[0.0, 0.0, 0.0, 0.0, 0.0, -2e-3])
        .unwrap();
    b.set_external_forces(&[0.0, 0.0, 0.0, 0.0, 0.0, -1e-3])
        .unwrap();
    a.relax();
    b.relax();
    let (da, db) = (before - a.positions()[1][2], before - b.positions()[1][2]);
    assert!((da - db).abs() / da < 1e-3, "{da:e} vs {db:e}");
}

#[test]
fn bad_force_vectors_are_refused() {
    let packing = column(&[0.3e-3, 0.3e-3]);
    let mut agg = BondedAggregate::new(&packing, &DemConfig::default()).unwrap();
    assert!(agg.set_external_forces(&[0.0; 5]).is_err());
    let err = agg
        .set_external_forces(&[0.0, 0.0, 0.0, 0.0, f64::NAN, 0.0])
        .unwrap_err()
        .to_string();
    assert!(err.contains("particle 1"), "{err}");
    let mut out = vec![0.0; 6];
    agg.write_positions(&mut out).unwrap();
    assert_eq!(out[5], agg.positions()[1][2]);
    assert!(agg.write_positions(&mut [0.0; 4]).is_err());
}

#[test]
fn generated_packing_under_uniform_load_balances_on_the_bottom_wall() {
    // Mono 37 from its config without its rattlers (a held rattler would anchor the
    // neighbours that come to rest on it, taking part of the load off the walls); every
    // particle pushed down by F. At equilibrium the bottom wall carries N F (internal forces
    // cancel, side walls act horizontally), to within the residual sum of resultants that xi
    // bounds.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/mono37.toml");
    let run = run_config::RunConfig::read(&path).unwrap();
    let g = dem::generate(&run.packing, &run.dem, run.run.seed).unwrap();
    let cfg = DemConfig {
        unbalanced_force_tolerance: 1e-4,
        ..DemConfig::default()
    };
    let all = g.packing.spheres();
    let touches = |i: usize| {
        (0..all.len()).any(|j| {
            j != i && distance(all[j].centre, all[i].centre) <= all[i].radius + all[j].radius
        })
    };
    let bonded: Vec<Sphere> = (0..all.len())
        .filter(|&i| touches(i))
        .map(|i| all[i])
        .collect();
    assert_eq!(all.len() - bonded.len(), g.report.rattlers);
    let mut agg = BondedAggregate::new(&Packing::new(bonded).unwrap(), &cfg).unwrap();
    assert_eq!(agg.bonds_initiated(), g.report.bonds_at_detection_factor_1);
    assert_eq!(agg.held().iter().filter(|&&h| h).count(), 0);
    let n = agg.particle_count();
    let f = 1e-4;
    let forces: Vec<f64> = (0..n).flat_map(|_| [0.0, 0.0, -f]).collect();
    agg.set_external_forces(&forces).unwrap();
    let out = agg.relax();
    assert!(out.converged, "{out:?}");
    assert!(out.broken.is_empty());
    assert!(out.max_bond_utilisation < 1.0);
    let bottom = agg
        .walls()
        .iter()
        .find(|w| w.axis == 2 && !w.upper)
        .unwrap();
    let total = n as f64 * f;
    assert!(
        (bottom.force - total).abs() / total < 1e-2,
        "bottom wall {} N, load {total} N",
        bottom.force
    );
}

#[test]
fn force_free_step_after_a_loaded_one_converges_and_returns_to_the_reference() {
    // The last coupling step of a drying run has no capillary force at all. xi (Eq. 6.10) is
    // then a ratio of two vanishing sums and stays of order 1; the absolute criterion (mean
    // unbalanced force below tol times the largest mean interaction force of an equilibrium
    // reached before) must end the relaxation, with the bonds back at their reference.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/mono37.toml");
    let run = run_config::RunConfig::read(&path).unwrap();
    let g = dem::generate(&run.packing, &run.dem, run.run.seed).unwrap();
    // `follow_cascades` refuses the absolute criterion only after a break: nothing breaks
    // here, so it must change nothing.
    for relaxation in RELAXATIONS {
        for follow_cascades in [false, true] {
            unload(&g.packing, relaxation, follow_cascades);
        }
    }
}

fn unload(packing: &Packing, relaxation: Relaxation, follow_cascades: bool) {
    let cfg = DemConfig {
        relaxation,
        follow_cascades,
        ..DemConfig::default()
    };
    let mut agg = BondedAggregate::new(packing, &cfg).unwrap();
    let n = agg.particle_count();
    // Downward load of 1e-4 N plus a lateral part that varies from particle to particle.
    let forces: Vec<f64> = (0..n)
        .flat_map(|i| {
            let s = (i as f64 * 0.7).sin();
            [2e-5 * s, -2e-5 * s, -1e-4]
        })
        .collect();
    agg.set_external_forces(&forces).unwrap();
    let loaded = agg.relax();
    assert!(loaded.converged && !loaded.converged_absolute, "{loaded:?}");
    // The scale of the absolute criterion is the mean interaction force of this equilibrium.
    let scale = agg.convergence_force_scale();
    assert_eq!(scale, loaded.mean_interaction_force);
    assert!(scale > 0.0);
    // The bonded reference is the bond lengths at bonding; positions alone can also change
    // through the aggregate's zero-stiffness mechanisms (bonds carry no moment, so a sphere
    // held by one or two bonds can roll about its neighbours), which unloading does not undo.
    let spheres = packing.spheres();
    let mut bonds = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            let d = distance(spheres[j].centre, spheres[i].centre);
            if d <= spheres[i].radius + spheres[j].radius {
                bonds.push((i, j, d));
            }
        }
    }
    assert_eq!(bonds.len(), agg.bonds_initiated());
    let stretch = |agg: &BondedAggregate| {
        let x = agg.positions();
        bonds
            .iter()
            .map(|&(i, j, d0)| ((x[j] - x[i]).norm() - d0).abs())
            .fold(0.0, f64::max)
    };
    let under_load = stretch(&agg);
    assert!(under_load > 0.0);
    agg.set_external_forces(&vec![0.0; 3 * n]).unwrap();
    let unloaded = agg.relax();
    assert!(unloaded.converged, "{unloaded:?}");
    if relaxation == Relaxation::Explicit {
        // Damped steps leave a residual of the order of the vanishing contact forces: only
        // the absolute criterion can end them. (The Newton iterations of the implicit
        // relaxation can also reach xi; the bound on the residual below holds for both.)
        assert!(
            unloaded.converged_absolute,
            "xi alone should not be met here: {unloaded:?}"
        );
    }
    assert!(
        unloaded.iterations < loaded.iterations.max(1000),
        "unloading took {} iterations, loading {}",
        unloaded.iterations,
        loaded.iterations
    );
    assert!(
        unloaded.mean_unbalanced_force < cfg.unbalanced_force_tolerance * scale,
        "{unloaded:?}"
    );
    let after = stretch(&agg);
    assert!(
        after < 0.05 * under_load,
        "after unloading the largest bond stretch is {after:e} m, under load {under_load:e} m"
    );
}

#[test]
fn particles_without_bonds_are_held_and_their_force_reported() {
    // A bonded pair on the bottom wall and a sphere touching nothing (a rattler) that gets an
    // upward force: without holding, it would leave through the open top and the relaxation
    // could never converge.
    let r = 0.3e-3;
    let mut spheres = column(&[r, r]).spheres().to_vec();
    spheres.push(Sphere {
        centre: [4.0 * r, 0.0, r],
        radius: r,
    });
    let packing = Packing::new(spheres).unwrap();
    let mut agg = BondedAggregate::new(&packing, &tight()).unwrap();
    assert_eq!(agg.bond_count(), 1);
    assert_eq!(agg.held(), &[false, false, true]);
    let before: Vec<Vector3<f64>> = agg.positions().to_vec();
    let f = 1e-4;
    agg.set_external_forces(&[0.0, 0.0, -f, 0.0, 0.0, -f, 0.0, 0.0, f])
        .unwrap();
    let out = agg.relax();
    assert!(out.converged, "{out:?}");
    assert_eq!(agg.positions()[2], before[2], "the rattler must not move");
    assert_eq!((out.held_particles, out.held_loaded), (1, 1));
    assert_eq!(out.held_max_force, f);
    // The bonded pair carries its load into the bottom wall as before.
    let bottom = agg
        .walls()
        .iter()
        .find(|w| w.axis == 2 && !w.upper)
        .unwrap();
    assert!(
        (bottom.force - 2.0 * f).abs() / (2.0 * f) < 1e-3,
        "{}",
        bottom.force
    );
}

#[test]
fn a_bond_over_its_strength_at_equilibrium_breaks_and_one_under_it_stays() {
    // Column of three spheres on the bottom wall, the top one smaller: both bonds carry the
    // same tension F at equilibrium under a pull F on the top sphere and a push F on the
    // bottom one, and F lies between their strengths (F_n,max ~ r_min^2). The weaker bond
    // must break: no accepted state keeps a bond over its strength (the implicit relaxation
    // evaluates its Newton iterates without breaking and breaks at the equilibrium). The
    // stronger one stays where the implicit relaxation carries it statically, at 0.8 of its
    // strength.
    let r = 0.18e-3;
    let packing = column(&[r, r, 0.8 * r]);
    for relaxation in RELAXATIONS {
        let cfg = DemConfig {
            relaxation,
            strength_scale: 1e-3,
            ..tight()
        };
        let mut agg = BondedAggregate::new(&packing, &cfg).unwrap();
        assert_eq!(agg.bond_count(), 2);
        let weak = agg.min_tensile_strength().expect("two bonds");
        let strong = weak / 0.64;
        let f = 0.8 * strong;
        assert!(f > weak);
        agg.set_external_forces(&[0.0, 0.0, -f, 0.0, 0.0, 0.0, 0.0, 0.0, f])
            .unwrap();
        let out = agg.relax();
        assert!(out.converged, "{relaxation:?}: {out:?}");
        assert_eq!(agg.bonds_over_strength(), vec![], "{relaxation:?}");
        let broken: Vec<_> = out.broken.iter().map(|b| b.particles).collect();
        assert!(broken.contains(&[1, 2]), "{relaxation:?}: {out:?}");
        assert!(out
            .broken
            .iter()
            .all(|b| b.failure.mode == BreakMode::Tension));
        if relaxation == Relaxation::Implicit {
            assert_eq!(broken, vec![[1, 2]], "{out:?}");
        }
    }
}

#[test]
fn a_particle_whose_last_bond_breaks_is_held_from_then_on() {
    // Pull the top sphere of a bonded pair up past F_n,max: its only bond breaks, and with
    // nothing left to hold it the pull is not applied any more; the relaxation converges
    // instead of letting the sphere fly off.
    let r = 0.18e-3;
    let packing = column(&[r, r]);
    let cfg = DemConfig {
        strength_scale: 1e-3,
        ..tight()
    };
    let mut agg = BondedAggregate::new(&packing, &cfg).unwrap();
    let pull = 2.0 * agg.min_tensile_strength().expect("one bond");
    agg.set_external_forces(&[0.0, 0.0, -pull, 0.0, 0.0, pull])
        .unwrap();
    let out = agg.relax();
    assert_eq!(out.broken.len(), 1, "{out:?}");
    assert_eq!(out.broken[0].failure.mode, BreakMode::Tension);
    assert_eq!(agg.held(), &[true, true]);
    assert!(out.converged, "{out:?}");
    assert_eq!((out.held_loaded, out.held_max_force), (2, pull));
    let gap = agg.positions()[1][2] - agg.positions()[0][2] - 2.0 * r;
    assert!(
        gap.abs() < 0.01 * r,
        "the spheres stay where the bond broke: gap {gap:e} m"
    );
}

#[test]
fn in_two_way_mode_an_unbonded_particle_in_contact_moves_under_its_contacts() {
    // Two touching spheres in a column on the bottom wall, too far apart for a bond
    // (bond_detection_factor < 1), both pushed down. Held as rattlers they take no force;
    // with release_touching (two-way coupling) each touches the other, so both move and the
    // bottom wall carries both loads.
    let r = 0.18e-3;
    let packing = column(&[r, r]);
    let cfg = DemConfig {
        bond_detection_factor: 0.99,
        ..tight()
    };
    let f = 1e-4;
    let load = [0.0, 0.0, -f, 0.0, 0.0, -f];
    let wall_force = |agg: &BondedAggregate| {
        agg.walls()
            .iter()
            .find(|w| w.axis == 2 && !w.upper)
            .unwrap()
            .force
    };
    let mut held = BondedAggregate::new(&packing, &cfg).unwrap();
    assert_eq!(held.bond_count(), 0);
    held.set_external_forces(&load).unwrap();
    let out = held.relax();
    assert_eq!((out.held_particles, out.held_loaded), (2, 2));
    assert_eq!(wall_force(&held), 0.0);

    let mut free = BondedAggregate::new(&packing, &cfg).unwrap();
    free.release_touching();
    free.set_external_forces(&load).unwrap();
    let out = free.relax();
    assert!(out.converged, "{out:?}");
    assert_eq!(free.held(), &[false, false]);
    assert_eq!((out.held_particles, out.held_loaded), (0, 0));
    assert!(
        (wall_force(&free) - 2.0 * f).abs() / (2.0 * f) < 1e-3,
        "the wall carries both loads: {} N",
        wall_force(&free)
    );
    assert!(
        free.positions()[1][2] < packing.spheres()[1].centre[2],
        "the top sphere sank"
    );
}

#[test]
fn in_two_way_mode_only_the_unbonded_particles_in_contact_move() {
    // The touching column of the test above, plus a third unbonded sphere beside the lower one,
    // 1e-3 r higher (off the bottom wall) with a gap of about 1e-4 r: near enough to be a pair
    // of the neighbour list, too far to touch. With release_touching the column moves under its
    // contacts; the third sphere touches nothing, so it stays held and its load is not applied:
    // each unbonded particle is decided by its own pairs.
    let r = 0.18e-3;
    let column = column(&[r, r]);
    let bottom = column.spheres()[0].centre;
    let mut spheres = column.spheres().to_vec();
    spheres.push(Sphere {
        centre: [
            bottom[0] + 2.0 * r * (1.0 + 1e-4),
            bottom[1],
            bottom[2] + 1e-3 * r,
        ],
        radius: r,
    });
    let packing = Packing::new(spheres).unwrap();
    let cfg = DemConfig {
        bond_detection_factor: 0.99,
        ..tight()
    };
    let f = 1e-4;
    let load = [0.0, 0.0, -f, 0.0, 0.0, -f, 0.0, 0.0, -f];
    let mut agg = BondedAggregate::new(&packing, &cfg).unwrap();
    assert_eq!(agg.bond_count(), 0);
    assert!(
        agg.interaction_count() >= 2,
        "the gap pair is in the neighbour list"
    );
    agg.release_touching();
    agg.set_external_forces(&load).unwrap();
    let out = agg.relax();
    assert!(out.converged, "{out:?}");
    assert_eq!(agg.held(), &[false, false, true]);
    assert_eq!((out.held_particles, out.held_loaded), (1, 1));
    let bottom_wall = agg
        .walls()
        .iter()
        .find(|w| w.axis == 2 && !w.upper)
        .unwrap()
        .force;
    assert!(
        (bottom_wall - 2.0 * f).abs() / (2.0 * f) < 1e-3,
        "the wall carries the column's two loads only: {bottom_wall} N"
    );
    assert_eq!(
        agg.positions()[2],
        Vector3::from(packing.spheres()[2].centre),
        "held in place"
    );
}

#[test]
fn one_and_two_threads_give_the_same_bytes() {
    // Mono 37 at the calibration strength under a load that grows step by step and breaks
    // bonds at its static equilibria, with the threads used from the first particle on:
    // positions, broken bonds and iteration counts must be the same bit for bit on 1 and 2
    // threads, for both relaxations. (A lateral part of 4e-5 N broke bonds on the packing of
    // issue 18 only on the damped dynamic path of the explicit relaxation at
    // tol = 1e-2; at its static equilibria, and at tol = 1e-5 on either path, no bond of steps
    // 2 to 6 reaches its strength: docs/dem.md, "Relaxation".)
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/mono37.toml");
    let run = run_config::RunConfig::read(&path).unwrap();
    let g = dem::generate(&run.packing, &run.dem, run.run.seed).unwrap();
    let n = g.packing.len();
    for relaxation in RELAXATIONS {
        let runs: Vec<_> = [1, 2]
            .into_iter()
            .map(|threads| {
                let cfg = DemConfig {
                    relaxation,
                    threads,
                    parallel_min_particles: 0,
                    strength_scale: 1e-3,
                    ..DemConfig::default()
                };
                let mut agg = BondedAggregate::new(&g.packing, &cfg).unwrap();
                let mut record = Vec::new();
                for step in 1..=6 {
                    let forces: Vec<f64> = (0..n)
                        .flat_map(|i| {
                            let s = (i as f64 * 0.7).sin();
                            [1e-4 * s, -1e-4 * s, -1e-4 * step as f64]
                        })
                        .collect();
                    agg.set_external_forces(&forces).unwrap();
                    let out = agg.relax();
                    assert!(out.converged, "{relaxation:?} step {step}: {out:?}");
                    assert_eq!(
                        agg.bonds_over_strength(),
                        vec![],
                        "{relaxation:?} step {step}"
                    );
                    record.push((out.iterations, out.broken.clone()));
                }
                let bits: Vec<u64> = agg
                    .positions()
                    .iter()
                    .flat_map(|x| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
                    .collect();
                (bits, record, agg.damage())
            })
            .collect();
        assert!(
            runs[0].2.broken_tension + runs[0].2.broken_shear > 0,
            "{relaxation:?}: the load should break bonds: {:?}",
            runs[0].2
        );
        assert!(runs[0] == runs[1], "{relaxation:?}: 1 and 2 threads differ");
    }
}

#[test]
fn an_aggregate_restored_from_its_serialised_state_continues_bit_for_bit() {
    // Checkpoints (docs/restart.md): the whole state (positions, velocities, bonds with their
    // shear histories, contacts, neighbour list, convergence scale; with the implicit
    // relaxation its solver, whose factor is made again from the saved matrix) goes through
    // bincode; the copy and the original then relax the same growing loads, which break
    // bonds, and must agree in every bit at every step. The implicit copy is taken at several
    // steps: with a factor carrying low-rank corrections, and after breaks (factor invalid).
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/mono37.toml");
    let run = run_config::RunConfig::read(&path).unwrap();
    let g = dem::generate(&run.packing, &run.dem, run.run.seed).unwrap();
    // Both contact rules after a break: with `reformed` the broken pairs' references move too.
    let mut final_positions = Vec::new();
    for (relaxation, copy_at, contact_after_break) in [
        (
            Relaxation::Explicit,
            vec![3],
            ContactAfterBreak::BondingOverlap,
        ),
        (Relaxation::Explicit, vec![3], ContactAfterBreak::Reformed),
        (
            Relaxation::Implicit,
            (1..11).collect(),
            ContactAfterBreak::BondingOverlap,
        ),
        (
            Relaxation::Implicit,
            (1..11).collect(),
            ContactAfterBreak::Reformed,
        ),
    ] {
        let cfg = DemConfig {
            max_iterations: 20_000,
            strength_scale: 1e-3,
            relaxation,
            contact_after_break,
            ..DemConfig::default()
        };
        let mut agg = BondedAggregate::new(&g.packing, &cfg).unwrap();
        let n = agg.particle_count();
        let load = |step: usize| -> Vec<f64> {
            let f = 2e-4 * (1.0 + step as f64);
            (0..n)
                .flat_map(|i| {
                    let s = if i % 2 == 0 { 1.0 } else { -1.0 };
                    [s * 0.7 * f, -s * 0.3 * f, -f * (1.0 + (i % 5) as f64)]
                })
                .collect()
        };
        let bits = |a: &BondedAggregate| -> Vec<u64> {
            a.positions()
                .iter()
                .flat_map(|p| p.iter().map(|v| v.to_bits()))
                .collect()
        };
        let mut copies: Vec<BondedAggregate> = Vec::new();
        let mut broken = 0;
        let mut corrected = 0;
        for step in 0..12 {
            if copy_at.contains(&step) {
                let bytes =
                    bincode::serde::encode_to_vec(&agg, bincode::config::standard()).unwrap();
                let (copy, _): (BondedAggregate, _) =
                    bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).unwrap();
                let work = |a: &BondedAggregate| a.implicit_work().map(|(stats, _)| stats);
                assert_eq!(work(&copy), work(&agg), "step {step}");
                copies.push(copy);
            }
            let terms_before = agg.implicit_work().map_or(0, |(s, _)| s.term_solves);
            agg.set_external_forces(&load(step)).unwrap();
            let x = agg.relax();
            broken += x.broken.len();
            corrected +=
                usize::from(agg.implicit_work().map_or(0, |(s, _)| s.term_solves) > terms_before);
            for (c, copy) in copies.iter_mut().enumerate() {
                copy.set_external_forces(&load(step)).unwrap();
                let y = copy.relax();
                assert_eq!(x, y, "{relaxation:?}: copy {c}, step {step}");
                assert_eq!(
                    bits(&agg),
                    bits(copy),
                    "{relaxation:?}: copy {c}, step {step}"
                );
                assert_eq!(agg.bonds(), copy.bonds());
                let work = |a: &BondedAggregate| a.implicit_work().map(|(stats, _)| stats);
                assert_eq!(work(copy), work(&agg), "step {step}");
            }
        }
        assert!(broken > 0, "{relaxation:?}: the loads must break bonds");
        if relaxation == Relaxation::Implicit {
            assert!(
                corrected > 0,
                "the implicit run must use low-rank corrections of a kept factor"
            );
        }
        let now = bincode::serde::encode_to_vec(&agg, bincode::config::standard()).unwrap();
        for copy in &copies {
            let again = bincode::serde::encode_to_vec(copy, bincode::config::standard()).unwrap();
            assert_eq!(again, now, "the states serialise to the same bytes");
        }
        final_positions.push(bits(&agg));
    }
    // The rule acted on these runs: each relaxation ends elsewhere under the other rule.
    assert_ne!(final_positions[0], final_positions[1], "explicit");
    assert_ne!(final_positions[2], final_positions[3], "implicit");
}

#[test]
fn a_first_load_in_one_jump_breaks_a_bond_that_the_ramped_load_leaves_intact() {
    // Two bonded spheres pulled apart by +-F, F = 0.8 F_n,max: at equilibrium the bond holds.
    // Applied in one jump, the damped explicit dynamics overshoot the static stretch (up to
    // twice it without damping) and break the bond; raised in equal increments, each relaxed,
    // the load reaches the same equilibrium with the bond intact, at the analytic stretch
    // F / k_n. The implicit relaxation solves for the equilibrium and holds it either way.
    let r = 0.18e-3;
    let packing = column(&[r, r]);
    let jump = |relaxation, increments| {
        let cfg = DemConfig {
            relaxation,
            max_iterations: 50_000,
            ..tight()
        };
        let mut agg = BondedAggregate::new(&packing, &cfg).unwrap();
        let f = 0.8 * agg.min_tensile_strength().expect("one bond");
        let out = agg
            .relax_ramped(&[0.0, 0.0, -f, 0.0, 0.0, f], increments)
            .unwrap();
        let gap = (agg.positions()[1] - agg.positions()[0]).norm();
        (agg, out, f, gap)
    };
    let (_, out, _, _) = jump(Relaxation::Explicit, 1);
    assert_eq!(out.broken.len(), 1, "the jump overshoots: {out:?}");
    let k = normal_stiffness(DemConfig::default().young_modulus, r, r);
    let reference = distance(packing.spheres()[0].centre, packing.spheres()[1].centre);
    for relaxation in RELAXATIONS {
        let increments = 300;
        let (agg, out, f, gap) = jump(relaxation, increments);
        assert!(out.broken.is_empty(), "{relaxation:?}: {out:?}");
        assert!(out.converged, "{relaxation:?}: {out:?}");
        assert!(out.max_bond_utilisation < 1.0, "{relaxation:?}: {out:?}");
        let stretch = gap - reference;
        assert!(
            (stretch - f / k).abs() / (f / k) < 1e-3,
            "{relaxation:?}: stretch {stretch} m, F / k_n {} m",
            f / k
        );
        // Every increment was a relaxation, and the outcome sums their iterations.
        let r = agg.relaxations();
        assert_eq!(r.relaxations, u64::from(increments));
        assert_eq!(r.iterations, out.iterations);
    }
    let (_, out, _, _) = jump(Relaxation::Implicit, 1);
    assert!(out.broken.is_empty(), "implicit, one jump: {out:?}");
}

#[test]
fn a_ramp_of_one_increment_is_one_relaxation_bit_for_bit() {
    let r = 0.18e-3;
    let packing = column(&[r, r, r]);
    let forces = [1e-4, 0.0, -2e-3, 0.0, 3e-5, 1e-3, -2e-5, 0.0, 5e-4];
    let cfg = DemConfig::default();
    let mut ramped = BondedAggregate::new(&packing, &cfg).unwrap();
    let a = ramped.relax_ramped(&forces, 1).unwrap();
    let mut plain = BondedAggregate::new(&packing, &cfg).unwrap();
    plain.set_external_forces(&forces).unwrap();
    let b = plain.relax();
    assert_eq!(a, b);
    let bits = |agg: &BondedAggregate| -> Vec<u64> {
        agg.positions()
            .iter()
            .flat_map(|p| p.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
            .collect()
    };
    assert_eq!(bits(&ramped), bits(&plain));
    // A bad vector is refused before anything is applied.
    assert!(ramped.relax_ramped(&[0.0; 3], 10).is_err());
    assert_eq!(ramped.relaxations().relaxations, 1);
}

/// Five touching spheres of radius `r` in the x-z plane, all but P on the bottom wall: Q (0)
/// against the x-min wall and U (1) beside it, P (2) on top of both (an equilateral triangle;
/// bonds Q-U, Q-P, U-P), and apart from them a bonded pair S (3, 4) against the x-max wall.
fn triangle_and_pair(r: f64) -> Packing {
    let d = 2.0 * r * (1.0 - 1e-9);
    let spheres = [
        [0.0, 0.0, r],
        [d, 0.0, r],
        [0.5 * d, 0.0, r + 0.5 * 3f64.sqrt() * d],
        [3.0 * d, 0.0, r],
        [4.0 * d, 0.0, r],
    ]
    .into_iter()
    .map(|centre| Sphere { centre, radius: r })
    .collect();
    Packing::new(spheres).unwrap()
}

#[test]
fn a_cascade_started_by_a_break_is_followed_to_its_end_with_follow_cascades() {
    // `triangle_and_pair`, all bonds of strength T (= F_n,max). P is pulled by F at 150 deg
    // from +x (up and towards the x-min wall), so U-P carries 1.15 F in tension and Q-P 0.58 F
    // in compression; Q and U are held on the bottom wall by 3 T each, and the pair S, apart,
    // is pressed onto it by A per sphere. Load 1 (ramped, as a run's first load): F = 0.75 T,
    // A = 1500 T: an equilibrium whose mean interaction force, the scale of the absolute
    // criterion, is ~400 T. Load 2, as a drying step in which the forces drop while a bond
    // fails: A = 30 T, F = 2.5 T. U-P breaks; P, held by Q-P alone (bonds carry no moment: a
    // mechanism), rolls about Q, from Q-P at 60 deg (perpendicular to F: no tension) to 90
    // deg, where P meets the x-min wall and Q-P carries 0.5 F = 1.25 T statically: Q-P breaks
    // at the end of that swing, thousands of iterations later, and P is held. During the
    // swing xi is 0.04-0.12 (P's residual ~2 T over five particles against contact forces of
    // ~10 T), while the mean residual is far below 0.01 x 400 T: the absolute criterion stops
    // the relaxation before the second break unless it is refused after the first. Both
    // relaxations must follow the cascade with `follow_cascades` and stop after the first
    // break without it (the implicit one's Newton steps cannot follow a rolling sphere: its
    // explicit finish does).
    let r = 0.18e-3;
    let packing = triangle_and_pair(r);
    let (q_p, u_p) = ([0, 2], [1, 2]);
    for relaxation in RELAXATIONS {
        let run = |follow_cascades: bool| {
            let cfg = DemConfig {
                relaxation,
                strength_scale: 1e-3,
                follow_cascades,
                ..DemConfig::default()
            };
            let mut agg = BondedAggregate::new(&packing, &cfg).unwrap();
            assert_eq!(agg.bond_count(), 4);
            let t = agg.min_tensile_strength().expect("four bonds");
            let load = |f: f64, a: f64| -> Vec<f64> {
                let (c, s) = (150f64.to_radians().cos(), 150f64.to_radians().sin());
                let anchor = 3.0 * t;
                // Q, U, P, then the pair.
                [
                    [0.0, 0.0, -anchor],
                    [0.0, 0.0, -anchor],
                    [c * f, 0.0, s * f],
                    [0.0, 0.0, -a],
                    [0.0, 0.0, -a],
                ]
                .concat()
            };
            let first = agg.relax_ramped(&load(0.75 * t, 1500.0 * t), 300).unwrap();
            assert!(first.converged && first.broken.is_empty(), "{first:?}");
            let scale = agg.convergence_force_scale();
            assert!(scale > 200.0 * t, "scale {scale:e} N, T {t:e} N");
            agg.set_external_forces(&load(2.5 * t, 30.0 * t)).unwrap();
            let second = agg.relax();
            (agg, second)
        };
        let (old, cut) = run(false);
        let cut_pairs: Vec<_> = cut.broken.iter().map(|b| b.particles).collect();
        assert_eq!(cut_pairs, vec![u_p], "{relaxation:?}: {cut:?}");
        assert!(
            cut.converged && cut.converged_absolute && cut.unbalanced_force_ratio >= 0.01,
            "{relaxation:?}: the absolute criterion, not xi, ended it: {cut:?}"
        );
        // P still hangs on Q-P.
        assert_eq!(old.held(), &[false; 5], "{relaxation:?}");
        let (new, followed) = run(true);
        let followed_pairs: Vec<_> = followed.broken.iter().map(|b| b.particles).collect();
        assert_eq!(
            followed_pairs,
            vec![u_p, q_p],
            "{relaxation:?}: {followed:?}"
        );
        assert!(
            followed.converged && !followed.converged_absolute,
            "{relaxation:?}: {followed:?}"
        );
        assert_eq!(
            new.held(),
            &[false, false, true, false, false],
            "{relaxation:?}"
        );
        assert!(new.bonds_over_strength().is_empty(), "{relaxation:?}");
        assert_eq!(followed.broken[1].failure.mode, BreakMode::Tension);
        // Q-P broke after a swing of P about Q (dynamic: its tension is also the centripetal
        // force), from 60 deg, thousands of steps after U-P (P is held where it was then).
        let (p, q) = (new.positions()[2], new.positions()[0]);
        let angle = (p[2] - q[2]).atan2(p[0] - q[0]).to_degrees();
        assert!(angle > 65.0, "{relaxation:?}: Q-P at {angle} deg");
        let swing = followed.broken[1].step - followed.broken[0].step;
        assert!(
            swing > 1000,
            "{relaxation:?}: Q-P broke {swing} steps after U-P"
        );
    }
}

#[test]
fn a_contact_broken_in_tension_is_re_formed_where_the_pair_opened_to() {
    // Column 0-1-2 on the bottom wall, radii r, r, 0.8 r; 2 is bonded to 1 at an overlap of
    // twice the stretch s_b = F / k_12 at which 1-2 breaks (F = its F_n,max; 0-1, on the larger
    // radius, holds 1 / 0.64 F). Load 1, ramped slowly (0 pushed down by P, 2 pulled up by P):
    // 1-2 breaks in tension at P = F, 2 has no bond left and is held where it broke, and 1
    // falls back by P (1/k_01 + 1/k_wall) = 1.5 F / k_01 > s_b: the pair opens past touching.
    // Load 2 (0 still pushed down by P, 1 pushed up by Q = 0.8 F): with the re-formed contact
    // (`reformed`, JCFpm) 1 meets 2 as soon as it is back at touching, and the contact carries
    // C = k_12 (u_1 - g) with g the gap at the end of load 1 and u_1 = (Q + k_12 g) /
    // (k_01 k_w / (k_01 + k_w) + k_12); the bottom wall then carries P - Q + C. With the
    // bonding overlap kept (`bonding-overlap`), 1 would have to rise by g + 2 s_b first, more
    // than Q lifts it: no contact, the wall carries P - Q. Both relaxations must give that.
    let r = 0.18e-3;
    let small = 0.8 * r;
    let cfg = |relaxation, contact_after_break| DemConfig {
        relaxation,
        contact_after_break,
        strength_scale: 1e-3,
        max_iterations: 50_000,
        ..tight()
    };
    let e = DemConfig::default().young_modulus;
    let (k01, k12, kw) = (
        normal_stiffness(e, r, r),
        normal_stiffness(e, r, small),
        wall_stiffness(e, r),
    );
    let f = DemConfig::default().tensile_strength * 1e-3 * PI * small * small;
    let overlap0 = 2.0 * f / k12;
    let z0 = r * (1.0 - 1e-9);
    let z1 = z0 + 2.0 * r * (1.0 - 1e-9);
    let z2 = z1 + r + small - overlap0;
    let packing = Packing::new(vec![
        Sphere {
            centre: [0.0, 0.0, z0],
            radius: r,
        },
        Sphere {
            centre: [0.0, 0.0, z1],
            radius: r,
        },
        Sphere {
            centre: [0.0, 0.0, z2],
            radius: small,
        },
    ])
    .unwrap();
    let mut contact_force = Vec::new();
    for relaxation in RELAXATIONS {
        for rule in [
            ContactAfterBreak::Reformed,
            ContactAfterBreak::BondingOverlap,
        ] {
            let mut agg = BondedAggregate::new(&packing, &cfg(relaxation, rule)).unwrap();
            assert_eq!(agg.bond_count(), 2);
            let coarse = (1..=18).map(|k| 0.05 * k as f64);
            let medium = (1..=9).map(|k| 0.9 + 0.01 * k as f64);
            let fine = (1..=200).map(|k| 0.99 + 1e-4 * k as f64);
            let mut broke_at = None;
            for fraction in coarse.chain(medium).chain(fine) {
                let p = fraction * f;
                agg.set_external_forces(&[0.0, 0.0, -p, 0.0, 0.0, 0.0, 0.0, 0.0, p])
                    .unwrap();
                let out = agg.relax();
                assert!(out.converged, "{relaxation:?} {rule:?} at {p}: {out:?}");
                if !out.broken.is_empty() {
                    let pairs: Vec<_> = out.broken.iter().map(|b| b.particles).collect();
                    assert_eq!(pairs, vec![[1, 2]], "{relaxation:?} {rule:?}");
                    assert_eq!(out.broken[0].failure.mode, BreakMode::Tension);
                    broke_at = Some(p);
                    break;
                }
            }
            let p = broke_at.expect("1-2 breaks");
            assert!(
                (p - f).abs() < 2e-3 * f,
                "{relaxation:?} {rule:?}: {p} vs {f}"
            );
            assert_eq!(agg.held(), &[false, false, true]);
            let gap = agg.positions()[2][2] - agg.positions()[1][2] - r - small;
            // 1 fell back by P (1/k_01 + 1/k_w) from the stretch of the break, s_b.
            let want_gap = p * (1.0 / k01 + 1.0 / kw) - p / k12;
            assert!(
                (gap - want_gap).abs() < 0.02 * want_gap,
                "{relaxation:?} {rule:?}: gap {gap:e} m, analytic {want_gap:e} m"
            );
            let q = 0.8 * f;
            agg.set_external_forces(&[0.0, 0.0, -p, 0.0, 0.0, q, 0.0, 0.0, 0.0])
                .unwrap();
            let out = agg.relax();
            assert!(out.converged, "{relaxation:?} {rule:?}: {out:?}");
            assert!(out.broken.is_empty());
            let wall = agg
                .walls()
                .iter()
                .find(|w| w.axis == 2 && !w.upper)
                .unwrap()
                .force;
            let c = wall - (p - q);
            match rule {
                ContactAfterBreak::Reformed => {
                    let u1 = (q + k12 * gap) / (k01 * kw / (k01 + kw) + k12);
                    let want = k12 * (u1 - gap);
                    assert!(
                        (c - want).abs() < 0.01 * want,
                        "{relaxation:?}: contact {c:e} N, analytic {want:e} N"
                    );
                    contact_force.push(c);
                }
                ContactAfterBreak::BondingOverlap => {
                    assert!(c.abs() < 1e-3 * f, "{relaxation:?}: contact {c:e} N");
                }
            }
        }
    }
    // The two relaxations agree on the re-formed contact's force.
    let (explicit, implicit) = (contact_force[0], contact_force[1]);
    assert!(
        (explicit - implicit).abs() < 5e-3 * explicit,
        "explicit {explicit:e} N, implicit {implicit:e} N"
    );
}
