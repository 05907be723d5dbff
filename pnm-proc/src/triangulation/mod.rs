//! triangulation stage (being written).
