//! Tests of the whole network stage (geometry and MS-P have their own unit tests).

use super::build::{assemble, StageTimings};
use super::fixtures::relaxed_random_packing;
use super::layout::layout;
use super::*;
use protocol::packing::{Packing, Sphere};
use run_config::NetworkConfig;
use std::f64::consts::PI;

fn no_bl() -> NetworkConfig {
    NetworkConfig {
        boundary_layer: false,
        ..NetworkConfig::default()
    }
}

/// One sphere in a box: the regular triangulation is the eight corner cells (sphere + three
/// walls); written by hand, so this checks the assembly independently of the triangulation.
#[test]
fn network_of_one_sphere_by_hand() {
    let packing = Packing::new(vec![Sphere {
        centre: [1.0, 2.0, 3.0],
        radius: 0.5,
    }])
    .unwrap();
    let cfg = NetworkConfig {
        box_min: Some([0.0, 0.0, 0.0]),
        box_max: Some([2.5, 3.0, 4.0]),
        ..no_bl()
    };
    let lay = layout(&packing, None, &cfg).unwrap();
    // Corner (bx, by, bz) in {0,1}^3 -> walls 2k + b_k; point ids: sphere 0, walls 1..=6.
    let corner = |b: [u32; 3]| -> usize { (b[0] + 2 * b[1] + 4 * b[2]) as usize };
    let mut cells = Vec::new();
    for c in 0..8u32 {
        let b = [c & 1, (c >> 1) & 1, (c >> 2) & 1];
        let verts = [0, 1 + b[0], 3 + b[1], 5 + b[2]];
        // Facet opposite wall k is shared with the corner that flips bit k; facet opposite the
        // sphere borders the outside.
        let mut nb = [None; 4];
        for k in 0..3 {
            let mut f = b;
            f[k] ^= 1;
            nb[k + 1] = ::geometry::CellId::new(corner(f) as u32);
        }
        cells.push((verts, nb));
    }
    let net = assemble(&lay, &cells, &[], &cfg, &mut StageTimings::default()).unwrap();
    assert_eq!(net.pores.len(), 8);
    assert_eq!(net.throats.len(), 12);
    let total: f64 = net.pores.iter().map(|p| p.cell_volume).sum();
    assert!((total - 2.5 * 3.0 * 4.0).abs() < 1e-12);
    let void: f64 = net.pores.iter().map(|p| p.void_volume).sum();
    assert!((void - (30.0 - 4.0 / 3.0 * PI * 0.125)).abs() < 1e-12);
    for t in &net.throats {
        assert_eq!(t.walls, 2);
        assert!(t.entry_radius > 0.0);
        // The normal points from pores[0] to pores[1].
        let d = geometry::Vec3::from(net.pores[t.pores[1] as usize].position)
            - geometry::Vec3::from(net.pores[t.pores[0] as usize].position);
        assert!(d.dot(&geometry::Vec3::from(t.normal)) > 0.0);
        // Each throat's quarter-disc cross-section.
        assert!((t.cross_sections.iter().sum::<f64>() - PI * 0.25 / 4.0).abs() < 1e-12);
    }
    for p in &net.pores {
        assert_eq!(p.walls, 3);
        assert_eq!(p.throats.iter().flatten().count(), 3);
    }
}

#[test]
fn network_binary_round_trip_and_bad_magic() {
    let packing = Packing::new(vec![Sphere {
        centre: [1.0, 1.0, 1.0],
        radius: 0.5,
    }])
    .unwrap();
    let lay = layout(&packing, None, &no_bl()).unwrap();
    let cells = vec![([0u32, 1, 3, 5], [None; 4])];
    let net = assemble(&lay, &cells, &[], &no_bl(), &mut StageTimings::default()).unwrap();
    let bytes = binary::to_bytes(&net).unwrap();
    assert_eq!(binary::from_bytes(&bytes).unwrap(), net);
    // The file `write` streams is `to_bytes`, byte for byte.
    let path = std::env::temp_dir().join(format!("drysim-binary-{}.bin", std::process::id()));
    binary::write(&net, &path).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
    let _ = std::fs::remove_file(&path);
    let mut bad = bytes.clone();
    bad[0] = b'X';
    assert!(matches!(
        binary::from_bytes(&bad),
        Err(binary::FormatError::MissingMagic)
    ));
    let mut bad = bytes.clone();
    bad[8] = 99;
    assert!(matches!(
        binary::from_bytes(&bad),
        Err(binary::FormatError::Version { found: 99 })
    ));
    let mut long = bytes.clone();
    long.push(0);
    assert!(matches!(
        binary::from_bytes(&long),
        Err(binary::FormatError::TrailingBytes(1))
    ));
    assert!(matches!(
        binary::from_bytes(&bytes[..bytes.len() - 1]),
        Err(binary::FormatError::Decode(_))
    ));
    assert!(matches!(
        binary::from_bytes(&bytes[..5]),
        Err(binary::FormatError::MissingMagic)
    ));
}

