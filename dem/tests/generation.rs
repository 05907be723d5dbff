//! Generated packings against thesis Tab. 4.5 (small cases; the big ones are measured with the
//! release binary, see docs/packing.md).

use run_config::RunConfig;
use std::path::Path;

fn config(name: &str) -> RunConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../configs/{name}.toml"));
    RunConfig::read(&path).unwrap()
}

fn check_case(name: &str, thesis_mean_radius: f64) {
    check_config(name, &config(name), thesis_mean_radius);
}

fn check_config(name: &str, cfg: &RunConfig, thesis_mean_radius: f64) -> dem::Generated {
    let g = dem::generate(&cfg.packing, &cfg.dem, cfg.run.seed).unwrap();
    let r = &g.report;
    assert_eq!(r.particles as u64, cfg.packing.particles);
    let rel = (r.mean_radius - thesis_mean_radius) / thesis_mean_radius;
    // Issue 18: within 2 % of Tab. 4.5.
    assert!(
        rel.abs() < 0.02,
        "{name}: mean radius {:.4} mm vs thesis {:.4} mm ({:+.1} %)",
        r.mean_radius * 1e3,
        thesis_mean_radius * 1e3,
        rel * 100.0
    );
    // Final state: wall stresses at the confining pressure, equilibrium.
    let target = cfg.packing.confining_pressure;
    for s in &r.compaction.wall_stresses {
        assert!(
            (s - target).abs() <= cfg.packing.stress_tolerance * target,
            "{s}"
        );
    }
    assert!(r.compaction.unbalanced_force_ratio < cfg.packing.unbalanced_force_tolerance);
    // Stage 1 ended held at the target by the radius servo, in equilibrium; its quasi-static
    // part never grew faster than the configured inertial number.
    let growth = &r.compaction.growth;
    assert!((growth.mean_stress - target).abs() <= cfg.packing.stress_tolerance * target);
    assert!(growth.unbalanced_force_ratio < cfg.packing.unbalanced_force_tolerance);
    assert!(growth.quasi_static_from_step > 0 && growth.inertial_number.samples > 0);
    if cfg.packing.growth_stiffness_scale == 1.0 {
        assert!(growth.soft_census.is_none() && growth.soft_steps == 0);
    }
    assert!(
        growth.inertial_number.max <= cfg.packing.quasi_static_inertial_number * (1.0 + 1e-9),
        "{:?}",
        growth.inertial_number
    );
    // The contact counts of the report are those after the last stage.
    let last = &r.compaction.final_stage.census;
    assert_eq!(last.contacts, r.bonds_at_detection_factor_1);
    assert_eq!(last.rattlers, r.rattlers);
    assert!(growth.census.contacts > 0 && last.contacts > 0);
    // Every sphere finite and inside the final wall box (up to the tiny wall overlap at
    // 275 kPa). The stage-2 servo moves each wall: the box keeps the requested size to within
    // the reported wall strain (Mono 37, 37 spheres three diameters across, rearranges most:
    // 2.8 % with seed 37; Mono 100 3e-5).
    let size = [cfg.packing.width, cfg.packing.depth, cfg.packing.height];
    let strain = r.compaction.final_stage.max_wall_strain;
    assert!(strain < 0.05, "walls moved by {strain} of the box");
    for (k, side) in size.iter().enumerate() {
        let (lo, hi) = (r.walls_lo[k], r.walls_hi[k]);
        let moved = lo.abs().max((hi - side).abs());
        assert!(moved <= strain * (hi - lo) * (1.0 + 1e-9));
    }
    for s in g.packing.spheres() {
        assert!(s.radius.is_finite() && s.centre.iter().all(|c| c.is_finite()));
        for (k, x) in s.centre.iter().enumerate() {
            assert!(x - s.radius > r.walls_lo[k] - 1e-3 * s.radius, "{s:?}");
            assert!(x + s.radius < r.walls_hi[k] + 1e-3 * s.radius, "{s:?}");
        }
    }
    // Porosity as defined in the report.
    let solid: f64 = g
        .packing
        .spheres()
        .iter()
        .map(|s| 4.0 / 3.0 * std::f64::consts::PI * s.radius.powi(3))
        .sum();
    let vol: f64 = (0..3).map(|k| r.walls_hi[k] - r.walls_lo[k]).product();
    assert!((r.porosity.value - (1.0 - solid / vol)).abs() < 1e-12);
    assert!(r.bonds_at_detection_factor_1 > 0);
    g
}

