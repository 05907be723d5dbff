//! Exact geometric predicates: a floating-point evaluation with a forward error bound (the
//! filter), and an exact expansion-arithmetic evaluation when the filter cannot decide.
//!
//! Error bounds: every quantity is a polynomial in the rounded input differences. If a monomial
//! passes through `k` roundings (a difference, a product or a sum each count one, products add
//! the counts of their factors), the computed value differs from the exact one by at most
//! `gamma_k * P`, with `P` the same expression evaluated on absolute values (the permanent) and
//! `gamma_k = k u / (1 - k u)`, `u = 2^-53`. Orient3d has `k = 8`, the power test `k = 17`; the
//! constants below round up and absorb the rounding of `P` itself.

use super::expansion::{
    mul_into, scale_into, sign_of_slice, sum_into, two_diff, two_product, two_products_diff,
    Expansion,
};
use super::wide::{mul_i128_wide, mul_i64_i128};

/// Unit roundoff of `f64`.
const U: f64 = f64::EPSILON * 0.5;
/// Filter bound factor for [`orient3d`] (k = 8, rounded up).
const ORIENT3D_BOUND: f64 = 9.0 * U;
/// Filter bound factor for orient2d (k = 5: differences 1, products 3, difference 4, rounded up).
const ORIENT2D_BOUND: f64 = 6.0 * U;
/// Filter bound factor for the power test (k = 17, rounded up).
const POWER_BOUND: f64 = 18.0 * U;
/// Filter bound factor for the coplanar power test (k = 6 (lift) + 4 (2x2) + 1 + 2 = 13).
const POWER2D_BOUND: f64 = 14.0 * U;
/// Below this permanent the error model may fail (underflow): decide exactly.
const TINY: f64 = 1e-280;

/// `x` is an odd multiple of `2^low_exponent(x)` (`x != 0`).
#[inline]
fn low_exponent(x: f64) -> i32 {
    let bits = x.to_bits();
    let exp = ((bits >> 52) & 0x7ff) as i32;
    let mant = bits & ((1u64 << 52) - 1);
    if exp == 0 {
        -1074 + mant.trailing_zeros() as i32
    } else {
        exp - 1075 + (mant | (1u64 << 52)).trailing_zeros() as i32
    }
}

/// Second exact stage, for lattices: if every coordinate difference `p - q` and weight
/// difference `w - wq` is exact in `f64`, returns `g` such that the coordinate differences are
/// integer multiples of `2^g` and the weight differences of `2^(2g)`. Then every intermediate
/// of degree `k` is a multiple of `2^(kg)`, and the floating-point evaluation is exact when each
/// intermediate (bounded by its permanent) stays below `2^(53 + kg)` ([`exact_limit`]).
fn dyadic_grain(pts: &[&[f64; 3]], q: &[f64; 3], ws: &[f64], wq: f64) -> Option<i32> {
    let mut g = i32::MAX;
    for p in pts {
        for k in 0..3 {
            let (x, t) = two_diff(p[k], q[k]);
            if t != 0.0 {
                return None;
            }
            if x != 0.0 {
                g = g.min(low_exponent(x));
            }
        }
    }
    for &w in ws {
        let (x, t) = two_diff(w, wq);
        if t != 0.0 {
            return None;
        }
        if x != 0.0 {
            g = g.min(low_exponent(x).div_euclid(2));
        }
    }
    Some(if g == i32::MAX { 0 } else { g })
}

/// Magnitude below which a multiple of `2^(kg)` is exactly representable (with a margin for
/// the rounding of the permanent that bounds it).
#[inline]
fn exact_limit(k: i32, g: i32) -> f64 {
    if k * g < -1074 {
        // Multiples of 2^(kg) below the subnormal grain are not all representable.
        return 0.0;
    }
    2f64.powi(53 + k * g) * (1.0 - 1e-9)
}

#[inline(always)]
fn sign_of(x: f64) -> i32 {
    if x > 0.0 {
        1
    } else if x < 0.0 {
        -1
    } else {
        0
    }
}

