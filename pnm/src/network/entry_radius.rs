//! Entry capillary radius r_ce of a throat (thesis 3.2 and Appendix A1, model.md sec. 4), for a
//! contact angle of zero. Pure functions of the facet geometry; no I/O.
//!
//! Interior facets (three real spheres): the MS-P (Mayer & Stowe-Princen) balance
//! dF(r) = L_lg + L_sg - A_g / r = 0, solved by a bracketing solve (bisection with Illinois
//! false-position steps) between the lower bound (largest
//! half-gap between sphere surfaces) and the upper bound (circle inscribed between the three
//! sphere circles). Facets with wall vertices: the inscribed circle between the real spheres'
//! circles and the straight wall line(s).

use std::f64::consts::PI;

/// Which way the MS-P solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum EntryRadiusSource {
    /// dF changed sign in the bracket; r_ce is its root.
    Root,
    /// dF >= 0 already at the lower bound: r_ce = lower bound.
    LowerBound,
    /// dF < 0 still at the upper bound: r_ce = upper bound.
    UpperBound,
    /// The inscribed circle of a facet with wall vertices.
    Inscribed,
}

/// A throat seen in its own plane: three sphere circles given by radii and the centre distances.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriangleThroat {
    /// Radii R_0, R_1, R_2.
    pub radii: [f64; 3],
    /// Centre distances: `edges[k]` is the side opposite vertex k (between k+1 and k+2).
    pub edges: [f64; 3],
}

/// Interior angles of a triangle with sides `edges` (edge k opposite vertex k).
fn triangle_angles(e: [f64; 3]) -> [f64; 3] {
    let mut t = [0.0; 3];
    for (k, tk) in t.iter_mut().enumerate() {
        let (a, b, c) = (e[(k + 1) % 3], e[(k + 2) % 3], e[k]);
        *tk = ((a * a + b * b - c * c) / (2.0 * a * b))
            .clamp(-1.0, 1.0)
            .acos();
    }
    t
}

/// Angle opposite side `c` in a triangle of sides a, b, c (clamped for rounding).
fn angle_opposite(a: f64, b: f64, c: f64) -> f64 {
    ((a * a + b * b - c * c) / (2.0 * a * b))
        .clamp(-1.0, 1.0)
        .acos()
}

