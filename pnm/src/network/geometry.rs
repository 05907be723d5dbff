//! Pure geometry of cells (pores) and facets (throats) of the regular triangulation with the six
//! box walls (model.md sections 1, 3, 4). No I/O, no logging.
//!
//! A wall vertex is the limit of a huge tangent sphere: it acts as the wall plane for positions
//! (power centre, projections) and as the direction normal to the wall for angles.
//!
//! Vectors are nalgebra's (the project's vector type). Its `Vector3` operations evaluate exactly
//! the expressions the former hand-written array helpers did (`dot` as `(a0 b0 + a1 b1) + a2 b2`,
//! `norm` as the square root of that sum), so the network is bit-identical to theirs (checked on
//! the 1e5 random and FCC benchmark networks and by the results comparison of the default and
//! Mono 1000 runs) and as fast (network bench, CPU time within noise).

use std::f64::consts::PI;

/// A 3-vector in metres.
pub type Vec3 = nalgebra::Vector3<f64>;

/// One vertex of a cell: a real sphere or one of the six box walls.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Vertex {
    /// A real (main or boundary-layer) sphere.
    Sphere {
        /// Centre.
        centre: Vec3,
        /// Radius.
        radius: f64,
    },
    /// A box wall: the plane `x[axis] = plane`; `side` is +1 for the upper wall of the axis
    /// (the wall lies in +axis direction from the inside) and -1 for the lower wall.
    Wall {
        /// 0, 1, 2 for x, y, z.
        axis: usize,
        /// Coordinate of the wall plane.
        plane: f64,
        /// +1 upper wall, -1 lower wall.
        side: f64,
    },
}

impl Vertex {
    /// True for a wall vertex.
    pub fn is_wall(&self) -> bool {
        matches!(self, Vertex::Wall { .. })
    }
}

/// `s` times the unit vector of `axis`.
fn unit_axis(axis: usize, s: f64) -> Vec3 {
    let mut e = Vec3::zeros();
    e[axis] = s;
    e
}

/// Distance from a point to a wall plane (positive inside the box).
fn wall_distance(p: Vec3, axis: usize, plane: f64, side: f64) -> f64 {
    side * (plane - p[axis])
}

/// Solves the 3x3 system `m x = b` by Cramer's rule; `None` if (nearly) singular.
fn solve3(m: [Vec3; 3], b: Vec3) -> Option<Vec3> {
    let det = m[0].dot(&m[1].cross(&m[2]));
    let scale_ = m[0].norm() * m[1].norm() * m[2].norm();
    // Also refuses NaN.
    if det.is_nan() || det.abs() <= 1e-14 * scale_ {
        return None;
    }
    // Rows m[i]; x_k = det(m with column k replaced by b) / det.
    let col = |k: usize| Vec3::new(m[0][k], m[1][k], m[2][k]);
    let (c0, c1, c2) = (col(0), col(1), col(2));
    let d = |a: Vec3, bb: Vec3, c: Vec3| a.dot(&bb.cross(&c));
    Some(Vec3::new(
        d(b, c1, c2) / d(c0, c1, c2),
        d(c0, b, c2) / d(c0, c1, c2),
        d(c0, c1, b) / d(c0, c1, c2),
    ))
}

/// Power centre (weighted circumcentre) of a cell: equal power distance to its real vertices
/// and on every wall plane of its wall vertices (the limit of the huge wall spheres). `None` for
/// a flat cell of four real spheres or a cell without a real sphere.
pub fn power_centre(v: &[Vertex; 4]) -> Option<Vec3> {
    let mut rows = [Vec3::zeros(); 4];
    let mut rhs = [0.0; 4];
    let mut n = 0;
    let mut reference: Option<(Vec3, f64)> = None;
    for vert in v {
        match *vert {
            Vertex::Wall { axis, plane, .. } => {
                rows[n] = unit_axis(axis, 1.0);
                rhs[n] = plane;
                n += 1;
            }
            Vertex::Sphere { centre, radius } => match reference {
                None => reference = Some((centre, radius)),
                Some((c0, r0)) => {
                    // |x-c|^2 - r^2 = |x-c0|^2 - r0^2  <=>  2 (c - c0).x = |c|^2 - r^2 - |c0|^2 + r0^2
                    rows[n] = (centre - c0) * 2.0;
                    rhs[n] = centre.dot(&centre) - radius * radius - c0.dot(&c0) + r0 * r0;
                    n += 1;
                }
            },
        }
    }
    reference?;
    if n != 3 {
        return None;
    }
    solve3(
        [rows[0], rows[1], rows[2]],
        Vec3::new(rhs[0], rhs[1], rhs[2]),
    )
}