/// Orientation of four points: the sign of `det[b - a; c - a; d - a]` (rows), i.e. positive when
/// `d` lies on the side of the plane `abc` that `(b - a) x (c - a)` points to, zero when the four
/// points are coplanar. Exact for all finite inputs.
pub fn orient3d(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3], d: &[f64; 3]) -> i32 {
    let (ux, uy, uz) = (b[0] - a[0], b[1] - a[1], b[2] - a[2]);
    let (vx, vy, vz) = (c[0] - a[0], c[1] - a[1], c[2] - a[2]);
    let (wx, wy, wz) = (d[0] - a[0], d[1] - a[1], d[2] - a[2]);
    let m1 = vy * wz - vz * wy;
    let m2 = vz * wx - vx * wz;
    let m3 = vx * wy - vy * wx;
    let det = ux * m1 + uy * m2 + uz * m3;
    let p1 = (vy * wz).abs() + (vz * wy).abs();
    let p2 = (vz * wx).abs() + (vx * wz).abs();
    let p3 = (vx * wy).abs() + (vy * wx).abs();
    let perm = ux.abs() * p1 + uy.abs() * p2 + uz.abs() * p3;
    let bound = ORIENT3D_BOUND * perm;
    if (det > bound || -det > bound) && perm > TINY {
        return sign_of(det);
    }
    if let Some(g) = dyadic_grain(&[a, b, c, d][1..], a, &[], 0.0) {
        let p2 = p1.max(p2).max(p3);
        if p2 < exact_limit(2, g) && perm < exact_limit(3, g) {
            return sign_of(det);
        }
    }
    orient3d_exact(a, b, c, d)
}

fn diff3(p: &[f64; 3], q: &[f64; 3]) -> [Expansion; 3] {
    [
        Expansion::diff(p[0], q[0]),
        Expansion::diff(p[1], q[1]),
        Expansion::diff(p[2], q[2]),
    ]
}

/// `det[u; v; w]` of three exact 3-vectors.
fn det3_exact(u: &[Expansion; 3], v: &[Expansion; 3], w: &[Expansion; 3]) -> Expansion {
    let m1 = v[1].mul(&w[2]).sub(&v[2].mul(&w[1]));
    let m2 = v[2].mul(&w[0]).sub(&v[0].mul(&w[2]));
    let m3 = v[0].mul(&w[1]).sub(&v[1].mul(&w[0]));
    u[0].mul(&m1).add(&u[1].mul(&m2)).add(&u[2].mul(&m3))
}

#[inline(never)]
fn orient3d_exact(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3], d: &[f64; 3]) -> i32 {
    if let (Some(u), Some(v), Some(w)) = (exact_diff3(b, a), exact_diff3(c, a), exact_diff3(d, a)) {
        let mut m = [0.0; 24];
        let l = det3_single(&u, &v, &w, &mut m);
        return sign_of_slice(&m[..l]);
    }
    let u = diff3(b, a);
    let v = diff3(c, a);
    let w = diff3(d, a);
    det3_exact(&u, &v, &w).sign()
}

/// Orientation of three points projected on the coordinate plane `(i, j)`: the sign of
/// `(b_i - a_i)(c_j - a_j) - (b_j - a_j)(c_i - a_i)`. Exact.
pub(crate) fn orient2d(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3], i: usize, j: usize) -> i32 {
    let (ux, uy) = (b[i] - a[i], b[j] - a[j]);
    let (vx, vy) = (c[i] - a[i], c[j] - a[j]);
    let det = ux * vy - uy * vx;
    let perm = (ux * vy).abs() + (uy * vx).abs();
    let bound = ORIENT2D_BOUND * perm;
    if (det > bound || -det > bound) && perm > TINY {
        return sign_of(det);
    }
    let ux = Expansion::diff(b[i], a[i]);
    let uy = Expansion::diff(b[j], a[j]);
    let vx = Expansion::diff(c[i], a[i]);
    let vy = Expansion::diff(c[j], a[j]);
    ux.mul(&vy).sub(&uy.mul(&vx)).sign()
}