#[test]
fn network_sphere_outside_box_names_the_row() {
    let packing = Packing::new(vec![
        Sphere {
            centre: [1.0, 1.0, 1.0],
            radius: 0.5,
        },
        Sphere {
            centre: [1.0, 1.0, 2.8],
            radius: 0.5,
        },
    ])
    .unwrap();
    let cfg = NetworkConfig {
        box_min: Some([0.0; 3]),
        box_max: Some([3.0; 3]),
        ..no_bl()
    };
    let err = layout(&packing, None, &cfg).unwrap_err().to_string();
    assert!(err.contains("row 3") && err.contains("particle 1"), "{err}");
}

#[test]
fn network_boundary_layer_layout() {
    let fx = relaxed_random_packing(100, [3e-3, 3e-3, 4.5e-3], 0.55, 7, 400);
    let cfg = NetworkConfig::default();
    let lay = layout(&fx, None, &cfg).unwrap();
    let h = lay.aggregate_height;
    let bottom = lay.aggregate_bottom;
    let bl: Vec<_> = lay
        .spheres
        .iter()
        .filter(|s| s.region == Region::BoundaryLayer)
        .collect();
    assert!(!bl.is_empty());
    for s in &bl {
        let src = fx.spheres()[s.source_id as usize];
        assert!((s.centre[2] - (src.centre[2] + h)).abs() < 1e-15);
        assert!(s.centre[2] < bottom + h + cfg.boundary_layer_thickness);
    }
    // Every main sphere whose shifted centre is below the BL top is copied.
    let expected = fx
        .spheres()
        .iter()
        .filter(|s| s.centre[2] + h < bottom + h + cfg.boundary_layer_thickness)
        .count();
    assert_eq!(bl.len(), expected);
}

/// Mono 100-like test fixture: 100 equal spheres in 3 x 3 x 4.5 mm at the thesis' mean radius
/// (0.364 mm, solid fraction 0.50).
pub(crate) fn mono100() -> Packing {
    relaxed_random_packing(100, [3e-3, 3e-3, 4.5e-3], 0.50, 100, 3000)
}

/// Mono 1000-like test fixture: 1000 equal spheres in 3 x 3 x 4.5 mm aimed at the thesis' mean
/// radius 0.178 mm (solid fraction 0.583); the relaxation budget ends near 0.175 mm.
pub(crate) fn mono1000() -> Packing {
    relaxed_random_packing(1000, [3e-3, 3e-3, 4.5e-3], 0.583, 1000, 1500)
}

fn sphere_volume(p: &Packing) -> f64 {
    p.spheres()
        .iter()
        .map(|s| 4.0 / 3.0 * PI * s.radius.powi(3))
        .sum()
}

fn box_volume(net: &PoreNetwork) -> f64 {
    (0..3).map(|k| net.box_max[k] - net.box_min[k]).product()
}

#[test]
fn network_volumes_tile_the_box() {
    let packing = mono100();
    for cfg in [
        no_bl(),
        // Box larger than the extents: spheres do not touch the walls.
        NetworkConfig {
            box_min: Some([-2e-4; 3]),
            box_max: Some([3.2e-3, 3.3e-3, 4.7e-3]),
            ..no_bl()
        },
    ] {
        let net = PoreNetwork::build(&packing, &cfg, None).unwrap();
        assert!(net.hidden_spheres.is_empty());
        let cells: f64 = net.pores.iter().map(|p| p.cell_volume).sum();
        let bv = box_volume(&net);
        assert!((cells - bv).abs() <= 1e-9 * bv, "{cells} vs {bv}");
        let void: f64 = net.pores.iter().map(|p| p.void_volume).sum();
        let expected = bv - sphere_volume(&packing);
        assert!(
            (void - expected).abs() <= 1e-6 * expected,
            "{void} vs {expected}"
        );
    }
}