/// Total volume of a cell (model.md sec. 3): tetrahedron (0 walls), prism between the triangle of
/// the three centres and its projection on the wall (1 wall), the ruled two-wall volume (2 walls),
/// box corner (3 walls). These cells tile the box exactly.
pub fn cell_volume(v: &[Vertex; 4]) -> f64 {
    let mut centres = [Vec3::zeros(); 4];
    let mut walls = [(0usize, 0.0, 0.0); 4];
    let (mut nc, mut nw) = (0, 0);
    for vert in v {
        match *vert {
            Vertex::Sphere { centre, .. } => {
                centres[nc] = centre;
                nc += 1;
            }
            Vertex::Wall { axis, plane, side } => {
                walls[nw] = (axis, plane, side);
                nw += 1;
            }
        }
    }
    let centres = &centres[..nc];
    let walls = &walls[..nw];
    match nw {
        0 => {
            let (a, b, c, d) = (centres[0], centres[1], centres[2], centres[3]);
            (b - a).dot(&(c - a).cross(&(d - a))).abs() / 6.0
        }
        1 => {
            let (axis, plane, side) = walls[0];
            let (u, w) = ((axis + 1) % 3, (axis + 2) % 3);
            let (a, b, c) = (centres[0], centres[1], centres[2]);
            let proj_area =
                0.5 * ((b[u] - a[u]) * (c[w] - a[w]) - (c[u] - a[u]) * (b[w] - a[w])).abs();
            let h: f64 = centres
                .iter()
                .map(|p| wall_distance(*p, axis, plane, side))
                .sum();
            proj_area * h / 3.0
        }
        2 => {
            let (a1, p1, s1) = walls[0];
            let (a2, p2, s2) = walls[1];
            let (a, b) = (centres[0], centres[1]);
            if a1 == a2 {
                // Opposite walls of one axis (a box one sphere thick): no volume in this limit.
                return 0.0;
            }
            let t = 3 - a1 - a2;
            let (da1, db1) = (wall_distance(a, a1, p1, s1), wall_distance(b, a1, p1, s1));
            let (da2, db2) = (wall_distance(a, a2, p2, s2), wall_distance(b, a2, p2, s2));
            // Integral over the segment AB of the rectangle area d1(s) d2(s), along axis t.
            let integral = (da1 * da2 + db1 * db2) / 3.0 + (da1 * db2 + db1 * da2) / 6.0;
            (b[t] - a[t]).abs() * integral
        }
        3 => {
            let a = centres[0];
            walls
                .iter()
                .map(|&(axis, plane, _)| (a[axis] - plane).abs())
                .product()
        }
        _ => 0.0,
    }
}

/// Solid angle at the apex subtended by the triangle of directions `a`, `b`, `c` (vectors from
/// the apex), by Van Oosterom-Strackee with atan2 so angles above pi stay right.
pub fn solid_angle(a: Vec3, b: Vec3, c: Vec3) -> f64 {
    let (la, lb, lc) = (a.norm(), b.norm(), c.norm());
    let numerator = a.dot(&b.cross(&c)).abs();
    let denominator = la * lb * lc + a.dot(&b) * lc + a.dot(&c) * lb + b.dot(&c) * la;
    let half = numerator.atan2(denominator);
    // atan2 returns (-pi, pi]; a negative denominator with positive numerator gives > pi/2.
    2.0 * if half < 0.0 { half + PI } else { half }
}

