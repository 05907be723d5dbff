//! # pnm-proc
//!
//! The pore network side of drysim, as stages a reader can follow in order:
//!
//! 1. [`triangulation`]: the regular (weighted Delaunay) triangulation of the spheres and walls.
//! 2. [`network`]: pores (cells) and throats (facets) with their volumes, areas and entry radii.
//! 3. [`drying`]: the triangulation pore network model (TPNM) that empties one pore per step.
//! 4. [`forces`]: the capillary force on every particle from the pore pressures (thesis 5.1).
//!
//! The numerical kernels do no I/O and no logging; the `cli` modules of the binary do.

pub mod drying;
pub mod forces;
pub mod network;
pub mod random;
pub mod triangulation;
