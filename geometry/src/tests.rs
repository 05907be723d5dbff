//! Brute-force checks of the triangulation with independent exact integer arithmetic (i128) on
//! integer-coordinate inputs, and of the predicates against big-integer evaluation.

use super::*;
use num_bigint::BigInt;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::{BTreeSet, HashMap};

// ---------------------------------------------------------------------------------------------
// Independent exact integer geometry (inputs are integers stored in f64).

type P = [i128; 3];

fn int(x: f64) -> i128 {
    assert!(
        x.fract() == 0.0 && x.abs() < 1e15,
        "test input {x} is not a small integer"
    );
    x as i128
}

fn ip(p: &WeightedPoint) -> (P, i128) {
    (p.position.map(int), int(p.weight))
}

fn sub(a: &P, b: &P) -> P {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(u: &P, v: &P) -> P {
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

fn dot(u: &P, v: &P) -> i128 {
    u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
}

/// 6 x signed volume of `abcd`.
fn vol6(a: &P, b: &P, c: &P, d: &P) -> i128 {
    dot(&sub(b, a), &cross(&sub(c, a), &sub(d, a)))
}

/// Positive iff `e` is in conflict with the orthosphere of the positive cell `abcd`: computed
/// from the 5x5 lifted determinant expanded by the orthosphere centre-free formula
/// `sum_i (-1)^i h_i det(others)` with exact integers.
fn power_i128(c: [(P, i128); 4], e: (P, i128)) -> i128 {
    let x: Vec<P> = c.iter().map(|(p, _)| sub(p, &e.0)).collect();
    let h: Vec<i128> = c
        .iter()
        .zip(&x)
        .map(|((_, w), xi)| dot(xi, xi) - w + e.1)
        .collect();
    let det3 = |a: &P, b: &P, c: &P| dot(a, &cross(b, c));
    h[0] * det3(&x[1], &x[2], &x[3]) - h[1] * det3(&x[0], &x[2], &x[3])
        + h[2] * det3(&x[0], &x[1], &x[3])
        - h[3] * det3(&x[0], &x[1], &x[2])
}

/// 6 x volume of the convex hull, by brute force over supporting planes.
fn hull_vol6(pts: &[P]) -> i128 {
    let n = pts.len();
    let o = pts[0];
    let mut planes: BTreeSet<(P, i128)> = BTreeSet::new();
    let mut total = 0i128;
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                let nrm = cross(&sub(&pts[j], &pts[i]), &sub(&pts[k], &pts[i]));
                if nrm == [0, 0, 0] {
                    continue;
                }
                let s: Vec<i128> = pts.iter().map(|p| dot(&nrm, &sub(p, &pts[i]))).collect();
                let outward = if s.iter().all(|&v| v <= 0) {
                    nrm
                } else if s.iter().all(|&v| v >= 0) {
                    nrm.map(|v| -v)
                } else {
                    continue;
                };
                let g = gcd(gcd(outward[0].abs(), outward[1].abs()), outward[2].abs());
                let key_n = outward.map(|v| v / g);
                let key = (key_n, dot(&key_n, &pts[i]));
                if !planes.insert(key) {
                    continue;
                }
                let on: Vec<P> = pts
                    .iter()
                    .filter(|p| dot(&key_n, p) == key.1)
                    .copied()
                    .collect();
                let poly = convex_polygon(&on, &key_n);
                for t in 1..poly.len() - 1 {
                    total += vol6(&o, &poly[0], &poly[t], &poly[t + 1]);
                }
            }
        }
    }
    total
}

fn gcd(a: i128, b: i128) -> i128 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// Vertices of the convex hull of coplanar points, counter-clockwise seen from `nrm`
/// (gift wrapping, farthest point on ties).
fn convex_polygon(on: &[P], nrm: &P) -> Vec<P> {
    let mut uniq: Vec<P> = on.to_vec();
    uniq.sort_unstable();
    uniq.dedup();
    let start = uniq[0];
    let mut poly = vec![start];
    let mut cur = start;
    loop {
        let mut cand = if uniq[0] == cur { uniq[1] } else { uniq[0] };
        for &r in &uniq {
            if r == cur {
                continue;
            }
            let t = dot(&cross(&sub(&cand, &cur), &sub(&r, &cur)), nrm);
            let d = |p: &P| dot(&sub(p, &cur), &sub(p, &cur));
            if t < 0 || (t == 0 && d(&r) > d(&cand)) {
                cand = r;
            }
        }
        if cand == start {
            break;
        }
        poly.push(cand);
        cur = cand;
        assert!(poly.len() <= uniq.len(), "gift wrapping did not close");
    }
    poly
}

