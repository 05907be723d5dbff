use super::*;
use crate::network::fixtures::relaxed_random_packing;
use crate::network::{NetworkSphere, Pore, Region, ThroatId, VertexId};
use protocol::packing::{Packing, Sphere};
use run_config::NetworkConfig;

/// A small non-overlapping random packing with its boundary layer.
fn small_packing(seed: u64) -> Packing {
    relaxed_random_packing(30, [1.5e-3, 1.5e-3, 2.0e-3], 0.5, seed, 2000)
}

fn network_of(p: &Packing) -> PoreNetwork {
    PoreNetwork::build(p, &NetworkConfig::default(), None).expect("fixture network builds")
}

fn mean_radius(net: &PoreNetwork) -> f64 {
    let n = net.main_sphere_count as usize;
    net.spheres[..n].iter().map(|s| s.radius).sum::<f64>() / n as f64
}

/// Independent pore-by-pore sum (the model.md wording): every pore pushes -p (cs_k + A_f l_k /
/// sum l) n_in on the spheres of each of its facets, walked through the pores' throat tables.
fn reference_forces(net: &PoreNetwork, pressures: &[f64]) -> Vec<[f64; 3]> {
    let mut f = vec![[0.0; 3]; net.spheres.len()];
    for (i, pore) in net.pores.iter().enumerate() {
        for t in pore.throats.iter().flatten() {
            let th = &net.throats[t.index()];
            let sign = if th.pores[0] as usize == i { -1.0 } else { 1.0 };
            let lines: f64 = th.contact_lines.iter().sum();
            for k in 0..3 {
                let Some(id) = th.spheres[k].sphere_id() else {
                    continue;
                };
                let area = th.cross_sections[k]
                    + if lines > 0.0 {
                        th.void_area * th.contact_lines[k] / lines
                    } else {
                        0.0
                    };
                for (fd, nd) in f[id as usize].iter_mut().zip(th.normal) {
                    *fd += -pressures[i] * area * sign * nd;
                }
            }
        }
    }
    f
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Main pores below `level` (fraction of the box height) liquid at `p`, everything else gas.
fn liquid_below(net: &PoreNetwork, level: f64, p: f64) -> Vec<f64> {
    let z = net.box_min[2] + level * net.aggregate_height;
    net.pores
        .iter()
        .map(|q| {
            if q.region == Region::Main && q.position[2] < z {
                p
            } else {
                0.0
            }
        })
        .collect()
}

#[test]
fn forces_kernel_agrees_with_pore_by_pore_sum() {
    let net = network_of(&small_packing(3));
    // Two pressure levels and gas: several "clusters".
    let pressures: Vec<f64> = net
        .pores
        .iter()
        .enumerate()
        .map(|(i, q)| match (q.region, i % 3) {
            (Region::BoundaryLayer, _) => 0.0,
            (_, 0) => 0.0,
            (_, 1) => -800.0,
            _ => -1300.0,
        })
        .collect();
    let got = capillary_forces(&net, &pressures, &ForceOptions::default()).unwrap();
    let want = reference_forces(&net, &pressures);
    let r = mean_radius(&net);
    let scale = 1300.0 * r * r;
    let mut loaded = 0;
    for (k, (g, w)) in got.spheres.iter().zip(&want).enumerate() {
        for d in 0..3 {
            assert!(
                (g[d] - w[d]).abs() <= 1e-12 * scale,
                "sphere {k} component {d}: {} vs {}",
                g[d],
                w[d]
            );
        }
        loaded += usize::from(norm(*g) > 1e-6 * scale);
    }
    assert!(loaded > 10, "only {loaded} loaded spheres");
    // The DEM vector is the main spheres' forces in order.
    let n = net.main_sphere_count as usize;
    assert_eq!(got.main.len(), 3 * n);
    for k in 0..n {
        assert_eq!(&got.main[3 * k..3 * k + 3], &got.spheres[k][..]);
    }
}

#[test]
fn forces_uniform_pressure_gives_zero_on_every_sphere() {
    let net = network_of(&small_packing(5));
    let p: f64 = -1200.0;
    let pressures = vec![p; net.pores.len()];
    let r = mean_radius(&net);
    let scale = p.abs() * r * r;
    let got = capillary_forces(&net, &pressures, &ForceOptions::default()).unwrap();
    let reference = reference_forces(&net, &pressures);
    for (k, (g, w)) in got.spheres.iter().zip(&reference).enumerate() {
        assert_eq!(*g, [0.0; 3], "sphere {k}");
        // The pore-by-pore sum cancels to round-off: every facet is seen from both sides.
        assert!(norm(*w) <= 1e-12 * scale, "sphere {k}: {w:?}");
    }
}

#[test]
fn forces_vanish_on_interior_spheres_and_pull_the_top_layer_into_the_liquid() {
    let net = network_of(&small_packing(7));
    let p: f64 = -1000.0;
    // All main pores liquid, boundary layer gas: only spheres touching a BL pore are loaded.
    let pressures: Vec<f64> = net
        .pores
        .iter()
        .map(|q| if q.region == Region::Main { p } else { 0.0 })
        .collect();
    let mut touches_bl = vec![false; net.spheres.len()];
    for q in net
        .pores
        .iter()
        .filter(|q| q.region == Region::BoundaryLayer)
    {
        for id in q.vertices.iter().filter_map(|v| v.sphere_id()) {
            touches_bl[id as usize] = true;
        }
    }
    let got = capillary_forces(&net, &pressures, &ForceOptions::default()).unwrap();
    let reference = reference_forces(&net, &pressures);
    let r = mean_radius(&net);
    let scale = p.abs() * r * r;
    let n = net.main_sphere_count as usize;
    let mut interior = 0;
    for k in 0..n {
        if !touches_bl[k] {
            interior += 1;
            assert_eq!(got.spheres[k], [0.0; 3], "interior sphere {k}");
            assert!(norm(reference[k]) <= 1e-12 * scale, "interior sphere {k}");
        }
    }
    assert!(interior > 5, "{interior} interior spheres");
    // The liquid's suction pulls the aggregate down on the whole (the menisci sit on top).
    let fz_main: f64 = (0..n).map(|k| got.spheres[k][2]).sum();
    assert!(fz_main < -1e-3 * scale, "net main force z = {fz_main}");
}

#[test]
fn forces_on_spheres_and_walls_sum_to_zero() {
    let net = network_of(&small_packing(11));
    let r = mean_radius(&net);
    // Random pressures on every pore, BL included: every cell is closed.
    let mut rng = geometry::random::SplitMix64::new(42);
    let pressures: Vec<f64> = net.pores.iter().map(|_| -2000.0 * rng.next_f64()).collect();
    let f = capillary_forces(&net, &pressures, &ForceOptions::default()).unwrap();
    let mut total = [0.0; 3];
    let mut magnitude = 0.0;
    for v in f.spheres.iter().chain(f.walls.iter()) {
        for d in 0..3 {
            total[d] += v[d];
        }
        magnitude += norm(*v);
    }
    let walls: f64 = f.walls.iter().map(|w| norm(*w)).sum();
    assert!(walls > 0.0, "walls carry load");
    assert!(
        norm(total) <= 1e-10 * magnitude,
        "sum {total:?} vs sum of magnitudes {magnitude} (r = {r})"
    );
}

/// Two pores joined by one facet of three touching spheres of radius r (equilateral triangle of
/// side 2r): cs_k = pi r^2 / 6, |S| = sqrt(3) r^2, A_f = |S| - pi r^2 / 2, l_k = pi r / 3, so
/// every sphere gets (p_a - p_b) |S| / 3 along the normal from a to b.
#[test]
fn forces_single_facet_has_the_closed_form_answer() {
    use std::f64::consts::PI;
    let r = 1.0e-4;
    let s = 3f64.sqrt() * r * r;
    let cs = PI * r * r / 6.0;
    let sphere = |centre| NetworkSphere {
        centre,
        radius: r,
        region: Region::Main,
        source_id: 0,
    };
    let h = r;
    let pore = |z: f64, throat| Pore {
        position: [r, r / 3f64.sqrt(), z],
        cell_volume: 0.0,
        void_volume: 0.0,
        walls: 0,
        region: Region::Main,
        ambient: false,
        vertices: [0, 1, 2, 3].map(VertexId::sphere),
        throats: [ThroatId::new(throat), None, None, None],
    };
    let normal = [0.0, 0.6, 0.8];
    let net = PoreNetwork {
        pores: vec![pore(-h, 0), pore(h, 0)],
        throats: vec![Throat {
            pores: [0, 1],
            walls: 0,
            entry_radius: 0.1 * r,
            facet_area: s,
            void_area: s - 3.0 * cs,
            length: 2.0 * h,
            normal,
            spheres: [0, 1, 2].map(VertexId::sphere),
            cross_sections: [cs; 3],
            contact_lines: [PI * r / 3.0; 3],
        }],
        spheres: vec![
            sphere([0.0, 0.0, 0.0]),
            sphere([2.0 * r, 0.0, 0.0]),
            sphere([r, 3f64.sqrt() * r, 0.0]),
            sphere([r, 0.5 * r, 3.0 * r]),
        ],
        main_sphere_count: 4,
        box_min: [-r; 3],
        box_max: [4.0 * r; 3],
        aggregate_bottom: -r,
        aggregate_height: 5.0 * r,
        boundary_layer_thickness: 0.0,
        hidden_spheres: vec![],
        min_throat_length: 1e-3 * r,
        floored_lengths: 0,
        degenerate_cells: 0,
        entry_radius_counts: Default::default(),
    };
    let (pa, pb) = (-1500.0, -200.0);
    let f = capillary_forces(&net, &[pa, pb], &ForceOptions::default()).unwrap();
    for k in 0..3 {
        for (got, nd) in f.spheres[k].iter().zip(normal) {
            let want = (pa - pb) * s / 3.0 * nd;
            assert!(
                (got - want).abs() <= 1e-14 * (pa - pb).abs() * s,
                "sphere {k}: {:?}",
                f.spheres[k]
            );
        }
    }
    // Liquid suction in a pulls the facet's spheres towards a (against the normal a -> b).
    assert!(f.spheres[0][2] < 0.0);
    assert_eq!(f.spheres[3], [0.0; 3], "sphere not on the facet");
    assert_eq!(f.walls, [[0.0; 3]; 6]);
    // Unequal contact lines share out A_f in proportion, the cross-sections stay.
    let mut net2 = net.clone();
    net2.throats[0].contact_lines = [1.0, 2.0, 1.0];
    let f2 = capillary_forces(&net2, &[pa, pb], &ForceOptions::default()).unwrap();
    let af = s - 3.0 * cs;
    let want1 = (pa - pb) * (cs + af / 2.0) * normal[2];
    assert!((f2.spheres[1][2] - want1).abs() <= 1e-14 * (pa - pb).abs() * s);
    // Power-centre direction: the centres lie on z, so the force is along z only.
    let opts = ForceOptions {
        direction: Direction::PowerCentres,
    };
    let f3 = capillary_forces(&net, &[pa, pb], &opts).unwrap();
    for k in 0..3 {
        let want = [0.0, 0.0, (pa - pb) * s / 3.0];
        for (got, w) in f3.spheres[k].iter().zip(want) {
            assert!((got - w).abs() <= 1e-14 * (pa - pb).abs() * s);
        }
    }
}

#[test]
fn forces_scale_linearly_with_pressure() {
    let net = network_of(&small_packing(13));
    let base = liquid_below(&net, 0.6, -700.0);
    let f1 = capillary_forces(&net, &base, &ForceOptions::default()).unwrap();
    let r = mean_radius(&net);
    for lambda in [0.5, 3.0] {
        let scaled: Vec<f64> = base.iter().map(|p| p * lambda).collect();
        let f = capillary_forces(&net, &scaled, &ForceOptions::default()).unwrap();
        let tol = 1e-13 * 700.0 * lambda * r * r;
        for (a, b) in f.main.iter().zip(&f1.main) {
            assert!((a - lambda * b).abs() <= tol, "{a} vs {lambda} x {b}");
        }
        let sa = ForceStatistics::of(&f.main);
        let sb = ForceStatistics::of(&f1.main);
        assert_eq!(sa.count, sb.count);
        assert!((sa.mean - lambda * sb.mean).abs() <= 1e-12 * sa.mean);
    }
    assert!(ForceStatistics::of(&f1.main).count > 0);
}

/// The mirror image x -> W - x of the packing has the mirrored triangulation (the regular
/// triangulation is unique); with the mirrored liquid distribution every sphere's force is
/// mirrored: F'_x = -F_x, F'_y = F_y, F'_z = F_z. Tests the orientation conventions end to end.
#[test]
fn forces_of_a_mirrored_configuration_are_mirrored() {
    let p = small_packing(17);
    let (lo, hi) = p.extents();
    let mirrored = Packing::new(
        p.spheres()
            .iter()
            .map(|s| Sphere {
                centre: [lo[0] + hi[0] - s.centre[0], s.centre[1], s.centre[2]],
                radius: s.radius,
            })
            .collect(),
    )
    .unwrap();
    let a = network_of(&p);
    let b = network_of(&mirrored);
    assert_eq!(a.pores.len(), b.pores.len());
    // Liquid where x < x_mid and z low, deeper suction further down: not itself symmetric.
    let level = |net: &PoreNetwork, x: [f64; 3], flip: bool| {
        let xm = if flip {
            net.box_min[0] + net.box_max[0] - x[0]
        } else {
            x[0]
        };
        let mid = 0.5 * (net.box_min[0] + net.box_max[0]);
        if xm < mid + 0.2 * (net.box_max[0] - mid)
            && x[2] < net.box_min[2] + 0.7 * net.aggregate_height
        {
            -900.0
        } else {
            0.0
        }
    };
    let pa: Vec<f64> = a
        .pores
        .iter()
        .map(|q| {
            if q.region == Region::Main {
                level(&a, q.position, false)
            } else {
                0.0
            }
        })
        .collect();
    let pb: Vec<f64> = b
        .pores
        .iter()
        .map(|q| {
            if q.region == Region::Main {
                level(&b, q.position, true)
            } else {
                0.0
            }
        })
        .collect();
    let fa = capillary_forces(&a, &pa, &ForceOptions::default()).unwrap();
    let fb = capillary_forces(&b, &pb, &ForceOptions::default()).unwrap();
    let r = mean_radius(&a);
    let tol = 1e-9 * 900.0 * r * r;
    let n = a.main_sphere_count as usize;
    let mut loaded = 0;
    for k in 0..n {
        let (u, v) = (fa.spheres[k], fb.spheres[k]);
        assert!((u[0] + v[0]).abs() <= tol, "sphere {k}: {u:?} vs {v:?}");
        assert!((u[1] - v[1]).abs() <= tol, "sphere {k}: {u:?} vs {v:?}");
        assert!((u[2] - v[2]).abs() <= tol, "sphere {k}: {u:?} vs {v:?}");
        loaded += usize::from(norm(u) > 1e3 * tol);
    }
    assert!(loaded > 5, "{loaded} loaded spheres");
}

#[test]
fn force_statistics_count_only_loaded_particles() {
    let f = [3.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -2.0, 0.0];
    let s = ForceStatistics::of(&f);
    assert_eq!(s.count, 3);
    assert!((s.mean - 8.0 / 3.0).abs() < 1e-15);
    let var = ((5.0f64 - 8.0 / 3.0).powi(2)
        + (1.0f64 - 8.0 / 3.0).powi(2)
        + (2.0f64 - 8.0 / 3.0).powi(2))
        / 3.0;
    assert!((s.sd - var.sqrt()).abs() < 1e-15);
    assert_eq!((s.max, s.min), (5.0, 1.0));
    assert_eq!(ForceStatistics::of(&[0.0; 6]), ForceStatistics::default());
}

#[test]
fn forces_refuse_wrong_pressures_by_name() {
    let net = network_of(&small_packing(19));
    let e = capillary_forces(&net, &[0.0; 3], &ForceOptions::default()).unwrap_err();
    assert!(e.to_string().contains("3 pore pressures"), "{e}");
    let mut p = vec![0.0; net.pores.len()];
    p[4] = f64::NAN;
    let e = capillary_forces(&net, &p, &ForceOptions::default()).unwrap_err();
    assert!(e.to_string().contains("pore 4"), "{e}");
}
