//! Forces between two spheres and between a sphere and a wall: linear stiffnesses, Coulomb
//! friction and JCFpm-like bonds (thesis 6.1, model.md sec. 7).

mod law;

pub use law::{
    normal_stiffness, wall_stiffness, Bond, BondId, BondStrength, Breakage, PairInput,
    PairResponse, PairState,
};