/// Canonical form of a triangulation (for comparisons that ignore the cell order).
fn canonical(t: &Triangulation) -> (BTreeSet<[u32; 4]>, Vec<u32>) {
    let cells = t
        .cells
        .iter()
        .map(|c| {
            let mut v = c.vertices;
            v.sort_unstable();
            v
        })
        .collect();
    (cells, t.hidden.clone())
}

/// Every property a regular triangulation must have, checked exactly.
fn check_regular(points: &[WeightedPoint], t: &Triangulation) {
    let ips: Vec<(P, i128)> = points.iter().map(ip).collect();
    let n = points.len();
    // Hidden: sorted, unique, never a vertex; every point is a vertex or hidden.
    assert!(
        t.hidden.windows(2).all(|w| w[0] < w[1]),
        "hidden not sorted"
    );
    let mut is_vertex = vec![false; n];
    for c in &t.cells {
        for &v in &c.vertices {
            is_vertex[v as usize] = true;
        }
    }
    for &h in &t.hidden {
        assert!(!is_vertex[h as usize], "hidden point {h} is a vertex");
    }
    for (i, &v) in is_vertex.iter().enumerate() {
        assert!(
            v || t.hidden.binary_search(&(i as u32)).is_ok(),
            "point {i} lost"
        );
    }
    let mut vol = 0i128;
    for (ci, c) in t.cells.iter().enumerate() {
        let p = c.vertices.map(|v| ips[v as usize]);
        let v6 = vol6(&p[0].0, &p[1].0, &p[2].0, &p[3].0);
        assert!(v6 > 0, "cell {ci} {:?} not positively oriented", c.vertices);
        vol += v6;
        // Regularity: no point in conflict with the orthosphere.
        for (i, q) in ips.iter().enumerate() {
            let pw = power_i128(p, *q);
            assert!(
                pw <= 0,
                "point {i} in conflict with cell {ci} {:?}",
                c.vertices
            );
        }
        // Neighbours: symmetric, sharing the facet; hull facets have all points inside.
        for j in 0..4 {
            let facet: BTreeSet<u32> = (0..4).filter(|&k| k != j).map(|k| c.vertices[k]).collect();
            let Some(nb) = c.neighbours[j] else {
                for q in &ips {
                    let mut w = p;
                    w[j] = *q;
                    assert!(
                        vol6(&w[0].0, &w[1].0, &w[2].0, &w[3].0) >= 0,
                        "hull facet of cell {ci} has a point outside"
                    );
                }
                continue;
            };
            let d = &t.cells[nb.index()];
            let back = d
                .neighbours
                .iter()
                .position(|&x| x.map(CellId::index) == Some(ci))
                .expect("neighbour relation not symmetric");
            let f2: BTreeSet<u32> = (0..4)
                .filter(|&k| k != back)
                .map(|k| d.vertices[k])
                .collect();
            assert_eq!(facet, f2, "neighbours do not share the facet");
        }
    }
    // Each facet appears in at most two cells.
    let mut facet_count: HashMap<[u32; 3], u32> = HashMap::new();
    for c in &t.cells {
        for j in 0..4 {
            let mut f = [0u32; 3];
            let mut m = 0;
            for k in 0..4 {
                if k != j {
                    f[m] = c.vertices[k];
                    m += 1;
                }
            }
            f.sort_unstable();
            *facet_count.entry(f).or_default() += 1;
        }
    }
    assert!(
        facet_count.values().all(|&k| k <= 2),
        "a facet is in 3+ cells"
    );
    let pts: Vec<P> = ips.iter().map(|x| x.0).collect();
    assert_eq!(vol, hull_vol6(&pts), "cells do not tile the convex hull");
}

fn wp(x: f64, y: f64, z: f64, w: f64) -> WeightedPoint {
    WeightedPoint {
        position: [x, y, z],
        weight: w,
    }
}

fn random_points(rng: &mut ChaCha8Rng, n: usize, coord: i32, weight: i32) -> Vec<WeightedPoint> {
    (0..n)
        .map(|_| {
            wp(
                f64::from(rng.random_range(0..coord)),
                f64::from(rng.random_range(0..coord)),
                f64::from(rng.random_range(0..coord)),
                f64::from(rng.random_range(0..=weight)),
            )
        })
        .collect()
}

/// Builds with a given insertion order (tests the independence of the result from the order).
fn triangulate_in_order(points: &[WeightedPoint], order: &[u32]) -> Triangulation {
    build_in_order(points, order)
        .expect("consistent construction")
        .expect("non-degenerate test input")
}

// ---------------------------------------------------------------------------------------------
// Triangulation tests.