impl TriangleThroat {
    /// Builds from three centres (any dimension embedding: only distances matter).
    pub fn from_centres(centres: [[f64; 3]; 3], radii: [f64; 3]) -> Self {
        let d = |i: usize, j: usize| {
            let (a, b) = (centres[i], centres[j]);
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        Self {
            radii,
            edges: [d(1, 2), d(2, 0), d(0, 1)],
        }
    }

    /// Lower bound of r_ce: the largest half-gap between two sphere surfaces (0 if all touch
    /// or overlap).
    pub fn lower_bound(&self) -> f64 {
        let mut lo: f64 = 0.0;
        for k in 0..3 {
            let (i, j) = ((k + 1) % 3, (k + 2) % 3);
            lo = lo.max(0.5 * (self.edges[k] - self.radii[i] - self.radii[j]));
        }
        lo
    }

    /// Upper bound of r_ce: radius of the circle tangent to all three circles from outside and
    /// lying between them (the inner Apollonius circle). `None` for a degenerate (collinear)
    /// triangle or when no such circle exists.
    pub fn upper_bound(&self) -> Option<f64> {
        let [e0, e1, e2] = self.edges;
        self.upper_bound_with_angle(angle_opposite(e1, e2, e0))
    }

    /// [`TriangleThroat::upper_bound`] with the triangle's angle `t0` at vertex 0 known.
    fn upper_bound_with_angle(&self, t0: f64) -> Option<f64> {
        // Place the centres in a plane: c0 = (0,0), c1 = (e2, 0), c2 from the angle at c0.
        let [_, e1, e2] = self.edges;
        let (sin_t0, cos_t0) = t0.sin_cos();
        let c = [[0.0, 0.0], [e2, 0.0], [e1 * cos_t0, e1 * sin_t0]];
        if c[2][1] <= 0.0 {
            return None;
        }
        let r = self.radii;
        // |x - c_i|^2 = (r_i + rho)^2. Subtracting the equation of 0 from those of 1 and 2 gives
        // a linear system M x = b + rho g.
        let m = [
            [2.0 * (c[1][0] - c[0][0]), 2.0 * (c[1][1] - c[0][1])],
            [2.0 * (c[2][0] - c[0][0]), 2.0 * (c[2][1] - c[0][1])],
        ];
        let sq = |p: [f64; 2]| p[0] * p[0] + p[1] * p[1];
        let b = [
            sq(c[1]) - sq(c[0]) - r[1] * r[1] + r[0] * r[0],
            sq(c[2]) - sq(c[0]) - r[2] * r[2] + r[0] * r[0],
        ];
        let g = [-2.0 * (r[1] - r[0]), -2.0 * (r[2] - r[0])];
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        let solve = |v: [f64; 2]| {
            [
                (v[0] * m[1][1] - m[0][1] * v[1]) / det,
                (m[0][0] * v[1] - m[1][0] * v[0]) / det,
            ]
        };
        let x0 = solve(b);
        let x1 = solve(g);
        // |x0 + rho x1 - c0|^2 = (r0 + rho)^2
        let d0 = [x0[0] - c[0][0], x0[1] - c[0][1]];
        let qa = sq(x1) - 1.0;
        let qb = 2.0 * (d0[0] * x1[0] + d0[1] * x1[1]) - 2.0 * r[0];
        let qc = sq(d0) - r[0] * r[0];
        let roots = solve_quadratic(qa, qb, qc);
        roots.into_iter().filter(|&x| x > 0.0).reduce(f64::min)
    }

    /// The MS-P function dF(r) (Appendix A1 with contact angle 0; requires r >= lower bound so
    /// that every pair can be bridged by a meniscus of radius r).
    pub fn d_f(&self, r: f64) -> f64 {
        Msp::new(self).d_f(r)
    }

    /// Entry radius by MS-P: the root of dF in [lower, upper], found by Brent's bracketing solve
    /// of r dF(r) (bisection safeguarding secant and inverse quadratic steps, the sign change
    /// always inside the bracket) down to `tol` times the upper bound; without a sign change the
    /// bound dF points to (model.md sec. 4).
    pub fn entry_radius(&self, tol: f64) -> (f64, EntryRadiusSource) {
        let [e0, e1, e2] = self.edges;
        self.solve(&Msp::new(self), angle_opposite(e1, e2, e0), tol)
    }

    /// [`TriangleThroat::entry_radius`] with the triangle's interior angles (`angles[k]` at
    /// vertex k) and area already known, as the network's facet geometry has them: saves the
    /// law-of-cosines angles (equal up to rounding).
    pub fn entry_radius_with_angles(
        &self,
        angles: [f64; 3],
        area: f64,
        tol: f64,
    ) -> (f64, EntryRadiusSource) {
        self.solve(&Msp::with_angles(self, angles, area), angles[0], tol)
    }

    /// [`TriangleThroat::entry_radius_with_angles`] without the cheap screen of the lower
    /// bound when `previous` (how this facet's solve ended before the spheres moved, in the
    /// network update) was a root: the screen only ever decides as the exact test does
    /// (tested), so the result is bit for bit the same; it only saves the screen where it would
    /// most likely be undecided or negative (a facet that had a root).
    pub fn entry_radius_after(
        &self,
        angles: [f64; 3],
        area: f64,
        tol: f64,
        previous: EntryRadiusSource,
    ) -> (f64, EntryRadiusSource) {
        let screen = previous != EntryRadiusSource::Root;
        self.solve_with(
            &Msp::with_angles(self, angles, area),
            angles[0],
            tol,
            screen,
        )
    }

    /// The MS-P solve of [`TriangleThroat::entry_radius`]; `t0` is the angle at vertex 0.
    fn solve(&self, msp: &Msp, t0: f64, tol: f64) -> (f64, EntryRadiusSource) {
        self.solve_with(msp, t0, tol, true)
    }

    /// [`TriangleThroat::solve`], the screen of the lower bound tried first when `screen`.
    fn solve_with(&self, msp: &Msp, t0: f64, tol: f64, screen: bool) -> (f64, EntryRadiusSource) {
        let mean_r = (self.radii[0] + self.radii[1] + self.radii[2]) / 3.0;
        // dF diverges at r -> 0 for touching spheres: start just above zero, relative to size.
        let lo0 = self.lower_bound().max(1e-9 * mean_r);
        // Solve g(r) = r dF(r) (same sign for r > 0): dF ~ -A_g / r blows up near touching
        // spheres, while g stays smooth, so the interpolation steps work there too. The lower
        // bound is tested first: most facets end there and skip the upper bound.
        // Most facets end here: a cheap screen decides the sign of dF(lo) without the exact
        // arccosines when its error bound allows (the same decision as the exact test, tested).
        if screen && msp.d_f_sign_screen(lo0) == Some(true) {
            return (lo0, EntryRadiusSource::LowerBound);
        }
        let f_lo = lo0 * msp.d_f(lo0);
        if f_lo >= 0.0 {
            return (lo0, EntryRadiusSource::LowerBound);
        }
        let Some(hi0) = self.upper_bound_with_angle(t0) else {
            return (lo0, EntryRadiusSource::LowerBound);
        };
        if hi0 <= lo0 {
            return (lo0, EntryRadiusSource::LowerBound);
        }
        let f_hi = hi0 * msp.d_f(hi0);
        if f_hi < 0.0 {
            return (hi0, EntryRadiusSource::UpperBound);
        }
        let root = brent(|r| r * msp.d_f(r), lo0, hi0, f_lo, f_hi, tol * hi0);
        (root, EntryRadiusSource::Root)
    }
}

/// Brent's method: a root of `f` in [a, b] with f(a) < 0 <= f(b), to absolute tolerance `tol`.
/// Every step stays inside the current bracket, which shrinks to `tol` (at most ~100 steps).
fn brent(f: impl Fn(f64) -> f64, a: f64, b: f64, fa: f64, fb: f64, tol: f64) -> f64 {
    let (mut a, mut b, mut fa, mut fb) = (a, b, fa, fb);
    let (mut c, mut fc) = (b, fb);
    let mut d = b - a;
    let mut e = d;
    for _ in 0..200 {
        if (fb > 0.0 && fc > 0.0) || (fb < 0.0 && fc < 0.0) {
            c = a;
            fc = fa;
            d = b - a;
            e = d;
        }
        if fc.abs() < fb.abs() {
            a = b;
            b = c;
            c = a;
            fa = fb;
            fb = fc;
            fc = fa;
        }
        let tol1 = 2.0 * f64::EPSILON * b.abs() + 0.5 * tol;
        let xm = 0.5 * (c - b);
        if xm.abs() <= tol1 || fb == 0.0 {
            return b;
        }
        if e.abs() >= tol1 && fa.abs() > fb.abs() {
            // Secant (two points) or inverse quadratic interpolation (three points).
            let s = fb / fa;
            let (mut p, mut q);
            if a == c {
                p = 2.0 * xm * s;
                q = 1.0 - s;
            } else {
                let qq = fa / fc;
                let r = fb / fc;
                p = s * (2.0 * xm * qq * (qq - r) - (b - a) * (r - 1.0));
                q = (qq - 1.0) * (r - 1.0) * (s - 1.0);
            }
            if p > 0.0 {
                q = -q;
            }
            p = p.abs();
            let min1 = 3.0 * xm * q - (tol1 * q).abs();
            let min2 = (e * q).abs();
            if 2.0 * p < min1.min(min2) {
                e = d;
                d = p / q;
            } else {
                d = xm;
                e = d;
            }
        } else {
            d = xm;
            e = d;
        }
        a = b;
        fa = fb;
        b += if d.abs() > tol1 { d } else { tol1.copysign(xm) };
        fb = f(b);
    }
    b
}

/// The r-independent parts of dF, computed once per throat.
struct Msp {
    radii: [f64; 3],
    edges: [f64; 3],
    /// Triangle area minus the three solid sectors.
    open_area: f64,
    /// Sum of R_k theta_k.
    arc_sum: f64,
}

impl Msp {
    fn new(t: &TriangleThroat) -> Self {
        let theta = triangle_angles(t.edges);
        let triangle = 0.5 * t.edges[1] * t.edges[2] * theta[0].sin();
        Self::with_angles(t, theta, triangle)
    }