/// Direction from `from` toward vertex `v` (wall: its normal pointing out of the box).
fn direction(from: Vec3, v: &Vertex) -> Vec3 {
    match *v {
        Vertex::Sphere { centre, .. } => centre - from,
        Vertex::Wall { axis, side, .. } => unit_axis(axis, side),
    }
}

/// Solid volume of a cell: sum over its real vertices of r^3/3 * Omega (model.md sec. 3).
pub fn cell_solid_volume(v: &[Vertex; 4]) -> f64 {
    let mut solid = 0.0;
    for k in 0..4 {
        if let Vertex::Sphere { centre, radius } = v[k] {
            let others = [1, 2, 3].map(|d| direction(centre, &v[(k + d) % 4]));
            let omega = solid_angle(others[0], others[1], others[2]);
            solid += radius.powi(3) / 3.0 * omega;
        }
    }
    solid
}

/// Area of the circular segment of a circle of radius `r` cut off by a chord at distance `d`
/// from the centre (zero when the line misses the circle).
pub fn circular_segment(r: f64, d: f64) -> f64 {
    if d >= r {
        return 0.0;
    }
    let d = d.max(-r);
    let half = (d / r).clamp(-1.0, 1.0).acos();
    r * r * (half - (half).sin() * (half).cos())
}

/// Area of the lens in which two circles (radii `r1`, `r2`, centre distance `e`) overlap.
pub fn lens_area(r1: f64, r2: f64, e: f64) -> f64 {
    if e >= r1 + r2 {
        return 0.0;
    }
    if e <= (r1 - r2).abs() {
        let r = r1.min(r2);
        return PI * r * r;
    }
    // Distance from each centre to the radical line.
    let d1 = (e * e + r1 * r1 - r2 * r2) / (2.0 * e);
    let d2 = e - d1;
    circular_segment(r1, d1) + circular_segment(r2, d2)
}

/// Geometry of one facet (throat) with its real spheres' cross-sections.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FacetGeometry {
    /// Area vector S (|S| = facet area), unoriented: the caller orients it.
    pub area_vector: Vec3,
    /// |S|.
    pub area: f64,
    /// Facet-polygon angle at each vertex (zero for wall vertices).
    pub angles: [f64; 3],
    /// Sphere cross-section in the facet, cs_k = r_k^2 theta_k / 2 with the circular-segment
    /// correction (zero for wall vertices).
    pub cross_sections: [f64; 3],
    /// Contact-line length l_k = r_k theta_k (zero for wall vertices).
    pub contact_lines: [f64; 3],
    /// Void (fluid) area A_f = |S| - sum cs_k + half the overlap lens of every overlapping pair,
    /// floored at zero.
    pub void_area: f64,
    /// Number of wall vertices.
    pub walls: u8,
}

/// Angle between two vectors in [0, pi].
fn angle_between(a: Vec3, b: Vec3) -> f64 {
    a.cross(&b).norm().atan2(a.dot(&b))
}