/// The weighted in-sphere (power) test of `e` against the orthosphere of `a, b, c, d`.
///
/// Each argument is a centre and a weight. The result is the sign of the lifted determinant
/// `-det[x_i - x_e, |x_i - x_e|^2 - w_i + w_e]` (rows `i = a, b, c, d`), computed exactly from the
/// raw coordinates and weights. For a positively oriented `abcd` ([`orient3d`] > 0) it is
/// positive when `e` is in conflict with the cell (the power distance of `e`'s centre to the
/// orthosphere is below `w_e`: `e` would destroy the cell), zero when `e` is orthogonal to the
/// orthosphere, negative otherwise. Its sign flips with the orientation of `abcd`.
pub fn power_test(
    a: (&[f64; 3], f64),
    b: (&[f64; 3], f64),
    c: (&[f64; 3], f64),
    d: (&[f64; 3], f64),
    e: (&[f64; 3], f64),
) -> i32 {
    let q = e.0;
    let wq = e.1;
    let (ax, ay, az) = (a.0[0] - q[0], a.0[1] - q[1], a.0[2] - q[2]);
    let (bx, by, bz) = (b.0[0] - q[0], b.0[1] - q[1], b.0[2] - q[2]);
    let (cx, cy, cz) = (c.0[0] - q[0], c.0[1] - q[1], c.0[2] - q[2]);
    let (dx, dy, dz) = (d.0[0] - q[0], d.0[1] - q[1], d.0[2] - q[2]);
    let (wa, wb, wc, wd) = (a.1 - wq, b.1 - wq, c.1 - wq, d.1 - wq);

    // 2x2 minors of the (x, y) columns.
    let ab = ax * by - bx * ay;
    let bc = bx * cy - cx * by;
    let cd = cx * dy - dx * cy;
    let da = dx * ay - ax * dy;
    let ac = ax * cy - cx * ay;
    let bd = bx * dy - dx * by;
    // det3 of three rows: abc = det[A; B; C].
    let abc = az * bc - bz * ac + cz * ab;
    let bcd = bz * cd - cz * bd + dz * bc;
    let cda = cz * da + dz * ac + az * cd;
    let dab = dz * ab + az * bd + bz * da;
    let alift = ax * ax + ay * ay + az * az - wa;
    let blift = bx * bx + by * by + bz * bz - wb;
    let clift = cx * cx + cy * cy + cz * cz - wc;
    let dlift = dx * dx + dy * dy + dz * dz - wd;
    // power = hA det[B;C;D] - hB det[A;C;D] + hC det[A;B;D] - hD det[A;B;C],
    // with det[A;C;D] = -cda... expressed with the cyclic minors: det[A;C;D] = cda,
    // det[A;B;D] = dab, det[B;C;D] = bcd.
    let det = (alift * bcd - blift * cda) + (clift * dab - dlift * abc);

    let (aax, aay, aaz) = (ax.abs(), ay.abs(), az.abs());
    let (abx, aby, abz) = (bx.abs(), by.abs(), bz.abs());
    let (acx, acy, acz) = (cx.abs(), cy.abs(), cz.abs());
    let (adx, ady, adz) = (dx.abs(), dy.abs(), dz.abs());
    let pab = aax * aby + abx * aay;
    let pbc = abx * acy + acx * aby;
    let pcd = acx * ady + adx * acy;
    let pda = adx * aay + aax * ady;
    let pac = aax * acy + acx * aay;
    let pbd = abx * ady + adx * aby;
    let pabc = aaz * pbc + abz * pac + acz * pab;
    let pbcd = abz * pcd + acz * pbd + adz * pbc;
    let pcda = acz * pda + adz * pac + aaz * pcd;
    let pdab = adz * pab + aaz * pbd + abz * pda;
    let palift = aax * aax + aay * aay + aaz * aaz + wa.abs();
    let pblift = abx * abx + aby * aby + abz * abz + wb.abs();
    let pclift = acx * acx + acy * acy + acz * acz + wc.abs();
    let pdlift = adx * adx + ady * ady + adz * adz + wd.abs();
    let perm = (palift * pbcd + pblift * pcda) + (pclift * pdab + pdlift * pabc);
    let bound = POWER_BOUND * perm;
    if (det > bound || -det > bound) && perm > TINY && perm.is_finite() {
        return sign_of(det);
    }
    if let Some(g) = dyadic_grain(&[a.0, b.0, c.0, d.0], q, &[a.1, b.1, c.1, d.1], wq) {
        let p2 = [palift, pblift, pclift, pdlift, pab, pbc, pcd, pda, pac, pbd]
            .iter()
            .fold(0.0f64, |m, &x| m.max(x));
        let p3 = pabc.max(pbcd).max(pcda).max(pdab);
        if p2 < exact_limit(2, g) && p3 < exact_limit(3, g) && perm < exact_limit(5, g) {
            return sign_of(det);
        }
        if let Some(s) = power_test_integer([a.0, b.0, c.0, d.0], q, [a.1, b.1, c.1, d.1], wq, g) {
            return s;
        }
    }
    power_test_exact(a, b, c, d, e)
}