/// Without a boundary layer the main cells tile the aggregate box, so the void porosity equals
/// 1 - solid/box; with one, the cells at the top surface touch boundary-layer spheres and leave
/// the main network, so the main void porosity is lower (thesis Tab. 4.5 vs the box porosity).
#[test]
fn network_void_porosity_against_the_solid_porosity() {
    let packing = mono100();
    let s = PoreNetwork::build(&packing, &no_bl(), None)
        .unwrap()
        .statistics();
    assert!(
        (s.void_porosity - s.solid_porosity).abs() <= 1e-6,
        "{} vs {}",
        s.void_porosity,
        s.solid_porosity
    );
    let with_bl = PoreNetwork::build(&packing, &NetworkConfig::default(), None)
        .unwrap()
        .statistics();
    assert_eq!(with_bl.solid_porosity, s.solid_porosity);
    assert_eq!(with_bl.aggregate_volume, s.aggregate_volume);
    assert!(
        with_bl.void_porosity < s.void_porosity - 0.01,
        "{} vs {}",
        with_bl.void_porosity,
        s.void_porosity
    );
    assert!(
        (with_bl.void_porosity - with_bl.main_void_volume / with_bl.aggregate_volume).abs()
            <= 1e-15
    );
}

#[test]
fn network_with_boundary_layer_regions_and_ambient() {
    let packing = mono100();
    let net = PoreNetwork::build(&packing, &NetworkConfig::default(), None).unwrap();
    let cells: f64 = net.pores.iter().map(|p| p.cell_volume).sum();
    let bv = box_volume(&net);
    assert!((cells - bv).abs() <= 1e-9 * bv);
    let n_main = net.main_sphere_count;
    for p in &net.pores {
        let has_bl = p
            .vertices
            .iter()
            .any(|v| v.sphere_id().is_some_and(|id| id >= n_main));
        assert_eq!(p.region == Region::BoundaryLayer, has_bl);
        assert_eq!(
            p.ambient,
            has_bl && p.vertices.contains(&VertexId::wall(Wall::TOP))
        );
    }
    let stats = net.statistics();
    assert!(stats.ambient_pores > 0 && stats.interface_throats > 0);
    // Main cells with BL present equal those of... the main pores still hold all main spheres'
    // void: main void + BL void = box - all spheres.
    let all_spheres: f64 = net
        .spheres
        .iter()
        .map(|s| 4.0 / 3.0 * PI * s.radius.powi(3))
        .sum();
    let void: f64 = net.pores.iter().map(|p| p.void_volume).sum();
    assert!((void - (bv - all_spheres)).abs() <= 1e-6 * (bv - all_spheres));
}

#[test]
fn network_adjacency_is_consistent_and_deterministic() {
    let packing = mono100();
    let net = PoreNetwork::build(&packing, &NetworkConfig::default(), None).unwrap();
    for (id, t) in net.throats.iter().enumerate() {
        assert!(t.pores[0] < t.pores[1]);
        for p in t.pores {
            assert!(net.pores[p as usize]
                .throats
                .contains(&ThroatId::new(id as u32)));
        }
        assert!(t.length >= net.min_throat_length);
        assert!((geometry::Vec3::from(t.normal).norm() - 1.0).abs() < 1e-12);
        assert!(
            t.entry_radius > 0.0 && t.entry_radius.is_finite(),
            "{t:?} {:?}",
            t.spheres
                .map(|s| s.sphere_id().map(|id| net.spheres[id as usize]))
        );
        assert!(t.void_area <= t.facet_area);
        // The facet's vertices are shared by both pores.
        for s in t.spheres {
            for p in t.pores {
                assert!(net.pores[p as usize].vertices.contains(&s));
            }
        }
    }
    let again = PoreNetwork::build(&packing, &NetworkConfig::default(), None).unwrap();
    assert_eq!(
        binary::to_bytes(&net).unwrap(),
        binary::to_bytes(&again).unwrap()
    );
}

fn within(value: f64, target: f64, rel: f64) -> bool {
    (value - target).abs() <= rel * target
}

/// Counts per particle against thesis Tab. 4.5 and the entry-radius COV band of Tab. 4.9, on the
/// test fixtures (not the DEM packings of the thesis: that check remains to be done).
#[test]
fn network_mono100_and_mono1000_like_thesis_tables() {
    for (name, packing, pores, throats) in [
        ("Mono 100", mono100(), 498.0, 971.0),
        ("Mono 1000", mono1000(), 5539.0, 11001.0),
    ] {
        let net = PoreNetwork::build(&packing, &NetworkConfig::default(), None).unwrap();
        let s = net.statistics();
        let mm = |x: Summary| format!("{:.4} {:.4} {:.2}", x.mean * 1e3, x.sd * 1e3, x.cov_percent);
        eprintln!(
            "{name}: r {:.4} mm, pores {} throats {} porosity {:.3} | pore r {} | r_ce {} | \
             void-area r {} | mass-transfer r {} | r_ce at lower bound {}/{}",
            packing.spheres()[0].radius * 1e3,
            s.main_pores,
            s.main_throats,
            s.network_porosity,
            mm(s.pore_radius),
            mm(s.entry_radius),
            mm(s.void_area_radius),
            mm(s.mass_transfer_radius),
            s.entry_radius_counts.lower_bound,
            s.total_throats
        );
        assert!(
            within(s.main_pores as f64, pores, 0.10),
            "{name} pores {}",
            s.main_pores
        );
        assert!(
            within(s.main_throats as f64, throats, 0.10),
            "{name} throats {}",
            s.main_throats
        );
        assert!(
            (44.0..=54.0).contains(&s.entry_radius.cov_percent),
            "{name} COV {}",
            s.entry_radius.cov_percent
        );
    }
}