#[test]
fn random_small_integer_inputs_are_regular() {
    // Coordinates on a coarse grid: many duplicates, coplanar and cospherical subsets.
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut done = 0;
    for case in 0..260 {
        let n = rng.random_range(5..36);
        let coord = if case % 2 == 0 { 6 } else { 40 };
        let weight = [0, 3, 30][case % 3];
        let pts = random_points(&mut rng, n, coord, weight);
        match triangulate(&pts) {
            Ok(t) => {
                check_regular(&pts, &t);
                done += 1;
            }
            Err(TriangulationError::Degenerate(_)) => {}
            Err(e) => panic!("case {case}: {e}"),
        }
    }
    assert!(done >= 200, "only {done} non-degenerate cases");
}

#[test]
fn result_does_not_depend_on_insertion_order() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for case in 0..60 {
        let pts = random_points(&mut rng, 25, if case % 2 == 0 { 4 } else { 30 }, 4);
        let Ok(reference) = triangulate(&pts) else {
            continue;
        };
        for _ in 0..3 {
            let mut order: Vec<u32> = (0..pts.len() as u32).collect();
            for i in (1..order.len()).rev() {
                order.swap(i, rng.random_range(0..=i));
            }
            let t = triangulate_in_order(&pts, &order);
            assert_eq!(canonical(&t), canonical(&reference), "case {case}");
        }
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]
    /// Property form of the brute-force check: any small integer input that spans 3D.
    #[test]
    fn any_small_integer_input_is_regular(
        raw in proptest::collection::vec((0i32..7, 0i32..7, 0i32..7, 0i32..12), 5..28)
    ) {
        let pts: Vec<WeightedPoint> = raw
            .iter()
            .map(|&(x, y, z, w)| wp(f64::from(x), f64::from(y), f64::from(z), f64::from(w)))
            .collect();
        if let Ok(t) = triangulate(&pts) {
            check_regular(&pts, &t);
        }
    }
}

/// `k^3` points with the given spacing and weight.
fn cubic_lattice(k: i32, spacing: i32, w: f64) -> Vec<WeightedPoint> {
    let mut v = Vec::new();
    for x in 0..k {
        for y in 0..k {
            for z in 0..k {
                let s = f64::from(spacing);
                v.push(wp(f64::from(x) * s, f64::from(y) * s, f64::from(z) * s, w));
            }
        }
    }
    v
}

/// FCC points `x + y + z` even on the grid `0..k` scaled by 2 (nearest distance `2 sqrt 2`).
fn fcc_lattice(k: i32, w: f64) -> Vec<WeightedPoint> {
    let mut v = Vec::new();
    for x in 0..k {
        for y in 0..k {
            for z in 0..k {
                if (x + y + z) % 2 == 0 {
                    v.push(wp(f64::from(2 * x), f64::from(2 * y), f64::from(2 * z), w));
                }
            }
        }
    }
    v
}

#[test]
fn simple_cubic_lattice_is_regular() {
    for w in [0.0, 1.0] {
        let pts = cubic_lattice(5, 2, w);
        let t = triangulate(&pts).expect("lattice");
        check_regular(&pts, &t);
        assert!(t.hidden.is_empty());
        // Each unit cube of the lattice is split into tetrahedra: 64 cubes, 5 or 6 cells each.
        assert!(t.cells.len() >= 64 * 5);
    }
}

#[test]
fn fcc_lattice_is_regular() {
    let pts = fcc_lattice(7, 2.0); // touching spheres
    let t = triangulate(&pts).expect("lattice");
    check_regular(&pts, &t);
    assert!(t.hidden.is_empty());
}

fn with_walls(mut pts: Vec<WeightedPoint>, lo: f64, hi: f64) -> Vec<WeightedPoint> {
    pts.extend(wall_spheres([lo; 3], [hi; 3], DEFAULT_WALL_RADIUS_FACTOR));
    pts
}

#[test]
fn lattices_with_wall_spheres_are_regular() {
    let pts = with_walls(fcc_lattice(5, 2.0), 0.0, 8.0);
    let t = triangulate(&pts).expect("lattice with walls");
    check_regular(&pts, &t);
    assert!(t.hidden.is_empty());
    let pts = with_walls(cubic_lattice(4, 2, 1.0), 0.0, 6.0);
    let t = triangulate(&pts).expect("lattice with walls");
    check_regular(&pts, &t);
}

#[test]
fn random_spheres_with_walls_are_regular() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..12 {
        let n = rng.random_range(4..25);
        let pts = with_walls(random_points(&mut rng, n, 17, 9), 0.0, 16.0);
        let t = triangulate(&pts).expect("walls span 3D");
        check_regular(&pts, &t);
        // Walls are extreme points of the hull: never hidden.
        assert!(t.hidden.iter().all(|&h| (h as usize) < n));
    }
}

