//! # output
//!
//! Everything drysim's processes write for a researcher to open, one module per format:
//! [`vtk`] (VTK XML PolyData frames and `.pvd` series for ParaView), [`plot`] (PNG line plots),
//! [`table`] (CSV tables whose header comes from the row type), [`files`] (atomic writes),
//! [`timing`] (wall-clock counters per stage, `timings.json`) and [`logging`] (the one
//! `tracing` set-up of every binary).
//!
//! No physics here: callers hand over plain numbers.

#![deny(missing_docs)]

pub mod files;
pub mod logging;
pub mod plot;
pub mod render;
pub mod resources;
pub mod table;
pub mod timing;
pub mod vtk;

pub use files::write_atomic;
pub use table::{CsvTable, TableError};
pub use timing::Counters;
pub use vtk::{DataArray, PolyData};