/// `growth_stiffness_scale` < 1: stage 1 grows soft, stiffens back under the servo and must
/// still end in equilibrium at the target stress at the real stiffness (the end condition is
/// evaluated after the stiffening, so `check_config`'s stress and xi assertions are on the
/// real contacts), deterministically per seed.
#[test]
fn soft_growth_ends_at_the_real_stiffness_and_is_deterministic() {
    let mut cfg = config("mono37");
    cfg.packing.growth_stiffness_scale = 0.01;
    let a = check_config("mono37 soft", &cfg, 0.501e-3);
    let growth = &a.report.compaction.growth;
    assert!(
        growth.soft_steps > growth.quasi_static_from_step
            && growth.stiff_from_step > growth.soft_steps
            && growth.steps > growth.stiff_from_step,
        "{growth:?}"
    );
    let soft = growth
        .soft_census
        .as_ref()
        .expect("census of the soft part");
    let n = a.report.particles as f64;
    assert!(soft.contacts > 0);
    assert!((soft.coordination_number - 2.0 * soft.contacts as f64 / n).abs() < 1e-12);
    assert!((soft.rattler_share - soft.rattlers as f64 / n).abs() < 1e-12);
    // The stiffening took back the soft overlaps: a radius strain of the order of
    // -2 p / (0.01 E) (rearrangements make it differ from the lattice value).
    let excess = -2.0 * cfg.packing.confining_pressure
        / (cfg.packing.growth_stiffness_scale * cfg.dem.young_modulus);
    let ratio = growth.stiffening_strain / excess;
    assert!(ratio > 0.3 && ratio < 3.0, "{ratio}");
    let b = dem::generate(&cfg.packing, &cfg.dem, cfg.run.seed).unwrap();
    assert_eq!(a.packing.to_csv().as_bytes(), b.packing.to_csv().as_bytes());
    assert_eq!(a.report, b.report);
}

#[test]
fn mono37_mean_radius_matches_tab_4_5() {
    check_case("mono37", 0.501e-3);
}

#[test]
fn mono100_mean_radius_matches_tab_4_5() {
    check_case("mono100", 0.364e-3);
}

#[test]
fn same_seed_gives_identical_bytes_and_other_seed_differs() {
    let cfg = config("mono37");
    let a = dem::generate(&cfg.packing, &cfg.dem, cfg.run.seed).unwrap();
    let b = dem::generate(&cfg.packing, &cfg.dem, cfg.run.seed).unwrap();
    assert_eq!(a.packing.to_csv().as_bytes(), b.packing.to_csv().as_bytes());
    let c = dem::generate(&cfg.packing, &cfg.dem, cfg.run.seed + 1).unwrap();
    assert_ne!(a.packing.digest(), c.packing.digest());
}

#[test]
fn small_bidisperse_packing_keeps_both_sizes() {
    let text = "[run]\nname = \"bi-small\"\nseed = 4\n[packing]\ndistribution = \"bidisperse\"\n\
                coarse_radius = 0.6e-3\nsize_ratio = 2.0\nfine_volume_fraction = 0.4\n";
    let cfg = RunConfig::from_toml_str(text).unwrap();
    let g = dem::generate(&cfg.packing, &cfg.dem, cfg.run.seed).unwrap();
    let r = &g.report;
    let (nc, nf) = (r.coarse_particles.unwrap(), r.fine_particles.unwrap());
    assert_eq!(nc + nf, r.particles);
    // Growth is proportional: the size ratio is preserved exactly (to rounding).
    assert!((r.max_radius / r.min_radius - 2.0).abs() < 1e-9);
    assert!((r.fine_volume_fraction.unwrap() - 0.4).abs() < 0.05);
}