#[test]
fn wall_spheres_are_tangent_to_the_faces() {
    let w = wall_spheres([0.0, -1.0, 2.0], [4.0, 3.0, 5.0], 10.0);
    let r = 40.0; // 10 x y-extent
    assert_eq!(w[0].position, [-r, 1.0, 3.5]);
    assert_eq!(w[1].position, [4.0 + r, 1.0, 3.5]);
    assert_eq!(w[2].position, [2.0, -1.0 - r, 3.5]);
    assert_eq!(w[5].position, [2.0, 1.0, 5.0 + r]);
    assert!(w.iter().all(|p| p.weight == r * r));
}

#[test]
fn duplicated_centres_keep_the_heaviest() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..20 {
        let base = random_points(&mut rng, 12, 20, 4);
        let mut pts = base.clone();
        // Same centre, same weight; and same centre, larger weight.
        pts.extend(base.iter().take(6).copied());
        pts.extend(
            base.iter()
                .skip(6)
                .map(|p| wp(p.position[0], p.position[1], p.position[2], p.weight + 1.0)),
        );
        let Ok(t) = triangulate(&pts) else { continue };
        check_regular(&pts, &t);
        for i in 0..12 {
            // The original is hidden by its copy in both cases (equal weights: higher index wins).
            assert!(
                t.hidden.binary_search(&(i as u32)).is_ok(),
                "original {i} not hidden"
            );
        }
    }
}

/// 3 x 3 x 3 touching spheres of radius 4 (spacing 8), the centre one at index 13, plus spheres
/// inside the centre one: (9, 8, 8) radius 1 and the point (8, 7, 9). Inside the central
/// sphere's neighbourhood their lifted points lie above the lower hull of the others: hidden.
fn spheres_inside_a_big_one() -> Vec<WeightedPoint> {
    let mut pts = cubic_lattice(3, 8, 16.0);
    pts.push(wp(9.0, 8.0, 8.0, 1.0));
    pts.push(wp(8.0, 7.0, 9.0, 0.0));
    pts
}

#[test]
fn small_sphere_inside_a_big_one_is_hidden() {
    let mut pts = spheres_inside_a_big_one();
    // A smaller sphere at the big one's centre as well.
    pts.push(wp(8.0, 8.0, 8.0, 9.0));
    let t = triangulate(&pts).expect("spans 3D");
    check_regular(&pts, &t);
    assert_eq!(t.hidden, vec![27, 28, 29]);
    // The big sphere is not hidden by the smaller one at its centre, whatever their order.
    pts.swap(13, 29);
    let t = triangulate(&pts).expect("spans 3D");
    check_regular(&pts, &t);
    assert_eq!(t.hidden, vec![13, 27, 28]);
}

#[test]
fn points_hidden_by_a_later_insertion_are_reported() {
    // Insert everything but the big central sphere, then the small ones (not hidden yet), then
    // the big sphere, which removes them from the triangulation.
    let pts = spheres_inside_a_big_one();
    let mut order: Vec<u32> = (0..27).filter(|&i| i != 13).collect();
    order.extend([27, 28]);
    let before = triangulate_in_order(&pts, &order);
    assert!(before.hidden.is_empty());
    order.push(13);
    let t = triangulate_in_order(&pts, &order);
    check_regular(&pts, &t);
    assert_eq!(t.hidden, vec![27, 28]);
    assert_eq!(
        canonical(&t),
        canonical(&triangulate(&pts).expect("spans 3D"))
    );
}

#[test]
fn translated_and_scaled_copies_give_the_same_cells() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for case in 0..20 {
        let mut pts = if case % 2 == 0 {
            fcc_lattice(4, 2.0)
        } else {
            cubic_lattice(3, 2, 1.0)
        };
        pts.extend(random_points(&mut rng, 6, 4, 2));
        let reference = triangulate(&pts).expect("spans 3D");
        check_regular(&pts, &reference);
        let shift = [
            f64::from(rng.random_range(-50..50)),
            f64::from(rng.random_range(-50..50)),
            f64::from(rng.random_range(-50..50)),
        ];
        for scale in [1.0, 2.0, 0.5, 8.0] {
            let moved: Vec<WeightedPoint> = pts
                .iter()
                .map(|p| WeightedPoint {
                    position: [
                        (p.position[0] + shift[0]) * scale,
                        (p.position[1] + shift[1]) * scale,
                        (p.position[2] + shift[2]) * scale,
                    ],
                    weight: p.weight * scale * scale,
                })
                .collect();
            let t = triangulate(&moved).expect("spans 3D");
            assert_eq!(
                canonical(&t),
                canonical(&reference),
                "case {case} scale {scale}"
            );
        }
    }
}

#[test]
fn output_is_deterministic() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let pts = with_walls(random_points(&mut rng, 300, 1000, 100), 0.0, 999.0);
    let a = triangulate(&pts).expect("spans 3D");
    let b = triangulate(&pts).expect("spans 3D");
    assert_eq!(a, b);
}

