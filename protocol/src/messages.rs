//! The messages that travel through shared memory, with their exact layout.
//!
//! Every type is `#[repr(C)]`, has only fixed-size fields, and carries an explicit iceoryx2
//! type name so peers written in other languages (C, C++, Python ctypes) match it by name, size
//! and alignment. Field order and sizes are part of [`PROTOCOL_VERSION`]; [`Hello`] is frozen
//! across versions so that a version mismatch is always reported, never a silent misread.
//!
//! ```
//! use protocol::messages::{BondBreak, BreakMode};
//! let event = BondBreak::new(7, [1, 2], BreakMode::Tension, [0.0, 0.0, 1e-3]);
//! assert_eq!(event.mode(), Some(BreakMode::Tension));
//! assert_eq!(std::mem::size_of::<BondBreak>(), 56);
//! ```

use iceoryx2::prelude::ZeroCopySend;

/// Version of the message layouts, value sets and exchange order described in PROTOCOL.md.
/// Version 3 added [`BreakMode::Unknown`] (a value-set change; no layout changed). Version 4
/// added checkpoints: [`Command::Checkpoint`], [`Hello::capabilities`] (was `reserved`, 0),
/// [`Ready::acknowledges`] (was `reserved`, 0) and the first step in `Control{Start}`; no
/// layout changed.
pub const PROTOCOL_VERSION: u32 = 4;

/// Bit of [`Hello::capabilities`]: the peer writes its state on [`Command::Checkpoint`] and
/// resumes from it with `serve --resume FILE` (PROTOCOL.md section 12).
pub const CAPABILITY_CHECKPOINT: u32 = 1;

/// Unit system tag carried in [`Hello::units`]: metres, kilograms, seconds, newtons.
pub const UNITS_SI: u32 = 0x0000_5349; // "SI"

/// Which process a [`Hello`] comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Role {
    /// The pore network process (`pnm-proc serve`).
    Pnm = 1,
    /// The DEM process (`dem-proc serve` or a replacement).
    Dem = 2,
}

impl Role {
    /// Decodes the wire value.
    pub fn from_wire(value: u32) -> Option<Self> {
        match value {
            1 => Some(Self::Pnm),
            2 => Some(Self::Dem),
            _ => None,
        }
    }

    /// The executable name used in messages to the user.
    pub fn process_name(self) -> &'static str {
        crate::services::Process::from(self).name()
    }
}

/// Coupling mode on the wire: 1 one-way, 2 two-way.
pub fn coupling_mode_to_wire(mode: crate::config::CouplingMode) -> u32 {
    match mode {
        crate::config::CouplingMode::OneWay => 1,
        crate::config::CouplingMode::TwoWay => 2,
    }
}

/// First message of each peer, sent on the `hello` service once its ports exist.
/// Layout frozen for all protocol versions.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("drysim.Hello")]
pub struct Hello {
    /// [`PROTOCOL_VERSION`] the peer implements.
    pub protocol_version: u32,
    /// [`Role`] as `u32`.
    pub role: u32,
    /// Operating-system process id of the sender.
    pub process_id: u32,
    /// Coupling mode the peer read from the config (1 one-way, 2 two-way).
    pub coupling_mode: u32,
    /// Number of particles N in the packing the peer loaded.
    pub particle_count: u64,
    /// [`crate::packing::Packing::digest`] of that packing.
    pub packing_digest: u64,
    /// DEM: number of bonds (sizes the report slice). PNM: 0.
    pub bond_count: u64,
    /// [`UNITS_SI`].
    pub units: u32,
    /// Bit set of what the peer supports beyond the exchange: [`CAPABILITY_CHECKPOINT`];
    /// 0 for a peer that supports nothing optional (protocol version 4; `reserved` before).
    pub capabilities: u32,
}

