//! The explicit DEM engine: particles, walls, the neighbour list and the time loop.

mod contact_loop;
mod neighbours;
mod particles;
mod simulation;
mod stiffness;
mod walls;
mod workers;

pub use contact_loop::Breaking;
pub use neighbours::NeighbourList;
pub use particles::{Inertia, Particles};
pub use simulation::{BrokenBond, Interaction, Material, Simulation, StepStats};
pub use stiffness::{
    ContactKey, ContactSet, Stiffness, StiffnessError, StiffnessState, StiffnessStats, DOF,
};
pub use walls::{Wall, Walls};