/// The cells, their order and their neighbours are pinned: pore ids (and so every drying result)
/// follow the cell order, so a change of the construction that reorders cells must show here.
/// The digests were taken with the construction of commit 29aebaa (the results baseline).
#[test]
fn cell_order_is_pinned() {
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    let mut spheres = Vec::new();
    for x in 0..12 {
        for y in 0..12 {
            for z in 0..12 {
                let r: f64 = rng.random_range(0.5..1.0);
                let slack = 1.0 - r;
                let c =
                    [x, y, z].map(|i| 2.0 * f64::from(i) + 1.0 + rng.random_range(-slack..=slack));
                spheres.push(WeightedPoint {
                    position: c,
                    weight: r * r,
                });
                // A small sphere inside every third big one: hidden points.
                if x % 3 == 0 {
                    spheres.push(WeightedPoint {
                        position: [c[0] + 0.1 * r, c[1], c[2]],
                        weight: 0.09 * r * r,
                    });
                }
            }
        }
    }
    let random = with_walls(spheres, 0.0, 24.0);
    // Touching spheres: full of exact ties.
    let lattice = with_walls(fcc_lattice(7, 2.0), -1.5, 13.5);
    for (name, pts, cells, hidden, expected) in [
        ("random", random, 10877, 576, 0xef9c_642d_6c87_e9b7_u64),
        ("fcc", lattice, 908, 0, 0xb300_e4a2_6bcc_b6be),
    ] {
        let t = triangulate(&pts).expect("spans 3D");
        // FNV-1a over vertices, neighbours (u32::MAX for none, as the baseline stored them) and
        // hidden points.
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |x: u32| h = (h ^ u64::from(x)).wrapping_mul(0x100_0000_01b3);
        for c in &t.cells {
            c.vertices.iter().for_each(|&v| eat(v));
            c.neighbours
                .iter()
                .for_each(|n| eat(n.map_or(u32::MAX, |n| n.index() as u32)));
        }
        t.hidden.iter().for_each(|&x| eat(x));
        assert_eq!(
            (t.cells.len(), t.hidden.len(), h),
            (cells, hidden, expected),
            "{name}: the triangulation changed"
        );
    }
}

#[test]
fn typed_cell_ids_cost_no_memory() {
    assert_eq!(std::mem::size_of::<Option<CellId>>(), 4);
    assert_eq!(std::mem::size_of::<Cell>(), 32);
}

#[test]
fn bad_input_is_named() {
    let mut pts = cubic_lattice(2, 1, 0.0);
    pts[3].position[1] = f64::NAN;
    assert_eq!(
        triangulate(&pts),
        Err(TriangulationError::NotFinite {
            index: 3,
            what: "position"
        })
    );
    let mut pts = cubic_lattice(2, 1, 0.0);
    pts[5].weight = f64::INFINITY;
    assert_eq!(
        triangulate(&pts),
        Err(TriangulationError::NotFinite {
            index: 5,
            what: "weight"
        })
    );
    let mut pts = cubic_lattice(2, 1, 0.0);
    pts[2].position[0] = 1e70;
    assert_eq!(
        triangulate(&pts),
        Err(TriangulationError::OutOfRange {
            index: 2,
            what: "position"
        })
    );
    let flat: Vec<WeightedPoint> = (0..10)
        .map(|i| wp(f64::from(i), f64::from(i * i), 0.0, 0.0))
        .collect();
    assert_eq!(triangulate(&flat), Err(TriangulationError::Degenerate(10)));
    assert_eq!(triangulate(&[]), Err(TriangulationError::Degenerate(0)));
}