/// Largest integer coordinate difference of the integer stage (exclusive).
const INT_COORD_LIMIT: f64 = (1u64 << 62) as f64;
/// Largest integer weight difference of the integer stage (exclusive).
const INT_WEIGHT_LIMIT: f64 = (1u128 << 124) as f64;

/// Third stage, for exact differences on a fine grain (lattices with non-dyadic spacing, where
/// rounded coordinates make near-ties the float stages cannot decide): the differences are
/// integer multiples of `2^g` (weights of `2^(2g)`, from [`dyadic_grain`]), so scaled by `2^-g`
/// they are integers `X`, `W`. If `|X| < 2^62` and `|W| < 2^124` the lifted determinant is
/// evaluated exactly with integers, in the same form as the float filter of [`power_test`]:
/// 2x2 minors < 2^125 (`i128`), 3x3 determinants < 2^189, lifted heights < 2^126 (`i128`), the
/// total < 2^317, inside the 320-bit ring of `wide::I320`. `None` when out of range.
#[inline(never)]
pub(crate) fn power_test_integer(
    pts: [&[f64; 3]; 4],
    q: &[f64; 3],
    ws: [f64; 4],
    wq: f64,
    g: i32,
) -> Option<i32> {
    if !(-500..=500).contains(&g) {
        return None;
    }
    let sx = 2f64.powi(-g);
    let sw = 2f64.powi(-2 * g);
    let mut x = [[0i64; 3]; 4];
    let mut h = [0i128; 4];
    for i in 0..4 {
        let mut lift = 0i128;
        for k in 0..3 {
            // Exact: the difference is exact (dyadic_grain) and the scale a power of two.
            let v = (pts[i][k] - q[k]) * sx;
            if v.is_nan() || v.abs() >= INT_COORD_LIMIT {
                return None;
            }
            debug_assert_eq!(v.fract(), 0.0);
            let xi = v as i64;
            x[i][k] = xi;
            lift += i128::from(xi) * i128::from(xi);
        }
        let w = (ws[i] - wq) * sw;
        if w.is_nan() || w.abs() >= INT_WEIGHT_LIMIT {
            return None;
        }
        debug_assert_eq!(w.fract(), 0.0);
        h[i] = lift - w as i128;
    }
    let [[ax, ay, az], [bx, by, bz], [cx, cy, cz], [dx, dy, dz]] = x;
    let m = |p: i64, q: i64, r: i64, s: i64| {
        i128::from(p) * i128::from(q) - i128::from(r) * i128::from(s)
    };
    let ab = m(ax, by, bx, ay);
    let bc = m(bx, cy, cx, by);
    let cd = m(cx, dy, dx, cy);
    let da = m(dx, ay, ax, dy);
    let ac = m(ax, cy, cx, ay);
    let bd = m(bx, dy, dx, by);
    let abc = mul_i64_i128(az, bc)
        .sub(mul_i64_i128(bz, ac))
        .add(mul_i64_i128(cz, ab));
    let bcd = mul_i64_i128(bz, cd)
        .sub(mul_i64_i128(cz, bd))
        .add(mul_i64_i128(dz, bc));
    let cda = mul_i64_i128(cz, da)
        .add(mul_i64_i128(dz, ac))
        .add(mul_i64_i128(az, cd));
    let dab = mul_i64_i128(dz, ab)
        .add(mul_i64_i128(az, bd))
        .add(mul_i64_i128(bz, da));
    let det = mul_i128_wide(h[0], bcd)
        .sub(mul_i128_wide(h[1], cda))
        .add(mul_i128_wide(h[2], dab))
        .sub(mul_i128_wide(h[3], abc));
    Some(det.sign())
}

fn lift_exact(x: &[Expansion; 3], w: f64, wq: f64) -> Expansion {
    x[0].mul(&x[0])
        .add(&x[1].mul(&x[1]))
        .add(&x[2].mul(&x[2]))
        .sub(&Expansion::diff(w, wq))
}

/// `p - q` if every coordinate difference is exact in `f64` (common on lattices).
#[inline]
fn exact_diff3(p: &[f64; 3], q: &[f64; 3]) -> Option<[f64; 3]> {
    let mut r = [0.0; 3];
    for k in 0..3 {
        let (x, y) = two_diff(p[k], q[k]);
        if y != 0.0 {
            return None;
        }
        r[k] = x;
    }
    Some(r)
}

