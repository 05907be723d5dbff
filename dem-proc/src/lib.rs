//! # dem-proc
//!
//! Bonded discrete element model (being written).
