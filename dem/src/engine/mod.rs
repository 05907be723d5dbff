//! The explicit DEM engine: particles, walls, the neighbour list and the time loop.

mod neighbours;
mod particles;
mod simulation;
mod walls;

pub use neighbours::NeighbourList;
pub use particles::{Inertia, Particles};
pub use simulation::{BrokenBond, Interaction, Material, Simulation, StepStats};
pub use walls::{Wall, Walls};