#[test]
fn random_real_inputs_satisfy_the_exact_predicates() {
    // Non-integer inputs: check regularity with the crate's own exact predicates (the integer
    // tests above check those predicates independently).
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..20 {
        let n = rng.random_range(10..60);
        let mut pts: Vec<WeightedPoint> = (0..n)
            .map(|_| {
                let r: f64 = rng.random_range(0.5..1.0);
                wp(rng.random(), rng.random(), rng.random(), r * r * 0.01)
            })
            .collect();
        pts.extend(wall_spheres([0.0; 3], [1.0; 3], DEFAULT_WALL_RADIUS_FACTOR));
        let t = triangulate(&pts).expect("spans 3D");
        let mut seen = vec![false; pts.len()];
        for c in &t.cells {
            let v = c.vertices.map(|i| &pts[i as usize]);
            assert!(
                orient3d(
                    &v[0].position,
                    &v[1].position,
                    &v[2].position,
                    &v[3].position
                ) > 0
            );
            for (i, q) in pts.iter().enumerate() {
                let pw = power_test(
                    (&v[0].position, v[0].weight),
                    (&v[1].position, v[1].weight),
                    (&v[2].position, v[2].weight),
                    (&v[3].position, v[3].weight),
                    (&q.position, q.weight),
                );
                assert!(pw <= 0, "point {i} in conflict");
            }
            for &i in &c.vertices {
                seen[i as usize] = true;
            }
        }
        for (i, s) in seen.iter().enumerate() {
            assert!(*s != t.hidden.binary_search(&(i as u32)).is_ok());
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Predicates against big-integer evaluation.

/// Exact integer `x * 2^SHIFT` of a finite double.
const SHIFT: i64 = 1100;

fn big(x: f64, shift: i64) -> BigInt {
    if x == 0.0 {
        return BigInt::from(0);
    }
    let bits = x.to_bits();
    let sign = if bits >> 63 == 1 { -1 } else { 1 };
    let exp = ((bits >> 52) & 0x7ff) as i64;
    let frac = bits & ((1u64 << 52) - 1);
    let (m, e) = if exp == 0 {
        (frac, -1074)
    } else {
        (frac | (1u64 << 52), exp - 1075)
    };
    let s = e + shift;
    assert!(s >= 0);
    BigInt::from(sign) * (BigInt::from(m) << (s as usize))
}

fn big_sign(x: &BigInt) -> i32 {
    match x.sign() {
        num_bigint::Sign::Minus => -1,
        num_bigint::Sign::NoSign => 0,
        num_bigint::Sign::Plus => 1,
    }
}

type BP = [BigInt; 3];

fn bsub(a: &BP, b: &BP) -> BP {
    [&a[0] - &b[0], &a[1] - &b[1], &a[2] - &b[2]]
}

fn bdet3(a: &BP, b: &BP, c: &BP) -> BigInt {
    &a[0] * (&b[1] * &c[2] - &b[2] * &c[1]) - &a[1] * (&b[0] * &c[2] - &b[2] * &c[0])
        + &a[2] * (&b[0] * &c[1] - &b[1] * &c[0])
}

fn bp(p: &[f64; 3]) -> BP {
    [big(p[0], SHIFT), big(p[1], SHIFT), big(p[2], SHIFT)]
}

fn orient_big(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3], d: &[f64; 3]) -> i32 {
    let (a, b, c, d) = (bp(a), bp(b), bp(c), bp(d));
    big_sign(&bdet3(&bsub(&b, &a), &bsub(&c, &a), &bsub(&d, &a)))
}

/// Power test from the 5x5 lifted determinant with heights `|p|^2 - w` (raw coordinates),
/// expanded along the ones column: an evaluation independent of the crate's translated form.
fn power_big(s: [(&[f64; 3], f64); 5]) -> i32 {
    let rows: Vec<(BP, BigInt)> = s
        .iter()
        .map(|(p, w)| {
            let q = bp(p);
            let h = &q[0] * &q[0] + &q[1] * &q[1] + &q[2] * &q[2] - big(*w, 2 * SHIFT);
            (q, h)
        })
        .collect();
    // det of the 4x4 matrix [x y z h] of the rows other than `skip`.
    let det4 = |skip: usize| {
        let r: Vec<&(BP, BigInt)> = (0..5).filter(|&i| i != skip).map(|i| &rows[i]).collect();
        let mut total = BigInt::from(0);
        for k in 0..4 {
            let others: Vec<&BP> = (0..4).filter(|&i| i != k).map(|i| &r[i].0).collect();
            let m = bdet3(others[0], others[1], others[2]);
            let term = &r[k].1 * m;
            // Column 4 cofactor sign (-1)^(k + 4).
            if k % 2 == 0 {
                total -= term;
            } else {
                total += term;
            }
        }
        total
    };
    // 5x5 det along the ones column (column 5): sum_i (-1)^(i+5) det4(without i).
    let mut det5 = BigInt::from(0);
    for i in 0..5 {
        if i % 2 == 0 {
            det5 += det4(i);
        } else {
            det5 -= det4(i);
        }
    }
    // power_test = -det5 (see predicates.rs).
    -big_sign(&det5)
}

fn near(rng: &mut ChaCha8Rng, x: f64, ulps: i64) -> f64 {
    let k = rng.random_range(-ulps..=ulps);
    f64::from_bits((x.to_bits() as i64 + k) as u64)
}

#[test]
fn orient3d_matches_big_integers() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut zeros = 0;
    for case in 0..3000 {
        let mut p: Vec<[f64; 3]> = (0..4)
            .map(|_| {
                [
                    rng.random::<f64>(),
                    rng.random::<f64>(),
                    rng.random::<f64>(),
                ]
            })
            .collect();
        if case % 3 == 1 {
            // Nearly coplanar: d on the plane abc up to a few ulps.
            let (s, t): (f64, f64) = (rng.random(), rng.random());
            let (a, b, c) = (p[0], p[1], p[2]);
            for (k, x) in p[3].iter_mut().enumerate() {
                let v = a[k] + s * (b[k] - a[k]) + t * (c[k] - a[k]);
                *x = near(&mut rng, v, 2);
            }
        } else if case % 3 == 2 {
            // Exactly coplanar on a dyadic grid, far from the origin.
            for q in p.iter_mut() {
                *q = [
                    1e6 + f64::from(rng.random_range(0..8)) * 0.125,
                    -3e5 + f64::from(rng.random_range(0..8)) * 0.125,
                    7.0,
                ];
            }
        }
        let s = orient3d(&p[0], &p[1], &p[2], &p[3]);
        assert_eq!(s, orient_big(&p[0], &p[1], &p[2], &p[3]), "case {case}");
        zeros += i32::from(s == 0);
    }
    assert!(zeros > 900, "degenerate cases were tested: {zeros}");
}

/// `power_test` of the five weighted points, checked against the big-integer evaluation.
fn power_test_against_big(p: &[[f64; 3]], w: &[f64], case: usize) -> i32 {
    let site = |k: usize| (&p[k], w[k]);
    let s = power_test(site(0), site(1), site(2), site(3), site(4));
    let e = power_big([site(0), site(1), site(2), site(3), site(4)]);
    assert_eq!(s, e, "case {case}: {p:?} {w:?}");
    s
}

#[test]
fn power_test_matches_big_integers() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut zeros = 0;
    for case in 0..1500 {
        let mut p: Vec<[f64; 3]> = (0..5)
            .map(|_| {
                [
                    rng.random::<f64>(),
                    rng.random::<f64>(),
                    rng.random::<f64>(),
                ]
            })
            .collect();
        let mut w: Vec<f64> = (0..5).map(|_| rng.random::<f64>() * 0.01).collect();
        match case % 6 {
            1 => {
                // e nearly orthogonal to the orthosphere of abcd: sphere through four points
                // of the unit sphere, e on it up to a few ulps (unweighted).
                for q in p.iter_mut() {
                    let (u, v): (f64, f64) = (
                        rng.random_range(0.0..std::f64::consts::TAU),
                        rng.random_range(-1.0..1.0),
                    );
                    let r = (1.0 - v * v).sqrt();
                    *q = [
                        near(&mut rng, r * u.cos(), 1),
                        near(&mut rng, r * u.sin(), 1),
                        v,
                    ];
                }
                w = vec![0.0; 5];
            }
            2 => {
                // Exact ties on an integer lattice with equal weights.
                for q in p.iter_mut() {
                    *q = [
                        f64::from(rng.random_range(0..3)),
                        f64::from(rng.random_range(0..3)),
                        f64::from(rng.random_range(0..3)),
                    ];
                }
                w = vec![0.25; 5];
            }
            3 => {
                // A wall sphere: huge centre offset and weight (R_w = 5e4).
                let r = 5e4;
                p[0] = [-r, 0.5, 0.5];
                w[0] = r * r;
                for q in p.iter_mut().skip(1) {
                    q[0] = near(&mut rng, q[0] * 1e-6, 3);
                }
            }
            4 => {
                // Dyadic lattice far from the origin, tiny weights differences.
                for (q, wq) in p.iter_mut().zip(w.iter_mut()) {
                    *q = [
                        1e3 + f64::from(rng.random_range(0..3)) * 0.5,
                        1e3 + f64::from(rng.random_range(0..3)) * 0.5,
                        1e3 + f64::from(rng.random_range(0..3)) * 0.5,
                    ];
                    *wq = 0.0625 * f64::from(rng.random_range(0..2));
                }
            }
            5 => {
                // Lattice ties too large for exact floating-point evaluation: integer
                // differences up to 2^13, degree-5 terms near 2^65 (expansion stage).
                for q in p.iter_mut() {
                    *q = [
                        3e6 + 4097.0 * f64::from(rng.random_range(0..3)),
                        -7e5 + 4097.0 * f64::from(rng.random_range(0..3)),
                        4097.0 * f64::from(rng.random_range(0..3)),
                    ];
                }
                w = vec![1e6; 5];
            }
            _ => {}
        }
        let s = power_test_against_big(&p, &w, case);
        zeros += i32::from(s == 0);
    }
    assert!(zeros > 100, "degenerate cases were tested: {zeros}");
}