/// Simple cubic lattice of touching spheres: every cell is cospherical with its neighbours
/// (exact ties), power centres coincide and throat lengths hit the floor.
#[test]
fn network_cubic_lattice_tolerates_zero_lengths() {
    let mut spheres = Vec::new();
    for i in 0..4 {
        for j in 0..4 {
            for k in 0..4 {
                spheres.push(Sphere {
                    centre: [0.5 + i as f64, 0.5 + j as f64, 0.5 + k as f64],
                    radius: 0.5,
                });
            }
        }
    }
    let packing = Packing::new(spheres).unwrap();
    let net = PoreNetwork::build(&packing, &no_bl(), None).unwrap();
    let cells: f64 = net.pores.iter().map(|p| p.cell_volume).sum();
    assert!((cells - 64.0).abs() < 1e-9 * 64.0, "{cells}");
    let void: f64 = net.pores.iter().map(|p| p.void_volume).sum();
    let expected = 64.0 * (1.0 - PI / 6.0);
    assert!((void - expected).abs() < 1e-6 * expected, "{void}");
    assert!(net.floored_lengths > 0);
    assert!(net
        .throats
        .iter()
        .all(|t| t.length >= net.min_throat_length));
    // The square face of touching spheres: r_ce of every interior facet of a cube face is the
    // same; all radii are finite and positive.
    assert!(net
        .throats
        .iter()
        .all(|t| t.entry_radius > 0.0 && t.entry_radius.is_finite()));
}

/// A small sphere inside a big one has no power cell: it is reported, and the cells still tile.
#[test]
fn network_reports_hidden_spheres() {
    let mut spheres = mono100().spheres().to_vec();
    let host = spheres[10];
    spheres.push(Sphere {
        centre: host.centre,
        radius: 0.1 * host.radius,
    });
    let packing = Packing::new(spheres).unwrap();
    let net = PoreNetwork::build(&packing, &no_bl(), None).unwrap();
    assert_eq!(net.hidden_spheres, vec![100]);
    let cells: f64 = net.pores.iter().map(|p| p.cell_volume).sum();
    let bv = box_volume(&net);
    assert!((cells - bv).abs() <= 1e-9 * bv);
}

/// The BL may come from another packing (thesis 4.2: Mono 100 on top of every small aggregate).
#[test]
fn network_boundary_layer_from_another_packing() {
    let main = relaxed_random_packing(60, [3e-3, 3e-3, 4.5e-3], 0.40, 11, 2000);
    let source = mono100();
    let net = PoreNetwork::build(&main, &NetworkConfig::default(), Some(&source)).unwrap();
    assert_eq!(net.main_sphere_count, 60);
    let (src_lo, _) = source.extents();
    let top = net.aggregate_bottom + net.aggregate_height;
    for s in &net.spheres[60..] {
        assert_eq!(s.region, Region::BoundaryLayer);
        let orig = source.spheres()[s.source_id as usize];
        assert!((s.centre[2] - (orig.centre[2] - src_lo[2] + top)).abs() < 1e-15);
    }
    assert!(net.spheres.len() > 60);
    let cells: f64 = net.pores.iter().map(|p| p.cell_volume).sum();
    let bv = box_volume(&net);
    assert!((cells - bv).abs() <= 1e-9 * bv);
    assert!(net.statistics().ambient_pores > 0);
}

/// Largest relative difference |a - b| / max(|a|, |b|, floor).
fn rel(a: f64, b: f64, floor: f64) -> f64 {
    if a == b {
        0.0
    } else {
        (a - b).abs() / a.abs().max(b.abs()).max(floor)
    }
}

