//! Typed indices of the drying algorithm's index spaces (clusters, rows of the vapour system,
//! rows of the bordered factor, ...), so "no such index" is `None` rather than a reserved value.
//!
//! Each is stored as index + 1 in a `NonZeroU32`: `Option<Id>` then takes 4 bytes, as the
//! `u32` with a `u32::MAX` sentinel it replaces, and reading it is one comparison with zero and
//! one subtraction. Indices stay below `u32::MAX - 1` because a network has fewer than
//! `u32::MAX` pores (`DryingNetwork::validate`) and every index space is at most that large.

/// Defines a typed dense index `$name` (see the module docs).
macro_rules! dense_id {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
        pub(crate) struct $name(std::num::NonZeroU32);

        impl $name {
            /// The id of index `index` (< `u32::MAX - 1`).
            #[inline]
            pub(crate) fn new(index: usize) -> Self {
                debug_assert!(index < u32::MAX as usize - 1, "index {index} out of range");
                Self(std::num::NonZeroU32::MIN.saturating_add(index as u32))
            }

            /// The index, for the arrays of this index space.
            #[inline]
            pub(crate) fn index(self) -> usize {
                (self.0.get() - 1) as usize
            }
        }
    };
}

pub(crate) use dense_id;

#[cfg(test)]
mod tests {
    dense_id!(
        /// Test id.
        Probe
    );

    #[test]
    fn ids_round_trip_and_option_is_four_bytes() {
        for i in [0usize, 1, 2, 1000, u32::MAX as usize - 2] {
            assert_eq!(Probe::new(i).index(), i);
        }
        assert!(Probe::new(3) < Probe::new(4));
        assert_eq!(std::mem::size_of::<Option<Probe>>(), 4);
    }
}