/// Geometry of the facet with these three vertices (model.md sec. 4): an interior facet is the
/// triangle of the three centres; with one wall it is the trapezoid between two centres and their
/// projections on the wall, with two walls the rectangle between one centre and the box edge.
/// `None` for three wall vertices (never a throat).
pub fn facet_geometry(v: &[Vertex; 3]) -> Option<FacetGeometry> {
    let walls = v.iter().filter(|x| x.is_wall()).count();
    let mut angles = [0.0; 3];
    let area_vector;
    // Distance from each real vertex to the far edge its circle could cross.
    let mut opposite_edge = [f64::INFINITY; 3];
    let mut radii = [0.0; 3];
    let mut centres = [Vec3::zeros(); 3];
    for k in 0..3 {
        if let Vertex::Sphere { centre, radius } = v[k] {
            radii[k] = radius;
            centres[k] = centre;
        }
    }
    match walls {
        0 => {
            let (a, b, c) = (centres[0], centres[1], centres[2]);
            area_vector = (b - a).cross(&(c - a)) * 0.5;
            for k in 0..3 {
                let (i, j) = ((k + 1) % 3, (k + 2) % 3);
                let (p, q) = (centres[i] - centres[k], centres[j] - centres[k]);
                angles[k] = angle_between(p, q);
                let edge = centres[j] - centres[i];
                let le = edge.norm();
                if le > 0.0 {
                    opposite_edge[k] = (centres[k] - centres[i]).cross(&edge).norm() / le;
                }
            }
        }
        1 => {
            let w = v.iter().position(|x| x.is_wall())?;
            let (i, j) = ((w + 1) % 3, (w + 2) % 3);
            let Vertex::Wall { axis, plane, side } = v[w] else {
                return None;
            };
            let n = unit_axis(axis, side);
            let (a, b) = (centres[i], centres[j]);
            let ab = b - a;
            // Component of AB parallel to the wall: the trapezoid's width.
            let along = ab - n * ab.dot(&n);
            let width = along.norm();
            let (ha, hb) = (
                wall_distance(a, axis, plane, side),
                wall_distance(b, axis, plane, side),
            );
            let area = 0.5 * (ha + hb) * width;
            let dir = along.cross(&n);
            let ld = dir.norm();
            area_vector = if ld > 0.0 {
                dir * (area / ld)
            } else {
                Vec3::zeros()
            };
            angles[i] = angle_between(ab, n);
            angles[j] = angle_between(-ab, n);
            // The far edge of each centre is the other centre's segment normal to the wall.
            opposite_edge[i] = width;
            opposite_edge[j] = width;
        }
        2 => {
            let k = v.iter().position(|x| !x.is_wall())?;
            let (mut dist, mut axes, mut n) = ([0.0; 2], [0usize; 2], 0);
            for x in v {
                if let Vertex::Wall { axis, plane, side } = *x {
                    dist[n] = wall_distance(centres[k], axis, plane, side);
                    axes[n] = axis;
                    n += 1;
                }
            }
            if axes[0] == axes[1] {
                return None;
            }
            let t = 3 - axes[0] - axes[1];
            area_vector = unit_axis(t, dist[0] * dist[1]);
            angles[k] = PI / 2.0;
        }
        _ => return None,
    }
    let area = area_vector.norm();
    let real = [0, 1, 2].map(|k| !v[k].is_wall());
    let (cross_sections, contact_lines) = sphere_sections(radii, angles, opposite_edge, real);
    let mut overlap = 0.0;
    if walls == 0 {
        for k in 0..3 {
            let (i, j) = ((k + 1) % 3, (k + 2) % 3);
            let e = (centres[i] - centres[j]).norm();
            // Half the lens lies inside the triangle; both sectors removed it.
            overlap += 0.5 * lens_area(radii[i], radii[j], e);
        }
    }
    let void_area = (area - cross_sections.iter().sum::<f64>() + overlap).max(0.0);
    Some(FacetGeometry {
        area_vector,
        area,
        angles,
        cross_sections,
        contact_lines,
        void_area,
        walls: walls as u8,
    })
}

/// Cross-sections cs_k = r_k^2 theta_k / 2 minus the circular segment beyond the opposite edge
/// (at distance `opposite_edge[k]`, infinite for none), and contact lines l_k = r_k theta_k, of
/// the real vertices (`real[k]`; zero for walls).
fn sphere_sections(
    radii: [f64; 3],
    angles: [f64; 3],
    opposite_edge: [f64; 3],
    real: [bool; 3],
) -> ([f64; 3], [f64; 3]) {
    let mut cross_sections = [0.0; 3];
    let mut contact_lines = [0.0; 3];
    for k in 0..3 {
        if !real[k] {
            continue;
        }
        let r = radii[k];
        let sector = 0.5 * r * r * angles[k];
        // The part of the sector beyond the opposite edge belongs to no sphere area of this
        // facet: add it back so it is not subtracted twice.
        let segment = if opposite_edge[k].is_finite() {
            circular_segment(r, opposite_edge[k]).min(sector)
        } else {
            0.0
        };
        cross_sections[k] = sector - segment;
        contact_lines[k] = r * angles[k];
    }
    (cross_sections, contact_lines)
}

