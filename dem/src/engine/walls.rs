//! Rigid frictionless planar walls normal to the coordinate axes.

/// One axis-aligned plane. Spheres on its inner side are pushed back with k = 2 E R.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Wall {
    /// 0 = x, 1 = y, 2 = z.
    pub axis: usize,
    /// True for the plane bounding the box from above on its axis (inward normal -axis).
    pub upper: bool,
    /// Plane coordinate (m).
    pub position: f64,
    /// Sum of contact normal forces on the wall in the last step (N, >= 0).
    pub force: f64,
    /// Sum of contact stiffnesses on the wall in the last step (N/m).
    pub stiffness: f64,
}

/// The walls of a box; any subset of the six faces.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Walls {
    /// The walls.
    pub list: Vec<Wall>,
}

impl Walls {
    /// Walls on the faces of the box `lo`..`hi`; `top` adds the upper z face.
    pub fn box_faces(lo: [f64; 3], hi: [f64; 3], top: bool) -> Self {
        let mut list = Vec::with_capacity(6);
        for axis in 0..3 {
            for upper in [false, true] {
                if axis == 2 && upper && !top {
                    continue;
                }
                list.push(Wall {
                    axis,
                    upper,
                    position: if upper { hi[axis] } else { lo[axis] },
                    force: 0.0,
                    stiffness: 0.0,
                });
            }
        }
        Self { list }
    }

    /// Current plane coordinate of the (axis, upper) wall, if present.
    pub fn position(&self, axis: usize, upper: bool) -> Option<f64> {
        self.list
            .iter()
            .find(|w| w.axis == axis && w.upper == upper)
            .map(|w| w.position)
    }

    /// Box lower and upper corners, when every face of the box has a wall (a closed box).
    pub fn bounds(&self) -> Option<([f64; 3], [f64; 3])> {
        let lo: [Option<f64>; 3] = std::array::from_fn(|axis| self.position(axis, false));
        let hi: [Option<f64>; 3] = std::array::from_fn(|axis| self.position(axis, true));
        let lo = [lo[0]?, lo[1]?, lo[2]?];
        let hi = [hi[0]?, hi[1]?, hi[2]?];
        Some((lo, hi))
    }

    /// Area of the face of the closed box `bounds` that `wall` stands on (m^2).
    pub fn face_area(wall: &Wall, (lo, hi): ([f64; 3], [f64; 3])) -> f64 {
        let a = (wall.axis + 1) % 3;
        let b = (wall.axis + 2) % 3;
        (hi[a] - lo[a]) * (hi[b] - lo[b])
    }

    /// Normal stress on each wall (Pa): force / area of its face; `None` unless the box is
    /// closed (an open face has no area).
    pub fn stresses(&self) -> Option<Vec<f64>> {
        let bounds = self.bounds()?;
        Some(
            self.list
                .iter()
                .map(|w| w.force / Self::face_area(w, bounds))
                .collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_closed_box_has_bounds_and_stresses() {
        let (lo, hi) = ([0.0, 0.0, 0.0], [1.0, 2.0, 4.0]);
        let open = Walls::box_faces(lo, hi, false);
        assert_eq!(open.list.len(), 5);
        assert_eq!((open.bounds(), open.stresses()), (None, None));
        let mut closed = Walls::box_faces(lo, hi, true);
        assert_eq!(closed.bounds(), Some((lo, hi)));
        // 8 N on each face: stress = 8 N / the face's area.
        for w in closed.list.iter_mut() {
            w.force = 8.0;
        }
        let expected = [
            8.0 / 8.0,
            8.0 / 8.0,
            8.0 / 4.0,
            8.0 / 4.0,
            8.0 / 2.0,
            8.0 / 2.0,
        ];
        assert_eq!(closed.stresses(), Some(expected.to_vec()));
    }
}