/// Commands from the orchestrator to both peers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Command {
    /// Handshake accepted; open the data services sized as given and answer [`Ready`].
    Start = 1,
    /// PNM: compute and publish coupling step `coupling_step`.
    Step = 2,
    /// End the run: release everything and exit 0.
    Stop = 3,
    /// Write your state after `coupling_step` completed steps and answer [`Ready`] with
    /// `acknowledges = 4` (only sent to peers with [`CAPABILITY_CHECKPOINT`]; version 4).
    Checkpoint = 4,
}

/// Orchestrator -> peers, on the `control` service.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("drysim.Control")]
pub struct Control {
    /// [`Command`] as `u32`.
    pub command: u32,
    /// Coupling mode accepted for the run (1 one-way, 2 two-way).
    pub coupling_mode: u32,
    /// Step the command refers to (Step), the number of steps done (Stop, Checkpoint), or the
    /// first step the run computes (Start: 0, or the checkpoint's step on a resumed run).
    pub coupling_step: u64,
    /// Accepted particle count N (Start).
    pub particle_count: u64,
    /// Accepted bond count (Start).
    pub bond_count: u64,
}

impl Control {
    /// Decodes the command.
    pub fn command(&self) -> Option<Command> {
        match self.command {
            1 => Some(Command::Start),
            2 => Some(Command::Step),
            3 => Some(Command::Stop),
            4 => Some(Command::Checkpoint),
            _ => None,
        }
    }
}

/// Peer -> orchestrator on the `ready` service after the data ports exist, and again after
/// each checkpoint the peer wrote.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("drysim.Ready")]
pub struct Ready {
    /// [`Role`] as `u32`.
    pub role: u32,
    /// The [`Command`] answered: 1 (or 0) Start, 4 Checkpoint (the state file is written
    /// and synced). Protocol version 4; `reserved` (0) before.
    pub acknowledges: u32,
}

/// User header of the `forces` service (PNM -> DEM). Payload: `[f64]` of length 3N,
/// `[fx0, fy0, fz0, fx1, ...]` in newtons, indexed by particle id.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("drysim.ForceHeader")]
pub struct ForceHeader {
    /// Coupling step, 0, 1, 2, ... without gaps.
    pub coupling_step: u64,
    /// Drying step of the PNM (pores emptied so far).
    pub drying_step: u64,
    /// Simulated drying time in seconds.
    pub time_s: f64,
    /// Network saturation S in [0, 1].
    pub saturation: f64,
    /// N; the payload has 3N values.
    pub particle_count: u64,
}

/// User header of the `positions` service (DEM -> PNM, two-way coupling only). Payload:
/// `[f64]` of length 3N, `[x0, y0, z0, x1, ...]` in metres.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("drysim.PositionHeader")]
pub struct PositionHeader {
    /// Coupling step these positions answer.
    pub coupling_step: u64,
    /// N; the payload has 3N values.
    pub particle_count: u64,
}

/// PNM -> orchestrator on `pnm-report`, once per coupling step after the forces are sent.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[repr(C)]
#[type_name("drysim.PnmReport")]
pub struct PnmReport {
    /// Coupling step reported.
    pub coupling_step: u64,
    /// Drying step (pores emptied so far).
    pub drying_step: u64,
    /// Simulated time in seconds.
    pub time_s: f64,
    /// Network saturation.
    pub saturation: f64,
    /// Total evaporation rate in kg/s.
    pub evaporation_rate: f64,
    /// Number of particles with non-zero force.
    pub loaded_particles: u64,
    /// Mean force magnitude over loaded particles (N).
    pub force_mean: f64,
    /// Standard deviation of the force magnitude (N).
    pub force_sd: f64,
    /// Largest force magnitude (N).
    pub force_max: f64,
    /// Smallest non-zero force magnitude (N).
    pub force_min: f64,
    /// 1 when this was the last step (network dry), else 0.
    pub finished: u32,
    /// Zero.
    pub reserved: u32,
}