/// [`facet_geometry`] of an interior facet (three real spheres), with the three centre
/// distances (`edges[k]` opposite vertex k) for the MS-P solve. Faster than the general form:
/// every cross product of two sides has the length 2 |S|, so the angles are
/// atan2(2 |S|, p . q) and the distances to the opposite edges 2 |S| / e_k, and each edge length
/// is computed once (4 square roots instead of 10). Equal to [`facet_geometry`] up to rounding.
pub fn interior_facet_geometry(centres: &[Vec3; 3], radii: [f64; 3]) -> (FacetGeometry, [f64; 3]) {
    let (a, b, c) = (centres[0], centres[1], centres[2]);
    let area_vector = (b - a).cross(&(c - a)) * 0.5;
    let area = area_vector.norm();
    let twice_area = 2.0 * area;
    let mut angles = [0.0; 3];
    let mut edges = [0.0; 3];
    let mut opposite_edge = [f64::INFINITY; 3];
    for k in 0..3 {
        let (i, j) = ((k + 1) % 3, (k + 2) % 3);
        let (p, q) = (centres[i] - centres[k], centres[j] - centres[k]);
        angles[k] = twice_area.atan2(p.dot(&q));
        edges[k] = (centres[j] - centres[i]).norm();
        if edges[k] > 0.0 {
            opposite_edge[k] = twice_area / edges[k];
        }
    }
    let (cross_sections, contact_lines) = sphere_sections(radii, angles, opposite_edge, [true; 3]);
    let mut overlap = 0.0;
    for (k, &e) in edges.iter().enumerate() {
        let (i, j) = ((k + 1) % 3, (k + 2) % 3);
        // Half the lens lies inside the triangle; both sectors removed it.
        overlap += 0.5 * lens_area(radii[i], radii[j], e);
    }
    let void_area = (area - cross_sections.iter().sum::<f64>() + overlap).max(0.0);
    (
        FacetGeometry {
            area_vector,
            area,
            angles,
            cross_sections,
            contact_lines,
            void_area,
            walls: 0,
        },
        edges,
    )
}

