//! The triangulation pore network model (TPNM) drying algorithm (thesis 3.3, model.md section 5).
//!
//! Every main pore starts full of liquid; boundary-layer (BL) pores are gas forever and the BL
//! pores touching the top hold the ambient vapour pressure. Each [`Dryer::step`] empties exactly
//! one pore:
//!
//! 1. Liquid-containing pores form clusters (module `clusters`). A liquid pore with a throat to a gas
//!    pore is *reached*; its representative entry radius is the largest r_ce of those throats.
//! 2. Each cluster has one moving meniscus: its draining pore is the reached pore with the largest
//!    representative r_ce, **ties broken by the lowest pore id**. The cluster's liquid pressure is
//!    -sigma / r_ce* (gauge), uniform over the cluster.
//! 3. Vapour diffuses through the gas pores (main and BL) by Stefan's law, linear in
//!    phi = ln(p - p_v): m_dot(i->j) = g_ij (phi_j - phi_i), g_ij = A_ij delta_v / L_ij p M_v / (R T),
//!    with A_ij the facet area |S| (default) or the void area A_f (config switch). Liquid pores
//!    bordering gas hold phi* = ln(p - p_v*), the top BL pores ln(p - p_v,inf). The system is
//!    solved for psi = phi - phi* to keep the digits (module `diffusion`).
//! 4. E_c = the flux leaving cluster c's menisci; t_c = rho_l V_l(e_c) / E_c for its draining pore
//!    e_c; dt = min t_c, **ties broken by the lowest pore id**; every draining pore loses
//!    E_c dt / rho_l (partial pores appear), the minimising one becomes empty, and only its
//!    cluster is relabelled.
//!
//! The input is a [`DryingNetwork`] (from a built network by [`from_pore_network`]); [`Slices`]
//! and [`ProfileRecorder`] give bottom-up saturation profiles; `synthetic` (feature
//! `synthetic`) builds test networks. Where to read on: `dryer.rs` (the step), `clusters.rs`,
//! `diffusion/` (the vapour solve: `direct.rs` the oracle, `bordered/` production).
//! `transfer.rs` carries the liquid over to an updated network (two-way coupling).
//! No I/O and no logging here: the `pnm-proc dry` subcommand does that.

mod clusters;
mod diffusion;
mod dryer;
mod events;
pub mod from_network;
mod ids;
mod network;
mod profiles;
#[cfg(any(test, feature = "synthetic"))]
pub mod synthetic;
pub mod transfer;

pub use diffusion::{DiffusionError, SolverStats};
pub use dryer::{
    throat_conductances, Dryer, DryerState, DryingConstants, DryingError, PoreState, StepRecord,
};
pub use from_network::{from_pore_network, negative_void_pores};
pub use network::{
    DryingNetwork, DryingPore, DryingThroat, InvalidNetwork, Region, ThroatQuantity,
};
pub use profiles::{Profile, ProfileRecorder, Slices};
pub use transfer::{PoreSource, Transfer};
// What a two-way checkpoint rebuilds the dryer of the last network update from
// (`coupling::followed`): the same constructor as `Dryer::carry_over`.
pub(crate) use clusters::ClusterId;
pub(crate) use dryer::{PatternChoice, Progress, StartState};

#[cfg(test)]
mod tests;