    /// From the triangle's interior angles and area.
    fn with_angles(t: &TriangleThroat, theta: [f64; 3], triangle: f64) -> Self {
        let open_area = triangle
            - (0..3)
                .map(|k| 0.5 * theta[k] * t.radii[k] * t.radii[k])
                .sum::<f64>();
        Self {
            radii: t.radii,
            edges: t.edges,
            open_area,
            arc_sum: (0..3).map(|k| t.radii[k] * theta[k]).sum(),
        }
    }

    /// dF(r) = L_lg + L_sg - A_g / r.
    fn d_f(&self, r: f64) -> f64 {
        let radii = self.radii;
        let mut gas_area = self.open_area;
        let mut l_lg = 0.0;
        let mut l_sg = self.arc_sum;
        for (k, &e) in self.edges.iter().enumerate() {
            let (i, j) = ((k + 1) % 3, (k + 2) % 3);
            let (a, b) = (radii[i] + r, radii[j] + r);
            // Triangle (c_i, c_j, meniscus centre O) with sides a, b, e.
            let cos_i = ((a * a + e * e - b * b) / (2.0 * a * e)).clamp(-1.0, 1.0);
            let beta_i = cos_i.acos();
            let beta_j = angle_opposite(b, e, a);
            let alpha = PI - beta_i - beta_j;
            // sin(acos(c)) = sqrt(1 - c^2): saves a sine per pair and evaluation.
            let corner_triangle = 0.5 * a * e * (1.0 - cos_i * cos_i).max(0.0).sqrt();
            let corner = corner_triangle
                - 0.5 * beta_i * radii[i] * radii[i]
                - 0.5 * beta_j * radii[j] * radii[j]
                - 0.5 * alpha * r * r;
            gas_area -= corner;
            l_lg += r * alpha;
            l_sg -= radii[i] * beta_i + radii[j] * beta_j;
        }
        l_lg + l_sg - gas_area / r
    }
}

/// Arccosine to within [`ACOS_APPROX_ERROR`] (Abramowitz & Stegun 4.4.46: sqrt(1 - x) times a
/// degree-7 polynomial, absolute error <= 2e-8 on [0, 1]; acos(-x) = pi - acos(x)). About four
/// times cheaper than `f64::acos`; used only where its error is bounded explicitly.
fn acos_approx(x: f64) -> f64 {
    const A: [f64; 8] = [
        1.570_796_305_0,
        -0.214_598_801_6,
        0.088_978_987_4,
        -0.050_174_304_6,
        0.030_891_881_0,
        -0.017_088_125_6,
        0.006_670_090_1,
        -0.001_262_491_1,
    ];
    let ax = x.abs().min(1.0);
    let poly = A.iter().rev().fold(0.0, |acc, &c| acc * ax + c);
    let p = (1.0 - ax).sqrt() * poly;
    if x >= 0.0 {
        p
    } else {
        PI - p
    }
}

/// Error bound used for [`acos_approx`] (the published 2e-8 with a margin; a test checks it).
const ACOS_APPROX_ERROR: f64 = 5e-8;

/// Relative bound on the rounding of the exact dF evaluation, against the sum of the magnitudes
/// of its terms (far above the real ~1e-15: the screen only has to be safe).
const D_F_ROUNDING: f64 = 1e-12;

impl Msp {
    /// Whether dF(r) >= 0, decided with [`acos_approx`] when the result is farther from zero
    /// than the bound on its error: every angle beta enters dF linearly with a weight of at most
    /// r + R + (R^2 + r^2) / (2 r) (through r alpha, R beta and the corner area / r), plus the
    /// rounding of both evaluations. `None` when undecided (the caller evaluates exactly).
    fn d_f_sign_screen(&self, r: f64) -> Option<bool> {
        let radii = self.radii;
        let inv_r = 1.0 / r;
        let mut gas_area = self.open_area;
        // Sum of the magnitudes of the terms (for the rounding allowance), times r.
        let mut magnitude_r = self.open_area.abs() + self.arc_sum.abs() * r;
        let mut l_lg = 0.0;
        let mut l_sg = self.arc_sum;
        for (k, &e) in self.edges.iter().enumerate() {
            let (i, j) = ((k + 1) % 3, (k + 2) % 3);
            let (a, b) = (radii[i] + r, radii[j] + r);
            let cos_i = ((a * a + e * e - b * b) / (2.0 * a * e)).clamp(-1.0, 1.0);
            let cos_j = ((b * b + e * e - a * a) / (2.0 * b * e)).clamp(-1.0, 1.0);
            let (beta_i, beta_j) = (acos_approx(cos_i), acos_approx(cos_j));
            let alpha = PI - beta_i - beta_j;
            let corner_triangle = 0.5 * a * e * (1.0 - cos_i * cos_i).max(0.0).sqrt();
            let (si, sj, so) = (
                0.5 * beta_i * radii[i] * radii[i],
                0.5 * beta_j * radii[j] * radii[j],
                0.5 * alpha * r * r,
            );
            gas_area -= corner_triangle - si - sj - so;
            let (lg, sgi, sgj) = (r * alpha, radii[i] * beta_i, radii[j] * beta_j);
            l_lg += lg;
            l_sg -= sgi + sgj;
            magnitude_r += (lg.abs() + sgi.abs() + sgj.abs()) * r
                + corner_triangle.abs()
                + si.abs()
                + sj.abs()
                + so.abs();
        }
        // Six angles, each with weight r + R + (R^2 + r^2) / (2 r); every R in two pairs.
        let (sum_r, sum_r2) = (
            radii[0] + radii[1] + radii[2],
            radii[0] * radii[0] + radii[1] * radii[1] + radii[2] * radii[2],
        );
        let weight = 6.0 * r + 2.0 * sum_r + (sum_r2 + 3.0 * r * r) * inv_r;
        let magnitude = magnitude_r * inv_r;
        let value = l_lg + l_sg - gas_area / r;
        let bound = ACOS_APPROX_ERROR * weight + D_F_ROUNDING * magnitude;
        if value > bound {
            Some(true)
        } else if value < -bound {
            Some(false)
        } else {
            None
        }
    }
}

/// Real roots of a x^2 + b x + c = 0 (numerically stable form; linear when a ~ 0), as up to two
/// values (NaN marks a missing root).
fn solve_quadratic(a: f64, b: f64, c: f64) -> [f64; 2] {
    const NONE: [f64; 2] = [f64::NAN, f64::NAN];
    let scale = a.abs().max(b.abs()).max(c.abs());
    if scale == 0.0 {
        return NONE;
    }
    if a.abs() <= 1e-14 * scale {
        return if b != 0.0 { [-c / b, f64::NAN] } else { NONE };
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return NONE;
    }
    let q = -0.5 * (b + b.signum() * disc.sqrt());
    if q == 0.0 {
        return [0.0, f64::NAN];
    }
    [q / a, c / q]
}

/// Inscribed radius of a one-wall facet: circle tangent to the wall line and to both sphere
/// circles. `heights` are the centres' distances from the wall, `width` the distance between the
/// centres along the wall.
pub fn inscribed_radius_one_wall(radii: [f64; 2], heights: [f64; 2], width: f64) -> f64 {
    // Circle centre at (x, rho), sphere i at (x_i, h_i): (x - x_i)^2 = R_i^2 - h_i^2 + 2 rho (R_i + h_i).
    let (r0, r1) = (radii[0], radii[1]);
    let (h0, h1) = (heights[0], heights[1]);
    let (k0, k1) = (2.0 * (r0 + h0), 2.0 * (r1 + h1));
    // rho = ((x - 0)^2 - R0^2 + h0^2)/k0 = ((x - w)^2 - R1^2 + h1^2)/k1, x in [0, w].
    let (c0, c1) = (h0 * h0 - r0 * r0, h1 * h1 - r1 * r1);
    // k1 (x^2 + c0) = k0 ((x - w)^2 + c1)
    let a = k1 - k0;
    let b = 2.0 * k0 * width;
    let c = k1 * c0 - k0 * (width * width + c1);
    let rho_at = |x: f64| (x * x + c0) / k0;
    // Yade's Apollonius circle with the wall's huge circle: the smallest tangent circle, wherever
    // its centre lies along the wall (with one sphere raised it sits beyond that sphere's foot).
    let best = solve_quadratic(a, b, c)
        .into_iter()
        .map(rho_at)
        .filter(|&rho| rho > 0.0 && rho.is_finite())
        .reduce(f64::min);
    best.unwrap_or_else(|| {
        // No tangent circle (should not happen for spheres inside the box): the largest half-gap.
        let gap = (width * width + (h1 - h0) * (h1 - h0)).sqrt() - r0 - r1;
        (0.5 * gap)
            .max(0.5 * (h0 - r0))
            .max(0.5 * (h1 - r1))
            .max(1e-9 * (r0 + r1))
    })
}

/// Inscribed radius of a two-wall facet: circle in the rectangle corner tangent to both walls and
/// the sphere circle; `d` are the centre's distances from the two walls.
pub fn inscribed_radius_two_walls(radius: f64, d: [f64; 2]) -> f64 {
    // (d0 - rho)^2 + (d1 - rho)^2 = (R + rho)^2, smaller root.
    let s = d[0] + d[1] + radius;
    let c = d[0] * d[0] + d[1] * d[1] - radius * radius;
    let disc = (s * s - c).max(0.0);
    // Stable form of s - sqrt(s^2 - c).
    c / (s + disc.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn equal(r: f64, e: f64) -> TriangleThroat {
        TriangleThroat {
            radii: [r; 3],
            edges: [e; 3],
        }
    }

    #[test]
    fn three_touching_equal_spheres() {
        let (r, src) = equal(1.0, 2.0).entry_radius(1e-12);
        assert_eq!(src, EntryRadiusSource::Root);
        assert!((r - 0.08834).abs() < 5e-6, "{r}");
    }

    #[test]
    fn equal_spheres_with_gaps() {
        let (r, src) = equal(1.0, 2.2).entry_radius(1e-12);
        assert_eq!(src, EntryRadiusSource::Root);
        assert!((r - 0.15609).abs() < 5e-6, "{r}");
    }

    #[test]
    fn touching_unequal_spheres() {
        let t = TriangleThroat {
            radii: [1.0, 1.0, 0.5],
            edges: [1.5, 1.5, 2.0],
        };
        let (r, _) = t.entry_radius(1e-12);
        assert!((r - 0.067509).abs() < 5e-7, "{r}");
    }

    #[test]
    fn upper_bound_is_the_inscribed_circle() {
        let up = equal(1.0, 2.0).upper_bound().unwrap();
        assert!((up - (2.0 / 3f64.sqrt() - 1.0)).abs() < 1e-14);
    }

    #[test]
    fn bisection_agrees_with_dense_scan() {
        for t in [
            equal(1.0, 2.0),
            equal(1.0, 2.3),
            TriangleThroat {
                radii: [1.0, 0.7, 0.4],
                edges: [1.3, 1.5, 1.9],
            },
        ] {
            let (r, src) = t.entry_radius(1e-13);
            assert_eq!(src, EntryRadiusSource::Root);
            let lo = t.lower_bound().max(1e-9);
            let hi = t.upper_bound().unwrap();
            // First sign change of dF on a fine grid.
            let n = 200_000;
            let mut prev = t.d_f(lo);
            let mut found = None;
            for i in 1..=n {
                let x = lo + (hi - lo) * i as f64 / n as f64;
                let f = t.d_f(x);
                if prev < 0.0 && f >= 0.0 {
                    found = Some(x);
                    break;
                }
                prev = f;
            }
            let x = found.unwrap();
            assert!((x - r).abs() <= (hi - lo) / n as f64 * 1.01, "{x} {r}");
        }
    }

    #[test]
    fn approximate_arccosine_is_within_its_bound() {
        let n = 2_000_000;
        let mut worst: f64 = 0.0;
        for i in 0..=n {
            let x = -1.0 + 2.0 * i as f64 / n as f64;
            worst = worst.max((acos_approx(x) - x.acos()).abs());
        }
        for x in [-1.0, -1.0 + 1e-12, 0.0, 1.0 - 1e-12, 1.0] {
            worst = worst.max((acos_approx(x) - f64::acos(x)).abs());
        }
        // Published bound 2e-8 (the screen uses ACOS_APPROX_ERROR = 5e-8).
        assert!(worst <= 2.5e-8, "{worst}");
    }

    /// The screen of the lower-bound test against the exact evaluation, on random throats and on
    /// throats tuned to dF(lower bound) ~ 0 (where the screen must give up, not guess).
    #[test]
    fn lower_bound_screen_agrees_with_the_exact_sign() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(41);
        let (mut decided, mut undecided) = (0, 0);
        let check = |t: &TriangleThroat| -> Option<bool> {
            let mean_r = t.radii.iter().sum::<f64>() / 3.0;
            let lo = t.lower_bound().max(1e-9 * mean_r);
            let msp = Msp::new(t);
            let exact = lo * msp.d_f(lo) >= 0.0;
            let screen = msp.d_f_sign_screen(lo);
            if let Some(s) = screen {
                assert_eq!(s, exact, "{t:?}");
            }
            screen
        };
        for _ in 0..200_000 {
            let radii = [0, 1, 2].map(|_| rng.random_range(0.3..1.0));
            let gaps = [0, 1, 2].map(|_| rng.random_range(-0.2..0.8));
            let Some(t) = throat_with_gaps(radii, gaps) else {
                continue;
            };
            match check(&t) {
                Some(_) => decided += 1,
                None => undecided += 1,
            }
        }
        // Near the threshold: bisect one gap until dF(lower bound) changes sign.
        let mut near = 0;
        for _ in 0..300 {
            let radii = [0, 1, 2].map(|_| rng.random_range(0.5..1.0));
            let g = [rng.random_range(0.0..0.3), rng.random_range(0.0..0.3)];
            let make = |x: f64| TriangleThroat {
                radii,
                edges: [
                    radii[1] + radii[2] + x,
                    radii[2] + radii[0] + g[0],
                    radii[0] + radii[1] + g[1],
                ],
            };
            let sign = |x: f64| {
                let t = make(x);
                let lo = t.lower_bound().max(1e-9);
                t.d_f(lo) >= 0.0
            };
            let (mut a, mut b) = (0.0, 1.5);
            if sign(a) == sign(b) {
                continue;
            }
            for _ in 0..60 {
                let m = 0.5 * (a + b);
                if sign(m) == sign(a) {
                    a = m;
                } else {
                    b = m;
                }
            }
            for x in [a, b] {
                near += 1;
                if check(&make(x)).is_none() {
                    undecided += 1;
                }
            }
        }
        assert!(
            decided > 100_000,
            "{decided} decided, {undecided} undecided"
        );
        assert!(near > 100, "{near} near-threshold throats");
    }

    #[test]
    fn wall_inscribed_radii() {
        // Two spheres R touching the wall and each other: circle in the cusp, rho = R/4
        // (Descartes: two equal circles of R on a line, touching: rho = R/4).
        let r = inscribed_radius_one_wall([1.0, 1.0], [1.0, 1.0], 2.0);
        assert!((r - 0.25).abs() < 1e-14, "{r}");
        // Sphere R touching both walls of a corner: rho = R (3 - 2 sqrt 2).
        // One sphere on the wall, its touching neighbour raised at 45 degrees: the circle sits in
        // the cusp beyond the raised sphere's foot; check tangency directly.
        let s2 = 2f64.sqrt();
        let rho = inscribed_radius_one_wall([1.0, 1.0], [1.0, 1.0 + s2], s2);
        assert!(rho > 0.0);
        let k0 = 2.0 * 2.0;
        let x = (k0 * rho).sqrt(); // (x - 0)^2 = 0 + 2 rho (1 + 1)
        let d_b = ((x - s2).powi(2) + (1.0 + s2 - rho).powi(2)).sqrt();
        assert!((d_b - (1.0 + rho)).abs() < 1e-12, "{d_b} {rho}");
        let r = inscribed_radius_two_walls(1.0, [1.0, 1.0]);
        assert!((r - (3.0 - 2.0 * 2f64.sqrt())).abs() < 1e-14, "{r}");
    }

    /// The throat of three spheres of `radii` whose centres are apart by the sum of two radii
    /// plus `gaps[k]` (k: the sphere opposite that edge), when the centres make a proper
    /// triangle.
    fn throat_with_gaps(radii: [f64; 3], gaps: [f64; 3]) -> Option<TriangleThroat> {
        let edges = [
            radii[1] + radii[2] + gaps[0],
            radii[2] + radii[0] + gaps[1],
            radii[0] + radii[1] + gaps[2],
        ];
        (edges[0] < edges[1] + edges[2]
            && edges[1] < edges[0] + edges[2]
            && edges[2] < edges[0] + edges[1])
            .then_some(TriangleThroat { radii, edges })
    }

    proptest! {
        /// The network update's solve, which skips the lower-bound screen for a facet that had
        /// a root, ends where the builder's does, bit for bit, whatever the facet had before
        /// (lower bound, root or upper bound now).
        #[test]
        fn the_update_solve_is_the_builder_solve_bit_for_bit(
            radii in proptest::array::uniform3(0.3f64..1.0),
            gaps in proptest::array::uniform3(0.0f64..0.6),
        ) {
            let t = throat_with_gaps(radii, gaps);
            prop_assume!(t.is_some());
            let t = t.expect("assumed");
            let edges = t.edges;
            let theta = triangle_angles(edges);
            let area = 0.5 * edges[1] * edges[2] * theta[0].sin();
            let built = t.entry_radius_with_angles(theta, area, 1e-10);
            for previous in [
                EntryRadiusSource::Root,
                EntryRadiusSource::LowerBound,
                EntryRadiusSource::UpperBound,
            ] {
                let updated = t.entry_radius_after(theta, area, 1e-10, previous);
                prop_assert_eq!(updated.0.to_bits(), built.0.to_bits());
                prop_assert_eq!(updated.1, built.1);
            }
        }

        #[test]
        fn entry_radius_between_bounds_and_scales(
            radii in proptest::array::uniform3(0.3f64..1.0),
            gaps in proptest::array::uniform3(0.0f64..0.6),
            s in 1e-4f64..1e3,
        ) {
            let t = throat_with_gaps(radii, gaps);
            prop_assume!(t.is_some());
            let t = t.expect("assumed");
            let edges = t.edges;
            let (r, _) = t.entry_radius(1e-12);
            let lo = t.lower_bound();
            let hi = t.upper_bound().unwrap_or(lo);
            prop_assert!(r >= lo * (1.0 - 1e-12) && r <= hi.max(lo.max(1e-9)) * (1.0 + 1e-12));
            let ts = TriangleThroat { radii: radii.map(|x| x * s), edges: edges.map(|x| x * s) };
            let (rs, _) = ts.entry_radius(1e-12);
            prop_assert!((rs - s * r).abs() <= 1e-8 * s * r.max(1e-9), "{} {}", rs, s * r);
        }
    }
}