/// Cell volume and solid volume of a cell of four real spheres ([`cell_volume`] and
/// [`cell_solid_volume`] without walls). Faster than the general forms: the triple product of
/// the three edges at a vertex is +-6 V at every vertex, so it is computed once, and each of the
/// six edge lengths once (6 square roots instead of 12). Equal to them up to rounding.
pub fn tetrahedron_volumes(p: &[Vec3; 4], r: &[f64; 4]) -> (f64, f64) {
    let six_volume = (p[1] - p[0]).dot(&(p[2] - p[0]).cross(&(p[3] - p[0])));
    let cell = six_volume.abs() / 6.0;
    let numerator = six_volume.abs();
    let mut len = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in i + 1..4 {
            let l = (p[j] - p[i]).norm();
            len[i][j] = l;
            len[j][i] = l;
        }
    }
    let mut solid = 0.0;
    for k in 0..4 {
        let o = [(k + 1) % 4, (k + 2) % 4, (k + 3) % 4];
        let (a, b, c) = (p[o[0]] - p[k], p[o[1]] - p[k], p[o[2]] - p[k]);
        let (la, lb, lc) = (len[k][o[0]], len[k][o[1]], len[k][o[2]]);
        // Van Oosterom-Strackee, as in `solid_angle`.
        let denominator = la * lb * lc + a.dot(&b) * lc + a.dot(&c) * lb + b.dot(&c) * la;
        let half = numerator.atan2(denominator);
        let omega = 2.0 * if half < 0.0 { half + PI } else { half };
        solid += r[k].powi(3) / 3.0 * omega;
    }
    (cell, solid)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sphere(c: [f64; 3], r: f64) -> Vertex {
        Vertex::Sphere {
            centre: c.into(),
            radius: r,
        }
    }

    fn v3(x: f64, y: f64, z: f64) -> Vec3 {
        Vec3::new(x, y, z)
    }

    #[test]
    fn solid_angles_of_octant_and_beyond_pi() {
        let o = solid_angle(v3(1.0, 0.0, 0.0), v3(0.0, 1.0, 0.0), v3(0.0, 0.0, 1.0));
        assert!((o - PI / 2.0).abs() < 1e-14);
        // From a point inside a tetrahedron, close to one face, the four faces subtend 4 pi in
        // total and the near face more than pi.
        let t = [
            v3(0.0, 0.0, 0.0),
            v3(1.0, 0.0, 0.0),
            v3(0.0, 1.0, 0.0),
            v3(0.0, 0.0, 1.0),
        ];
        let p = v3(0.3, 0.3, 1e-3);
        let faces = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]];
        let total: f64 = faces
            .iter()
            .map(|f| solid_angle(t[f[0]] - p, t[f[1]] - p, t[f[2]] - p))
            .sum();
        assert!((total - 4.0 * PI).abs() < 1e-12, "{total}");
        let near = solid_angle(t[0] - p, t[1] - p, t[2] - p);
        assert!(near > PI && near < 2.0 * PI, "{near}");
    }

    #[test]
    fn regular_tetrahedron_solid_angle_and_power_centre() {
        let p = [
            [1.0, 1.0, 1.0],
            [1.0, -1.0, -1.0],
            [-1.0, 1.0, -1.0],
            [-1.0, -1.0, 1.0],
        ];
        let v = p.map(|c| sphere(c, 0.5));
        let pc = power_centre(&v).unwrap();
        assert!(pc.norm() < 1e-14);
        // Solid angle at a vertex of a regular tetrahedron: acos(23/27) = 0.5513 sr.
        let omega = (23.0f64 / 27.0).acos();
        let expected = 4.0 * 0.125 / 3.0 * omega;
        assert!((cell_solid_volume(&v) - expected).abs() < 1e-14);
        assert!((cell_volume(&v) - 8.0 / 3.0).abs() < 1e-14);
    }

    fn wall(axis: usize, plane: f64, side: f64) -> Vertex {
        Vertex::Wall { axis, plane, side }
    }

    #[test]
    fn power_centre_of_wall_cells_lies_on_walls() {
        let v = [
            sphere([0.0, 0.0, 1.0], 0.5),
            sphere([1.0, 0.0, 1.2], 0.4),
            sphere([0.0, 1.0, 0.8], 0.3),
            wall(2, 0.0, -1.0),
        ];
        let pc = power_centre(&v).unwrap();
        assert!(pc[2].abs() < 1e-15);
        let pw = |i: usize| {
            let Vertex::Sphere { centre, radius } = v[i] else {
                unreachable!()
            };
            (pc - centre).norm_squared() - radius * radius
        };
        assert!((pw(0) - pw(1)).abs() < 1e-12 && (pw(0) - pw(2)).abs() < 1e-12);
        let corner = [
            sphere([0.3, 0.2, 0.1], 0.1),
            wall(0, 0.0, -1.0),
            wall(1, 1.0, 1.0),
            wall(2, 0.0, -1.0),
        ];
        assert_eq!(power_centre(&corner).unwrap(), v3(0.0, 1.0, 0.0));
        assert!((cell_volume(&corner) - 0.3 * 0.8 * 0.1).abs() < 1e-15);
    }

    #[test]
    fn one_wall_prism_volume_and_solid_angle() {
        // Right triangle of centres at height 1 above the floor: prism volume = 0.5 * 1.
        let v = [
            sphere([0.0, 0.0, 1.0], 0.1),
            sphere([1.0, 0.0, 1.0], 0.1),
            sphere([0.0, 1.0, 1.0], 0.1),
            wall(2, 0.0, -1.0),
        ];
        assert!((cell_volume(&v) - 0.5).abs() < 1e-15);
        // Angles at the vertices: quarter, eighth, eighth of a hemisphere-normal cone: the
        // solid angle of a wedge of dihedral angle a and the wall normal is a (sr) ... = a.
        let solid = cell_solid_volume(&v);
        let expected = 0.001 / 3.0 * (PI / 2.0 + PI / 4.0 + PI / 4.0);
        assert!((solid - expected).abs() < 1e-15, "{solid} {expected}");
    }

    #[test]
    fn two_wall_volume_is_the_ruled_integral() {
        // A at (1,1,0), B at (2,3,1): walls x=0 (lower) and y=0 (lower); axis t = z.
        let v = [
            sphere([1.0, 1.0, 0.0], 0.1),
            sphere([2.0, 3.0, 1.0], 0.1),
            wall(0, 0.0, -1.0),
            wall(1, 0.0, -1.0),
        ];
        // Integral_0^1 (1+s)(1+2s) ds = 1 + 3/2 + 2/3.
        let expected = 1.0 + 1.5 + 2.0 / 3.0;
        assert!((cell_volume(&v) - expected).abs() < 1e-14);
    }

    #[test]
    fn facet_equilateral_touching() {
        let r = 1.0;
        let v = [
            sphere([0.0, 0.0, 0.0], r),
            sphere([2.0, 0.0, 0.0], r),
            sphere([1.0, 3f64.sqrt(), 0.0], r),
        ];
        let f = facet_geometry(&v).unwrap();
        assert!((f.area - 3f64.sqrt()).abs() < 1e-14);
        assert!((f.void_area - (3f64.sqrt() - PI / 2.0)).abs() < 1e-14);
        for k in 0..3 {
            assert!((f.contact_lines[k] - PI / 3.0).abs() < 1e-14);
        }
    }

    #[test]
    fn facet_segment_correction_when_circle_crosses_edge() {
        // Flat triangle, A at distance 1 from the opposite edge BC.
        let flat = |ra: f64| {
            facet_geometry(&[
                sphere([0.0, 0.0, 0.0], ra),
                sphere([-2.0, 1.0, 0.0], 0.1),
                sphere([2.0, 1.0, 0.0], 0.1),
            ])
            .unwrap()
        };
        // Circle inside the triangle: the plain sector.
        let f = flat(0.9);
        assert!((f.cross_sections[0] - 0.5 * 0.81 * f.angles[0]).abs() < 1e-15);
        // Circle crossing BC: sector minus the segment beyond BC, whose chord endpoints
        // (x = +-0.663) lie inside the triangle.
        let f = flat(1.2);
        let half = (1.0f64 / 1.2).acos();
        let segment = 1.44 * (half - half.sin() * half.cos());
        assert!((f.cross_sections[0] - (0.5 * 1.44 * f.angles[0] - segment)).abs() < 1e-14);
        // Void area equals |S| minus the disc parts truly inside the triangle.
        let inside = 0.5 * 1.44 * f.angles[0] - segment + 0.5 * 0.01 * (f.angles[1] + f.angles[2]);
        assert!((f.void_area - (f.area - inside)).abs() < 1e-14);
    }

    #[test]
    fn wall_facets_trapezoid_and_rectangle() {
        let v = [
            sphere([0.0, 0.0, 1.0], 0.5),
            sphere([2.0, 0.0, 2.0], 0.5),
            wall(2, 0.0, -1.0),
        ];
        let f = facet_geometry(&v).unwrap();
        assert!((f.area - 0.5 * 3.0 * 2.0).abs() < 1e-14);
        assert!((f.angles[0] + f.angles[1] - PI).abs() < 1e-14);
        assert!(f.area_vector[2].abs() < 1e-15);
        let r = [
            sphere([0.5, 0.7, 0.3], 0.2),
            wall(0, 0.0, -1.0),
            wall(1, 0.0, -1.0),
        ];
        let f = facet_geometry(&r).unwrap();
        assert!((f.area - 0.35).abs() < 1e-15);
        assert!((f.void_area - (0.35 - PI * 0.04 / 4.0)).abs() < 1e-15);
        assert!(
            facet_geometry(&[wall(0, 0.0, -1.0), wall(1, 0.0, -1.0), wall(2, 0.0, -1.0)]).is_none()
        );
    }

    proptest! {
        #[test]
        fn fast_interior_forms_match_the_general_ones(
            pts in proptest::array::uniform4(proptest::array::uniform3(-1.0f64..1.0)),
            radii in proptest::array::uniform4(0.05f64..0.9),
        ) {
            // Cells: tetrahedron_volumes against cell_volume + cell_solid_volume.
            let v: [Vertex; 4] = std::array::from_fn(|k| sphere(pts[k], radii[k]));
            let (cell, solid) = tetrahedron_volumes(&pts.map(Vec3::from), &radii);
            prop_assert!((cell - cell_volume(&v)).abs() <= 1e-14 * cell.max(1e-300) + 1e-300);
            let scale_ = radii.iter().map(|r| r.powi(3)).sum::<f64>() * 4.0 * PI;
            prop_assert!((solid - cell_solid_volume(&v)).abs() <= 1e-13 * scale_);
            // Facets: interior_facet_geometry against facet_geometry (overlapping spheres too).
            let c = [pts[0], pts[1], pts[2]].map(Vec3::from);
            let r = [radii[0], radii[1], radii[2]];
            let general = facet_geometry(&[v[0], v[1], v[2]]).unwrap();
            let (fast, edges) = interior_facet_geometry(&c, r);
            let size = radii.iter().fold(0.0f64, |m, &x| m.max(x)).powi(2) + general.area;
            prop_assert_eq!(fast.area_vector, general.area_vector);
            for (k, &e) in edges.iter().enumerate() {
                prop_assert!((fast.angles[k] - general.angles[k]).abs() <= 1e-13);
                prop_assert!((fast.cross_sections[k] - general.cross_sections[k]).abs() <= 1e-12 * size);
                prop_assert!((fast.contact_lines[k] - general.contact_lines[k]).abs() <= 1e-12);
                let (i, j) = ((k + 1) % 3, (k + 2) % 3);
                prop_assert_eq!(e, (c[j] - c[i]).norm());
            }
            prop_assert!((fast.void_area - general.void_area).abs() <= 1e-12 * size);
        }

        #[test]
        fn solid_angles_of_a_tetrahedron_sum_consistently(
            pts in proptest::array::uniform4(proptest::array::uniform3(-1.0f64..1.0))
        ) {
            // Solid angles are invariant under swapping two directions and the cell volume
            // under permutation of vertices.
            let v = pts.map(|c| sphere(c, 0.1));
            let vol = cell_volume(&v);
            prop_assume!(vol > 1e-3);
            let w = [v[2], v[0], v[3], v[1]];
            prop_assert!((cell_volume(&w) - vol).abs() < 1e-12);
            prop_assert!((cell_solid_volume(&w) - cell_solid_volume(&v)).abs() < 1e-12);
            let p = pts.map(Vec3::from);
            let (a, b, c) = (p[1] - p[0], p[2] - p[0], p[3] - p[0]);
            let o = solid_angle(a, b, c);
            prop_assert!((o - solid_angle(b, a, c)).abs() < 1e-12);
            prop_assert!(o > 0.0 && o < 2.0 * PI);
        }

        #[test]
        fn power_centre_has_equal_power(
            pts in proptest::array::uniform4(proptest::array::uniform3(-1.0f64..1.0)),
            radii in proptest::array::uniform4(0.05f64..0.4),
        ) {
            let v: Vec<Vertex> = pts.iter().zip(radii).map(|(c, r)| sphere(*c, r)).collect();
            let v = [v[0], v[1], v[2], v[3]];
            prop_assume!(cell_volume(&v) > 1e-3);
            let pc = power_centre(&v).unwrap();
            let pw: Vec<f64> = pts.iter().zip(radii).map(|(c, r)| (pc - Vec3::from(*c)).norm_squared() - r * r).collect();
            let s = pw.iter().map(|x| x.abs()).fold(1.0, f64::max);
            for k in 1..4 {
                prop_assert!((pw[k] - pw[0]).abs() < 1e-9 * s);
            }
        }
    }
}
