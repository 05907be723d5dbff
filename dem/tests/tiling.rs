//! Tiled boxes (`[packing] tiles`, issue 17): mirrored copies of a generated tile relaxed by
//! the servo-wall stage. What must hold: reruns give the same bytes for any thread count, the
//! seams are exactly the tile's wall contacts met by their mirror images, and after the
//! relaxation the packing is the tile's packing (coordination, rattlers, overlaps) with those
//! seam contacts added, at the confining pressure and in equilibrium.

use dem::Generated;
use run_config::RunConfig;
use std::path::Path;

fn config(name: &str, tiles: u32) -> RunConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../configs/{name}.toml"));
    let mut cfg = RunConfig::read(&path).unwrap();
    cfg.packing.tiles = tiles;
    cfg
}

fn generate(cfg: &RunConfig) -> Generated {
    dem::generate(&cfg.packing, &cfg.dem, cfg.run.seed).unwrap()
}

fn report_json(g: &Generated) -> String {
    serde_json::to_string_pretty(&g.report).unwrap()
}

#[test]
fn a_tiled_box_is_the_same_bytes_on_a_rerun_and_on_two_threads() {
    let cfg = config("mono37", 2);
    let (a, b) = (generate(&cfg), generate(&cfg));
    assert_eq!(a.packing.len(), 8 * 37);
    assert_eq!(a.packing.to_csv().as_bytes(), b.packing.to_csv().as_bytes());
    assert_eq!(report_json(&a).as_bytes(), report_json(&b).as_bytes());
    let mut threaded = cfg.clone();
    threaded.dem.threads = 2;
    threaded.dem.parallel_min_particles = 0;
    let c = generate(&threaded);
    assert_eq!(a.packing.to_csv().as_bytes(), c.packing.to_csv().as_bytes());
    // The tiling is what differs from the untiled box: without it the same seed gives the tile.
    let tile = generate(&config("mono37", 1));
    assert!(tile.report.tiling.is_none());
    assert_eq!(
        a.report.tiling.as_ref().unwrap().tile_census,
        tile.report.compaction.final_stage.census
    );
    assert!(!report_json(&tile).contains("tiles"));
}

#[test]
fn seams_are_the_tiles_wall_contacts_and_relax_like_the_interior() {
    let cfg = config("mono100", 2);
    let g = generate(&cfg);
    let r = &g.report;
    let t = r.tiling.as_ref().unwrap();
    let copies = 8usize;
    assert_eq!(r.particles, copies * t.tile_particles);

    // Census of the copies put together: each copy has the tile's contacts, and the only
    // contacts across a seam are the mirror images of the tile's wall contacts on the faces
    // that meet (a sphere can overlap its neighbour copy only through its own image: any
    // other pair across the plane would overlap deeply inside the tile).
    let m = &t.mirrored_census;
    assert_eq!(t.seams_mirrored.seam_pairs, t.mirror_pairs_expected);
    assert!(t.mirror_pairs_expected > 0);
    assert_eq!(
        t.seams_mirrored.interior_pairs,
        copies * t.tile_census.contacts
    );
    assert_eq!(
        m.contacts,
        copies * t.tile_census.contacts + t.mirror_pairs_expected
    );
    assert!((m.coordination_number - 2.0 * m.contacts as f64 / r.particles as f64).abs() < 1e-12);
    // Seams only add contacts: a rattler of the copies is a rattler of the tile.
    assert!(m.rattlers <= copies * t.tile_census.rattlers);

    // The relaxation ends as stage 2 of the generator ends: every wall at the confining
    // pressure within the tolerance, xi below it.
    let p = cfg.packing.confining_pressure;
    for s in &t.relaxation.wall_stresses {
        assert!((s - p).abs() <= cfg.packing.stress_tolerance * p, "{s}");
    }
    assert!(t.relaxation.unbalanced_force_ratio < cfg.packing.unbalanced_force_tolerance);
    assert_eq!(r.compaction.wall_stresses.len(), 6);

    // Tolerances of the relaxed census against the copies put together (the tile's contacts
    // plus the mirror pairs): the relaxation starts at the tile's equilibrium less its shear
    // forces, so it only rearranges: contacts within 3 %, rattlers within 1 % of N.
    let c = &t.relaxation.census;
    let expected_z = m.coordination_number;
    assert!(
        (c.coordination_number - expected_z).abs() <= 0.03 * expected_z,
        "Z {} vs {expected_z} (tile alone {})",
        c.coordination_number,
        t.tile_census.coordination_number
    );
    assert!(
        (c.rattler_share - t.tile_census.rattler_share).abs() <= 0.01,
        "rattlers {} vs tile {}",
        c.rattler_share,
        t.tile_census.rattler_share
    );
    // The report's top-level census is the relaxed one.
    assert_eq!(r.bonds_at_detection_factor_1, c.contacts);
    assert_eq!(r.rattlers, c.rattlers);
    assert_eq!(
        c.contacts,
        t.seams_relaxed.seam_pairs + t.seams_relaxed.interior_pairs
    );

    // Overlaps at the seams are the contact law's at the tile's wall forces: a seam pair of
    // equal spheres (k_n = E R) carries the wall contact's force (k = 2 E R) with twice its
    // overlap, so its overlaps are of the interior's order. Bound: the largest seam overlap at
    // most 1.5 x the largest interior one, the mean at most 2 x, before and after relaxing.
    for s in [&t.seams_mirrored, &t.seams_relaxed] {
        assert!(s.max_seam_overlap <= 1.5 * s.max_interior_overlap, "{s:?}");
        assert!(
            s.mean_seam_overlap <= 2.0 * s.mean_interior_overlap,
            "{s:?}"
        );
        assert!(s.max_seam_overlap > 0.0);
    }

    // Same radii, n^3 times: the radius statistics are the tile's.
    assert!((r.max_radius - r.min_radius).abs() <= 1e-12 * r.max_radius);
    let box_w = t.tile_walls_hi[0] - t.tile_walls_lo[0];
    assert!((r.extents_hi[0] - r.extents_lo[0] - 2.0 * box_w).abs() < 0.01 * box_w);
}