/// The fast assembly (shared edges, angles and triple products, merged throat pass, threads)
/// against the first straightforward one (`reference.rs`): the same topology and counts, and
/// every value equal up to rounding; entry radii within the solve tolerance. Also: one and two
/// threads give bit-identical networks.
#[test]
fn network_fast_assembly_matches_the_reference() {
    let fcc = {
        let mut spheres = Vec::new();
        let a = 1.0 / 7.0;
        for i in 0..5 {
            for j in 0..5 {
                for k in 0..5 {
                    for b in [
                        [0.0, 0.0, 0.0],
                        [0.5, 0.5, 0.0],
                        [0.5, 0.0, 0.5],
                        [0.0, 0.5, 0.5],
                    ] {
                        spheres.push(Sphere {
                            centre: [
                                (i as f64 + b[0]) * a,
                                (j as f64 + b[1]) * a,
                                (k as f64 + b[2]) * a,
                            ],
                            radius: a / (2.0 * 2f64.sqrt()),
                        });
                    }
                }
            }
        }
        Packing::new(spheres).unwrap()
    };
    for (name, packing, cfg) in [
        ("mono100 BL", mono100(), NetworkConfig::default()),
        ("mono1000", mono1000(), no_bl()),
        ("fcc", fcc, no_bl()),
    ] {
        let lay = layout(&packing, None, &cfg).unwrap();
        let tri = build::triangulate_layout(&lay, &cfg).unwrap();
        let mut t = StageTimings::default();
        let reference =
            super::reference::reference_assemble(&lay, &tri.cells, &tri.hidden, &cfg, &mut t)
                .unwrap();
        let fast =
            build::assemble_with_threads(&lay, &tri.cells, &tri.hidden, &cfg, &mut t, 1).unwrap();
        let two =
            build::assemble_with_threads(&lay, &tri.cells, &tri.hidden, &cfg, &mut t, 2).unwrap();
        assert_eq!(fast, two, "{name}: thread count changed the network");
        assert_eq!(fast.pores.len(), reference.pores.len(), "{name}");
        assert_eq!(fast.throats.len(), reference.throats.len(), "{name}");
        assert_eq!(fast.floored_lengths, reference.floored_lengths, "{name}");
        assert_eq!(fast.degenerate_cells, reference.degenerate_cells, "{name}");
        let r = mean_radius(&packing);
        let vol = r.powi(3);
        let area = r * r;
        for (a, b) in reference.pores.iter().zip(&fast.pores) {
            assert_eq!(
                (a.vertices, a.throats, a.walls, a.region, a.ambient),
                (b.vertices, b.throats, b.walls, b.region, b.ambient),
                "{name}"
            );
            assert_eq!(a.position, b.position, "{name}");
            assert!(
                rel(a.cell_volume, b.cell_volume, 1e-9 * vol) < 1e-12,
                "{name}: {a:?} {b:?}"
            );
            assert!(
                rel(a.void_volume, b.void_volume, 1e-3 * vol) < 1e-10,
                "{name}: {a:?} {b:?}"
            );
        }
        for (a, b) in reference.throats.iter().zip(&fast.throats) {
            assert_eq!(
                (a.pores, a.spheres, a.walls),
                (b.pores, b.spheres, b.walls),
                "{name}"
            );
            assert_eq!(
                (a.facet_area, a.length, a.normal),
                (b.facet_area, b.length, b.normal),
                "{name}"
            );
            assert!(
                rel(a.void_area, b.void_area, 1e-3 * area) < 1e-10,
                "{name}: {a:?} {b:?}"
            );
            for k in 0..3 {
                assert!(
                    rel(a.cross_sections[k], b.cross_sections[k], 1e-3 * area) < 1e-10,
                    "{name}"
                );
                assert!(
                    rel(a.contact_lines[k], b.contact_lines[k], 1e-3 * r) < 1e-10,
                    "{name}"
                );
            }
            // The root is found to 1e-10 x the upper bound; rounding-level differences in dF
            // may move it within that tolerance.
            let tol = 2.0 * NetworkConfig::default().entry_radius_tolerance;
            assert!(
                rel(a.entry_radius, b.entry_radius, 0.0) < tol.max(1e-12) * 10.0,
                "{name}: {} {}",
                a.entry_radius,
                b.entry_radius
            );
        }
        assert!(
            rel(
                fast.entry_radius_counts.lower_bound as f64,
                reference.entry_radius_counts.lower_bound as f64,
                1.0
            ) < 1e-3,
            "{name}: {:?} {:?}",
            fast.entry_radius_counts,
            reference.entry_radius_counts
        );
    }
}

fn mean_radius(p: &Packing) -> f64 {
    p.spheres().iter().map(|s| s.radius).sum::<f64>() / p.len() as f64
}