/// The integer stage on what defeats the float stages: an FCC lattice of spacing 1/29 (not
/// dyadic, so rounded coordinates turn the lattice's cospherical ties into near-ties whose
/// differences are exact but need ~50 bits). Checked against the big-integer determinant and
/// the expansion stage, and the stage must actually decide these cases.
#[test]
fn integer_stage_matches_big_integers_on_a_rounded_lattice() {
    use super::predicates::{power_test_exact_single_for_tests, power_test_integer};
    let mut rng = ChaCha8Rng::seed_from_u64(29);
    let a = 1.0 / 29.0;
    let basis = [
        [0.0, 0.0, 0.0],
        [0.5, 0.5, 0.0],
        [0.5, 0.0, 0.5],
        [0.0, 0.5, 0.5],
    ];
    let r2 = (a / (2.0 * 2f64.sqrt())).powi(2);
    let (mut decided, mut zeros) = (0, 0);
    for case in 0..3000 {
        let o = [0, 1, 2].map(|_| rng.random_range(0..27) as f64);
        let p: Vec<[f64; 3]> = (0..5)
            .map(|_| {
                let b = basis[rng.random_range(0..4)];
                let c = [0, 1, 2].map(|_| rng.random_range(0..2) as f64);
                [0, 1, 2].map(|k| (o[k] + c[k] + b[k]) * a)
            })
            .collect();
        // Equal weights, or small dyadic weight differences.
        let w: Vec<f64> = (0..5)
            .map(|_| {
                if case % 2 == 0 {
                    r2
                } else {
                    r2 * (1.0 + rng.random_range(0..3) as f64 / 64.0)
                }
            })
            .collect();
        let e = power_test_against_big(&p, &w, case);
        let Some(g) = super::predicates::dyadic_grain_for_tests(&p, &w) else {
            continue;
        };
        if let Some(si) = power_test_integer(
            [&p[0], &p[1], &p[2], &p[3]],
            &p[4],
            [w[0], w[1], w[2], w[3]],
            w[4],
            g,
        ) {
            assert_eq!(si, e, "case {case}");
            let x = [0, 1, 2, 3].map(|i| [0, 1, 2].map(|k| p[i][k] - p[4][k]));
            assert_eq!(
                power_test_exact_single_for_tests(&x, [w[0], w[1], w[2], w[3]], w[4]),
                e
            );
            decided += 1;
            zeros += i32::from(si == 0);
        }
    }
    assert!(
        decided > 2500,
        "the integer stage decided {decided} of 3000"
    );
    assert!(zeros > 50, "exact ties were tested: {zeros}");
}

