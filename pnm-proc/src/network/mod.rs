//! Pore network of a sphere packing (thesis 3.1-3.2, 3.4, 4.2; model.md sections 1-5).
//! Pure geometry and the MS-P entry radius so far; the assembly follows the triangulation.

pub mod entry_radius;
pub mod geometry;