/// Exact `det[u; v; w]` of single-`f64` entries into `h` (at most 24 components).
fn det3_single(u: &[f64; 3], v: &[f64; 3], w: &[f64; 3], h: &mut [f64; 24]) -> usize {
    let mut m = [[0.0; 4]; 3];
    let l1 = two_products_diff(v[1], w[2], v[2], w[1], &mut m[0]);
    let l2 = two_products_diff(v[2], w[0], v[0], w[2], &mut m[1]);
    let l3 = two_products_diff(v[0], w[1], v[1], w[0], &mut m[2]);
    let mut s1 = [0.0; 8];
    let mut s2 = [0.0; 8];
    let mut s3 = [0.0; 8];
    let k1 = scale_into(&m[0][..l1], u[0], &mut s1);
    let k2 = scale_into(&m[1][..l2], u[1], &mut s2);
    let k3 = scale_into(&m[2][..l3], u[2], &mut s3);
    let mut t = [0.0; 16];
    let kt = sum_into(&s1[..k1], &s2[..k2], &mut t);
    sum_into(&t[..kt], &s3[..k3], h)
}

/// Exact lifted height `|x|^2 - (w - wq)` of a single-`f64` difference vector (at most 8).
fn lift_single(x: &[f64; 3], w: f64, wq: f64, h: &mut [f64; 8]) -> usize {
    let (a1, a0) = two_product(x[0], x[0]);
    let (b1, b0) = two_product(x[1], x[1]);
    let (c1, c0) = two_product(x[2], x[2]);
    let (d1, d0) = two_diff(w, wq);
    let mut t = [0.0; 4];
    let lt = sum_into(&[a0, a1], &[b0, b1], &mut t);
    let mut u = [0.0; 6];
    let lu = sum_into(&t[..lt], &[c0, c1], &mut u);
    sum_into(&u[..lu], &[-d0, -d1], h)
}

/// [`dyadic_grain`] of five weighted points, the last one the query (for the tests).
#[cfg(test)]
pub(crate) fn dyadic_grain_for_tests(p: &[[f64; 3]], w: &[f64]) -> Option<i32> {
    let pts: Vec<&[f64; 3]> = p[..4].iter().collect();
    dyadic_grain(&pts, &p[4], &w[..4], w[4])
}

/// The expansion stage on exact differences (the reference for the integer stage's tests).
#[cfg(test)]
pub(crate) fn power_test_exact_single_for_tests(x: &[[f64; 3]; 4], w: [f64; 4], wq: f64) -> i32 {
    power_test_exact_single(x, w, wq)
}

/// The exact power test when all coordinate differences to the query are exact.
#[inline(never)]
fn power_test_exact_single(x: &[[f64; 3]; 4], w: [f64; 4], wq: f64) -> i32 {
    const N: usize = 2 * 8 * 24;
    let mut acc = [0.0; 4 * N];
    let mut acc_len = 1usize;
    let mut tmp = [0.0; 4 * N];
    // power = hA det[B;C;D] - hB det[A;C;D] + hC det[A;B;D] - hD det[A;B;C].
    let rows = [
        (0usize, [1usize, 2, 3]),
        (1, [0, 2, 3]),
        (2, [0, 1, 3]),
        (3, [0, 1, 2]),
    ];
    for (i, o) in rows {
        let mut h = [0.0; 8];
        let lh = lift_single(&x[i], w[i], wq, &mut h);
        let mut m = [0.0; 24];
        let lm = det3_single(&x[o[0]], &x[o[1]], &x[o[2]], &mut m);
        if i % 2 == 1 {
            for v in &mut h[..lh] {
                *v = -*v;
            }
        }
        let mut p = [0.0; N];
        let mut t1 = [0.0; 48];
        let mut t2 = [0.0; N];
        let lp = mul_into(&m[..lm], &h[..lh], &mut p, &mut t1, &mut t2);
        let l = sum_into(&acc[..acc_len], &p[..lp], &mut tmp);
        acc[..l].copy_from_slice(&tmp[..l]);
        acc_len = l;
    }
    sign_of_slice(&acc[..acc_len])
}

