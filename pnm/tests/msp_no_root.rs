//! MS-P facets whose dF has no root in [half-gap, inscribed circle] (issue 18): one very wide gap
//! in an obtuse facet. dF stays positive over the whole bracket but decreases towards the
//! inscribed circle, which is where a bisection that never checks the ends finishes (Yade takes
//! the inscribed circle on such facets of Bi 860 and Poly 1164); drysim takes the half-gap. The
//! argument is in docs/network.md ("MS-P without a root"); these tests pin its premises on a
//! constructed facet of that shape and the consequence (r_ce continuous in the gap).

use pnm::network::entry_radius::{EntryRadiusSource, TriangleThroat};

/// Points of the dense scan of dF over the bracket.
const SCAN: usize = 10_000;

/// Smallest dF over `SCAN` points of [lo, hi].
fn min_d_f(t: &TriangleThroat, lo: f64, hi: f64) -> f64 {
    (0..=SCAN)
        .map(|k| t.d_f(lo + (hi - lo) * k as f64 / SCAN as f64))
        .fold(f64::INFINITY, f64::min)
}

/// Centre of the circle of radius `rho` tangent to all three sphere circles, in the plane with
/// c0 = (0, 0), c2 on the positive x axis and c1 above it: the intersection of the circles of
/// radius R + rho about c0 and c2 that lies at distance R1 + rho from c1. Returns it with c1.
fn tangent_centre(t: &TriangleThroat, rho: f64) -> ([f64; 2], [f64; 2]) {
    let [e0, e1, e2] = t.edges;
    let [r0, r1, r2] = t.radii;
    // c1 from its distances e2 (to c0) and e0 (to c2).
    let x1 = (e2 * e2 - e0 * e0 + e1 * e1) / (2.0 * e1);
    let c1 = [x1, (e2 * e2 - x1 * x1).sqrt()];
    let (a, b) = (r0 + rho, r2 + rho);
    let x = (a * a - b * b + e1 * e1) / (2.0 * e1);
    let y = (a * a - x * x).max(0.0).sqrt();
    let dist = |p: [f64; 2]| ((p[0] - c1[0]).powi(2) + (p[1] - c1[1]).powi(2)).sqrt();
    let best = [[x, y], [x, -y]]
        .into_iter()
        .min_by(|p, q| {
            let (dp, dq) = ((dist(*p) - r1 - rho).abs(), (dist(*q) - r1 - rho).abs());
            dp.total_cmp(&dq)
        })
        .unwrap_or([x, y]);
    (best, c1)
}

/// The Bi 860 facet found by the probe of the old network (three fine spheres, r = 0.0939 mm,
/// centre distances 0.209, 0.470 and 0.287 mm), scaled to unit radii.
fn bi860_facet() -> TriangleThroat {
    let r = 9.389_676_250_823_031e-5;
    TriangleThroat {
        radii: [1.0; 3],
        edges: [
            2.090_006_950_428_911_2e-4 / r,
            4.698_462_196_966_658_6e-4 / r,
            2.871_146_461_279_616_7e-4 / r,
        ],
    }
}

#[test]
fn wide_gap_facet_without_root_takes_the_half_gap() {
    let t = bi860_facet();
    let lo = t.lower_bound();
    let hi = t.upper_bound().expect("the facet has a tangent circle");
    // The widest gap is the pair (0, 2), opposite vertex 1.
    assert_eq!(lo, 0.5 * (t.edges[1] - t.radii[0] - t.radii[2]));
    assert!(hi > 1.9 * lo, "lo {lo} hi {hi}");
    // Obtuse at vertex 1 (the premise of the argument): the circle tangent to all three spheres
    // lies beyond the long edge, outside the facet, so it is no opening of this throat.
    let [e0, e1, e2] = t.edges;
    assert!(e0 * e0 + e2 * e2 < e1 * e1);
    let (p, c1) = tangent_centre(&t, hi);
    let dist = |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    assert!((dist(p, [0.0, 0.0]) - 1.0 - hi).abs() < 1e-9 * hi);
    assert!((dist(p, [e1, 0.0]) - 1.0 - hi).abs() < 1e-9 * hi);
    assert!(
        (dist(p, c1) - 1.0 - hi).abs() < 1e-6 * hi,
        "tangent to sphere 1"
    );
    assert!(
        p[1] * c1[1] < 0.0,
        "centre {p:?} on the far side of the long edge"
    );
    // No root: dF > 0 everywhere in the bracket, and larger at the half-gap than at the
    // inscribed circle (the shape on which the two codes part).
    assert!(min_d_f(&t, lo, hi) > 0.0);
    assert!(t.d_f(lo) > t.d_f(hi));
    let (r, source) = t.entry_radius(1e-12);
    assert_eq!(source, EntryRadiusSource::LowerBound);
    assert_eq!(r, lo);
}

/// Two touching pairs and one gap 2g between spheres 0 and 2: for g in 0.60-0.95 radii dF has no
/// root in the bracket, and the facets on both sides of dF(lo) = dF(hi) are included. The entry
/// radius is the half-gap g throughout, so it is continuous in g; "the inscribed circle when dF
/// decreases" would jump by the factor hi / lo where the order of dF(lo) and dF(hi) flips.
#[test]
fn no_root_entry_radius_is_continuous_in_the_gap() {
    let (mut increasing, mut decreasing) = (0, 0);
    let mut largest_jump_of_the_other_rule: f64 = 0.0;
    let mut previous: Option<(f64, bool, f64)> = None;
    for k in 0..=35 {
        let g = 0.60 + 0.01 * k as f64;
        let t = TriangleThroat {
            radii: [1.0; 3],
            edges: [2.0, 2.0 + 2.0 * g, 2.0],
        };
        let lo = t.lower_bound();
        let hi = t.upper_bound().expect("tangent circle");
        assert!((lo - g).abs() < 1e-12);
        assert!(min_d_f(&t, lo, hi) > 0.0, "g = {g}: a root in the bracket");
        let falls = t.d_f(lo) > t.d_f(hi);
        if falls {
            decreasing += 1;
        } else {
            increasing += 1;
        }
        let (r, source) = t.entry_radius(1e-12);
        assert_eq!(source, EntryRadiusSource::LowerBound, "g = {g}");
        assert!((r - g).abs() < 1e-12, "g = {g}: r_ce {r}");
        if let Some((r_prev, falls_prev, hi_prev)) = previous {
            assert!((r - r_prev - 0.01).abs() < 1e-9);
            let other = |falls: bool, lo: f64, hi: f64| if falls { hi } else { lo };
            let jump = (other(falls, lo, hi) - other(falls_prev, r_prev, hi_prev)).abs();
            largest_jump_of_the_other_rule = largest_jump_of_the_other_rule.max(jump);
        }
        previous = Some((r, falls, hi));
    }
    assert!(
        increasing > 0 && decreasing > 0,
        "{increasing} {decreasing}"
    );
    assert!(
        largest_jump_of_the_other_rule > 0.1,
        "{largest_jump_of_the_other_rule}"
    );
}