#[test]
fn power_test_sign_convention() {
    // Unit-cube corner tetrahedron, positively oriented; its circumcentre is (0.5, 0.5, 0.5).
    let a = [0.0, 0.0, 0.0];
    let b = [1.0, 0.0, 0.0];
    let c = [0.0, 1.0, 0.0];
    let d = [0.0, 0.0, 1.0];
    assert_eq!(orient3d(&a, &b, &c, &d), 1);
    assert_eq!(orient3d(&b, &a, &c, &d), -1);
    let t = |e: [f64; 3], w: f64| power_test((&a, 0.0), (&b, 0.0), (&c, 0.0), (&d, 0.0), (&e, w));
    assert_eq!(t([0.5, 0.5, 0.5], 0.0), 1, "centre is inside");
    assert_eq!(t([1.0, 1.0, 1.0], 0.0), 0, "cube corner is on the sphere");
    assert_eq!(t([2.0, 2.0, 2.0], 0.0), -1, "far point is outside");
    // Outside, but heavy enough to be in conflict: power distance 3 x 1.5^2 - 0.75 = 6 < w.
    assert_eq!(t([2.0, 2.0, 2.0], 6.5), 1);
    assert_eq!(t([2.0, 2.0, 2.0], 6.0), 0);
}

#[test]
fn perturbation_breaks_every_tie() {
    // Cospherical: the cube corner on the circumsphere. The perturbed test decides by rank.
    use super::predicates::{power_test_perturbed, Site};
    let pts = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 1.0, 1.0],
    ];
    let site = |i: usize, rank: u32| Site {
        p: &pts[i],
        w: 0.0,
        rank,
    };
    // The query has the highest rank: infinitesimally heavier, so in conflict.
    let hi = power_test_perturbed([site(0, 0), site(1, 1), site(2, 2), site(3, 3), site(4, 9)]);
    assert_eq!(hi, 1);
    // b ranks highest: a heavier b shrinks the orthosphere on its side, where e is.
    let lo = power_test_perturbed([site(0, 0), site(1, 5), site(2, 2), site(3, 3), site(4, 1)]);
    assert_eq!(lo, -1);
    // a ranks highest: a heavier a pushes the orthosphere towards e, across the plane bcd.
    let across = power_test_perturbed([site(0, 5), site(1, 1), site(2, 2), site(3, 3), site(4, 0)]);
    assert_eq!(across, 1);
}
