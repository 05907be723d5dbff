//! Typed ids of the network: [`VertexId`] (a sphere or one of the six [`Wall`]s) and
//! [`ThroatId`]. Both are four bytes like the `u32` they replace, so a [`super::Pore`] and a
//! [`super::Throat`] keep their size (a network of 1e6 spheres holds some 6.7e6 pores and
//! 1.3e7 throats), and both are written to `network.bin` as that `u32`, so the file format is
//! unchanged.

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::num::NonZeroU32;

/// One of the six box walls, in the order of [`geometry::wall_spheres`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Wall {
    /// `x = box_min[0]`.
    XLow,
    /// `x = box_max[0]`.
    XHigh,
    /// `y = box_min[1]`.
    YLow,
    /// `y = box_max[1]`.
    YHigh,
    /// `z = box_min[2]` (the bottom).
    ZLow,
    /// `z = box_max[2]` (the top: boundary-layer pores touching it are ambient).
    ZHigh,
}

impl Wall {
    /// The six walls, index order.
    pub const ALL: [Wall; 6] = [
        Wall::XLow,
        Wall::XHigh,
        Wall::YLow,
        Wall::YHigh,
        Wall::ZLow,
        Wall::ZHigh,
    ];
    /// The top wall.
    pub const TOP: Wall = Wall::ZHigh;

    /// 0..6 in the order x low, x high, y low, y high, z low, z high.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The wall of index `w` (0..6).
    pub const fn from_index(w: usize) -> Option<Wall> {
        if w < 6 {
            Some(Self::ALL[w])
        } else {
            None
        }
    }

    /// The axis normal to the wall: 0, 1, 2 for x, y, z.
    pub const fn axis(self) -> usize {
        self.index() / 2
    }

    /// True for the wall at the upper end of its axis (`box_max`).
    pub const fn is_upper(self) -> bool {
        self.index() % 2 == 1
    }
}

/// A vertex of a pore or a throat: a network sphere (main spheres keep their packing ids, the
/// boundary layer's follow) or a wall.
///
/// One `u32`: sphere ids below [`VertexId::FIRST_WALL`], the walls the six values from it (the
/// encoding of `network.bin`).
///
/// ```
/// use pnm::network::{VertexId, Wall};
/// assert_eq!(VertexId::sphere(7).sphere_id(), Some(7));
/// assert_eq!(VertexId::wall(Wall::TOP).as_wall(), Some(Wall::ZHigh));
/// assert_eq!(VertexId::wall(Wall::TOP).sphere_id(), None);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct VertexId(u32);

impl VertexId {
    /// The encoding of the first wall; sphere ids stay below it (`u32::MAX - 6`).
    pub const FIRST_WALL: u32 = u32::MAX - 6;

    /// Sphere `id` (below [`VertexId::FIRST_WALL`]: the triangulation refuses more points).
    pub const fn sphere(id: u32) -> Self {
        debug_assert!(id < Self::FIRST_WALL);
        Self(id)
    }

    /// Wall `w`.
    pub const fn wall(w: Wall) -> Self {
        Self(Self::FIRST_WALL + w as u32)
    }

    /// The sphere id, `None` for a wall.
    #[inline]
    pub const fn sphere_id(self) -> Option<u32> {
        if self.0 < Self::FIRST_WALL {
            Some(self.0)
        } else {
            None
        }
    }

    /// The wall, `None` for a sphere.
    #[inline]
    pub const fn as_wall(self) -> Option<Wall> {
        if self.0 < Self::FIRST_WALL {
            None
        } else {
            Wall::from_index((self.0 - Self::FIRST_WALL) as usize)
        }
    }

    /// True for a wall.
    #[inline]
    pub const fn is_wall(self) -> bool {
        self.0 >= Self::FIRST_WALL
    }

    /// The encoding in `network.bin` (sphere id, or [`VertexId::FIRST_WALL`] plus the wall).
    #[inline]
    pub(crate) const fn raw(self) -> u32 {
        self.0
    }
}

/// The index of a throat in [`super::PoreNetwork::throats`]. The complement of the index is
/// stored in a `NonZeroU32`, so `Option<ThroatId>` takes four bytes.
///
/// ```
/// use pnm::network::ThroatId;
/// let t = ThroatId::new(3).unwrap();
/// assert_eq!(t.index(), 3);
/// assert_eq!(std::mem::size_of::<Option<ThroatId>>(), 4);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ThroatId(NonZeroU32);

impl ThroatId {
    /// The id of throat `index`; `None` for `u32::MAX`.
    #[inline]
    pub const fn new(index: u32) -> Option<Self> {
        match NonZeroU32::new(!index) {
            Some(bits) => Some(Self(bits)),
            None => None,
        }
    }

    /// The index into [`super::PoreNetwork::throats`].
    #[inline]
    pub const fn index(self) -> usize {
        !self.0.get() as usize
    }
}

/// `network.bin` stores a pore's throat slots as four `u32`, `u32::MAX` for "no throat"
/// (format version 1); this keeps that encoding for `[Option<ThroatId>; 4]`.
pub(crate) mod throat_slots {
    use super::*;

    /// The file's marker of an empty slot.
    const NONE: u32 = u32::MAX;

    pub fn serialize<S: Serializer>(
        slots: &[Option<ThroatId>; 4],
        s: S,
    ) -> Result<S::Ok, S::Error> {
        slots
            .map(|t| t.map_or(NONE, |t| t.index() as u32))
            .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[Option<ThroatId>; 4], D::Error> {
        Ok(<[u32; 4]>::deserialize(d)?.map(ThroatId::new))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_cost_no_memory_and_keep_the_file_encoding() {
        assert_eq!(std::mem::size_of::<VertexId>(), 4);
        assert_eq!(std::mem::size_of::<[Option<ThroatId>; 4]>(), 16);
        for w in Wall::ALL {
            let v = VertexId::wall(w);
            assert_eq!(v.as_wall(), Some(w));
            assert!(v.is_wall() && v.sphere_id().is_none());
            assert_eq!(v.0, u32::MAX - 6 + w.index() as u32);
            assert_eq!(Wall::from_index(w.index()), Some(w));
            assert_eq!(
                (w.axis(), w.is_upper()),
                (w.index() / 2, w.index() % 2 == 1)
            );
        }
        let last = VertexId::sphere(VertexId::FIRST_WALL - 1);
        assert_eq!(last.sphere_id(), Some(u32::MAX - 7));
        assert_eq!(last.as_wall(), None);
        // u32::MAX is neither a sphere nor a wall.
        assert_eq!(
            (VertexId(u32::MAX).sphere_id(), VertexId(u32::MAX).as_wall()),
            (None, None)
        );
        // The throat slots are the u32 of format 1, u32::MAX for none.
        #[derive(Serialize, Deserialize, PartialEq, Debug)]
        struct Slots(#[serde(with = "throat_slots")] [Option<ThroatId>; 4]);
        let slots = Slots([ThroatId::new(0), None, ThroatId::new(7), None]);
        let cfg = bincode::config::standard();
        let bytes = bincode::serde::encode_to_vec(&slots, cfg).unwrap();
        let raw = bincode::serde::encode_to_vec([0u32, u32::MAX, 7, u32::MAX], cfg).unwrap();
        assert_eq!(bytes, raw);
        let (back, _): (Slots, usize) = bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
        assert_eq!(back, slots);
    }
}
