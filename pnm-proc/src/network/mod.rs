//! network stage (being written).
