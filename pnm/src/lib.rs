//! # pnm
//!
//! The pore network model of drysim, as stages a reader can follow in order:
//!
//! 1. [`network`]: pores (cells of the regular triangulation of the `geometry` crate) and
//!    throats (facets) with their volumes, areas and entry radii.
//! 2. [`drying`]: the triangulation pore network model (TPNM) that empties one pore per step.
//! 3. [`forces`]: the capillary force on every particle from the pore pressures (thesis 5.1).
//! 4. [`coupling`]: network, dryer and forces per coupling step of a coupled run
//!    ([`coupling::PnmSide`]).
//!
//! The numerical kernels do no I/O and no logging; the `pnm-proc` binary does.

#![deny(missing_docs)]

pub mod coupling;
pub mod drying;
pub mod forces;
pub mod network;