#[inline(never)]
fn power_test_exact(
    a: (&[f64; 3], f64),
    b: (&[f64; 3], f64),
    c: (&[f64; 3], f64),
    d: (&[f64; 3], f64),
    e: (&[f64; 3], f64),
) -> i32 {
    let q = e.0;
    let wq = e.1;
    if let (Some(xa), Some(xb), Some(xc), Some(xd)) = (
        exact_diff3(a.0, q),
        exact_diff3(b.0, q),
        exact_diff3(c.0, q),
        exact_diff3(d.0, q),
    ) {
        return power_test_exact_single(&[xa, xb, xc, xd], [a.1, b.1, c.1, d.1], wq);
    }
    let xa = diff3(a.0, q);
    let xb = diff3(b.0, q);
    let xc = diff3(c.0, q);
    let xd = diff3(d.0, q);
    let ha = lift_exact(&xa, a.1, wq);
    let hb = lift_exact(&xb, b.1, wq);
    let hc = lift_exact(&xc, c.1, wq);
    let hd = lift_exact(&xd, d.1, wq);
    let bcd = det3_exact(&xb, &xc, &xd);
    let acd = det3_exact(&xa, &xc, &xd);
    let abd = det3_exact(&xa, &xb, &xd);
    let abc = det3_exact(&xa, &xb, &xc);
    ha.mul(&bcd)
        .sub(&hb.mul(&acd))
        .add(&hc.mul(&abd))
        .sub(&hd.mul(&abc))
        .sign()
}

/// Coplanar power test: `a, b, c, e` lie in one plane and `abc` is not degenerate. Positive when
/// `e` is in conflict with the power circle of `a, b, c` in that plane (power distance of `e`'s
/// centre to the circle below `w_e`), zero when orthogonal, negative otherwise. Independent of
/// the order of `a, b, c`. Computed in the coordinate plane `(i, j)` where the projected
/// triangle is not degenerate, with the full 3D lifted heights: the projection changes the
/// determinant only by the factor `n_k` (the normal's component), whose sign is applied.
pub(crate) fn power_test_2d(
    a: (&[f64; 3], f64),
    b: (&[f64; 3], f64),
    c: (&[f64; 3], f64),
    e: (&[f64; 3], f64),
) -> i32 {
    let (i, j, nk) = projection_plane(a.0, b.0, c.0);
    let q = e.0;
    let wq = e.1;
    let (ax, ay) = (a.0[i] - q[i], a.0[j] - q[j]);
    let (bx, by) = (b.0[i] - q[i], b.0[j] - q[j]);
    let (cx, cy) = (c.0[i] - q[i], c.0[j] - q[j]);
    let sq = |p: &[f64; 3]| {
        let (x, y, z) = (p[0] - q[0], p[1] - q[1], p[2] - q[2]);
        (
            x * x + y * y + z * z,
            x.abs() * x.abs() + y.abs() * y.abs() + z.abs() * z.abs(),
        )
    };
    let (sa, psa) = sq(a.0);
    let (sb, psb) = sq(b.0);
    let (sc, psc) = sq(c.0);
    let (wa, wb, wc) = (a.1 - wq, b.1 - wq, c.1 - wq);
    let (ha, hb, hc) = (sa - wa, sb - wb, sc - wc);
    let bc = bx * cy - by * cx;
    let ca = cx * ay - cy * ax;
    let ab = ax * by - ay * bx;
    let det = ha * bc + hb * ca + hc * ab;
    let pbc = (bx * cy).abs() + (by * cx).abs();
    let pca = (cx * ay).abs() + (cy * ax).abs();
    let pab = (ax * by).abs() + (ay * bx).abs();
    let perm = (psa + wa.abs()) * pbc + (psb + wb.abs()) * pca + (psc + wc.abs()) * pab;
    let bound = POWER2D_BOUND * perm;
    let s = if (det > bound || -det > bound) && perm > TINY && perm.is_finite() {
        sign_of(det)
    } else {
        let xa = diff3(a.0, q);
        let xb = diff3(b.0, q);
        let xc = diff3(c.0, q);
        let ha = lift_exact(&xa, a.1, wq);
        let hb = lift_exact(&xb, b.1, wq);
        let hc = lift_exact(&xc, c.1, wq);
        let bc = xb[i].mul(&xc[j]).sub(&xb[j].mul(&xc[i]));
        let ca = xc[i].mul(&xa[j]).sub(&xc[j].mul(&xa[i]));
        let ab = xa[i].mul(&xb[j]).sub(&xa[j].mul(&xb[i]));
        ha.mul(&bc).add(&hb.mul(&ca)).add(&hc.mul(&ab)).sign()
    };
    s * nk
}