/// User header of `dem-report` (DEM -> orchestrator). Payload: `[BondBreak]`, the bonds broken
/// during this step (length 0 ..= bond count).
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("drysim.DemReportHeader")]
pub struct DemReportHeader {
    /// Coupling step answered.
    pub coupling_step: u64,
    /// Relaxation iterations used.
    pub iterations: u64,
    /// 1 if the unbalanced force ratio fell below the tolerance, else 0.
    pub converged: u32,
    /// Zero.
    pub reserved: u32,
    /// Unbalanced force ratio xi at the end (thesis Eq. 6.10).
    pub unbalanced_force_ratio: f64,
    /// Largest |F_n| / F_n,max over intact bonds in this step.
    pub max_bond_utilisation: f64,
    /// Bonds intact after this step.
    pub intact_bonds: u64,
    /// Smallest tensile strength F_n,max among the bonds made at the start (N, strengths
    /// scaled as configured; +inf without bonds). With the largest capillary force it gives
    /// Pi = max |F_cap| / min F_n,max (model.md section 8). Added in protocol version 2.
    pub weakest_bond_strength_n: f64,
}

/// How a bond broke.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[repr(u32)]
pub enum BreakMode {
    /// Mode 1: normal stretch beyond F_n,max / k_n.
    Tension = 1,
    /// Mode 2: shear force beyond the Mohr-Coulomb limit.
    Shear = 2,
    /// The DEM cannot tell how the bond failed (its break rule does not separate the modes).
    /// Added in protocol version 3.
    Unknown = 3,
}

/// One broken bond (element of the `dem-report` payload).
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("drysim.BondBreak")]
pub struct BondBreak {
    /// Bond id (index in the DEM's bond list, 0 .. bond count).
    pub bond_id: u64,
    /// Particle ids of the bond, lower first.
    pub particles: [u64; 2],
    /// [`BreakMode`] as `u32`: 1 tension, 2 shear, 3 unknown.
    pub mode: u32,
    /// Zero.
    pub reserved: u32,
    /// Bond position (contact point) in metres.
    pub position: [f64; 3],
}

impl BondBreak {
    /// Builds an event; particle ids are stored lower first.
    pub fn new(bond_id: u64, particles: [u64; 2], mode: BreakMode, position: [f64; 3]) -> Self {
        let [a, b] = particles;
        Self {
            bond_id,
            particles: [a.min(b), a.max(b)],
            mode: mode as u32,
            reserved: 0,
            position,
        }
    }

    /// Decodes the mode.
    pub fn mode(&self) -> Option<BreakMode> {
        match self.mode {
            1 => Some(BreakMode::Tension),
            2 => Some(BreakMode::Shear),
            3 => Some(BreakMode::Unknown),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, size_of};

    /// The sizes are part of the protocol: a change here must bump PROTOCOL_VERSION and
    /// PROTOCOL.md.
    #[test]
    fn layouts_are_fixed() {
        assert_eq!((size_of::<Hello>(), align_of::<Hello>()), (48, 8));
        assert_eq!((size_of::<Control>(), align_of::<Control>()), (32, 8));
        assert_eq!(size_of::<Ready>(), 8);
        assert_eq!(size_of::<ForceHeader>(), 40);
        assert_eq!(size_of::<PositionHeader>(), 16);
        assert_eq!(size_of::<PnmReport>(), 88);
        assert_eq!(size_of::<DemReportHeader>(), 56);
        assert_eq!(size_of::<BondBreak>(), 56);
    }

    /// Every mode value round-trips; 0 (zeroed memory) and anything above 3 are refused.
    #[test]
    fn break_modes_decode_from_the_wire() {
        for mode in [BreakMode::Tension, BreakMode::Shear, BreakMode::Unknown] {
            let b = BondBreak::new(0, [1, 0], mode, [0.0; 3]);
            assert_eq!(b.mode(), Some(mode));
            assert_eq!(b.particles, [0, 1]);
        }
        for wire in [0, 4, u32::MAX] {
            let b = BondBreak {
                mode: wire,
                ..BondBreak::default()
            };
            assert_eq!(b.mode(), None, "mode {wire}");
        }
        assert_eq!(BreakMode::Unknown as u32, 3);
    }
}