/// A coordinate plane `(i, j)` (cyclic, dropping axis `k`) where the projection of the triangle
/// `abc` is not degenerate, and the sign of the normal's `k` component `orient2d_ij(a, b, c)`.
pub(crate) fn projection_plane(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3]) -> (usize, usize, i32) {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [
        (u[1] * v[2] - u[2] * v[1]).abs(),
        (u[2] * v[0] - u[0] * v[2]).abs(),
        (u[0] * v[1] - u[1] * v[0]).abs(),
    ];
    let mut order = [0usize, 1, 2];
    order.sort_by(|&x, &y| n[y].total_cmp(&n[x]));
    for k in order {
        let (i, j) = ((k + 1) % 3, (k + 2) % 3);
        let s = orient2d(a, b, c, i, j);
        if s != 0 {
            return (i, j, s);
        }
    }
    // Degenerate (collinear) triangle: callers never pass one.
    (1, 2, 0)
}

/// Weighted point as the predicates see it: centre, weight and the symbolic-perturbation rank
/// (the input index: a higher index has an infinitesimally larger weight).
#[derive(Clone, Copy)]
pub(crate) struct Site<'a> {
    pub p: &'a [f64; 3],
    pub w: f64,
    pub rank: u32,
}

impl<'a> Site<'a> {
    #[inline(always)]
    fn pw(&self) -> (&'a [f64; 3], f64) {
        (self.p, self.w)
    }
}

/// [`power_test`] with symbolic perturbation: the weight of the point of input index `i` is
/// taken as `w_i + eps_i`, `eps_i` infinitely larger for a larger index. The determinant is
/// linear in the weights, so on an exact tie the sign is that of the derivative with respect to
/// the weight of the highest-ranked point whose derivative is nonzero; for the query the
/// derivative is `orient3d(a, b, c, d)`, never zero for a cell, so the result is never zero.
pub(crate) fn power_test_perturbed(s: [Site; 5]) -> i32 {
    let [a, b, c, d, e] = s;
    let r = power_test(a.pw(), b.pw(), c.pw(), d.pw(), e.pw());
    if r != 0 {
        return r;
    }
    let mut idx = [0usize, 1, 2, 3, 4];
    idx.sort_unstable_by(|&x, &y| s[y].rank.cmp(&s[x].rank));
    for k in idx {
        // d(power)/d(w_k) = (-1)^k orient3d(of the other four, in order), k = 0..4 for a..e,
        // with the sign convention of `power_test` (= -det of the 5x5 lifted matrix).
        let o = match k {
            0 => orient3d(b.p, c.p, d.p, e.p),
            1 => -orient3d(a.p, c.p, d.p, e.p),
            2 => orient3d(a.p, b.p, d.p, e.p),
            3 => -orient3d(a.p, b.p, c.p, e.p),
            _ => orient3d(a.p, b.p, c.p, d.p),
        };
        if o != 0 {
            return o;
        }
    }
    0
}

/// [`power_test_2d`] with the same symbolic perturbation as [`power_test_perturbed`]; never zero
/// for a non-degenerate triangle `abc`.
pub(crate) fn power_test_2d_perturbed(s: [Site; 4]) -> i32 {
    let [a, b, c, e] = s;
    let r = power_test_2d(a.pw(), b.pw(), c.pw(), e.pw());
    if r != 0 {
        return r;
    }
    let (i, j, nk) = projection_plane(a.p, b.p, c.p);
    let mut idx = [0usize, 1, 2, 3];
    idx.sort_unstable_by(|&x, &y| s[y].rank.cmp(&s[x].rank));
    for k in idx {
        // d(conflict)/d(w_a) = -orient2d(e, b, c) / n_k (cyclically for b, c); d/d(w_e) = 1.
        let o = match k {
            0 => -orient2d(e.p, b.p, c.p, i, j) * nk,
            1 => -orient2d(e.p, c.p, a.p, i, j) * nk,
            2 => -orient2d(e.p, a.p, b.p, i, j) * nk,
            _ => 1,
        };
        if o != 0 {
            return o;
        }
    }
    0
}
