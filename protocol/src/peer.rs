//! The peer side of the exchange, for Rust peers: [`PnmPeer`] and [`DemPeer`].
//!
//! Both do the handshake of PROTOCOL.md in `connect`, then expose one call per message. Every
//! received payload is validated (step order, header, length, finiteness) before it is handed
//! out, so a peer never computes with a malformed message.
//!
//! ```no_run
//! use protocol::messages::DemReportHeader;
//! use protocol::peer::{DemEvent, DemPeer, PeerSetup};
//!
//! fn serve(setup: PeerSetup) -> Result<(), protocol::ProtocolError> {
//!     let mut dem = DemPeer::connect(setup)?;
//!     while let DemEvent::Forces(forces) = dem.next_forces()? {
//!         let step = forces.header().coupling_step;
//!         // ... relax under forces.values() ...
//!         drop(forces);
//!         dem.send_report(DemReportHeader { coupling_step: step, ..Default::default() }, &[])?;
//!     }
//!     Ok(())
//! }
//! ```

use crate::config::CouplingMode;
use crate::error::ProtocolError;
use crate::messages::*;
use crate::services::{Channel, Process, RunId};
use crate::transport::{
    MessageReceiver, MessageSender, SliceReceiver, SliceSample, SliceSender, Transport,
};
use crate::validate;
use std::time::Duration;

/// What a peer needs to connect.
#[derive(Clone, Debug)]
pub struct PeerSetup {
    /// The run to join.
    pub run: RunId,
    /// Particle count of the loaded packing.
    pub particle_count: u64,
    /// [`crate::packing::Packing::digest`] of the loaded packing.
    pub packing_digest: u64,
    /// Bonds of the DEM (0 for the PNM).
    pub bond_count: u64,
    /// Coupling mode read from the config.
    pub coupling_mode: CouplingMode,
    /// How long to wait for the orchestrator's Start.
    pub startup_timeout: Duration,
    /// How long to wait for any single message once running.
    pub idle_timeout: Duration,
    /// How long the PNM waits for a message while the DEM computes coupling step 0, which the
    /// orchestrator allows `[dem] first_load_increments` step timeouts (the first load is
    /// raised in that many relaxed increments, docs/dem.md "The first load"); set by
    /// [`PeerSetup::with_first_step_timeouts`], [`PeerSetup::idle_timeout`] otherwise.
    pub first_step_idle_timeout: Duration,
    /// [`Hello::capabilities`]: [`CAPABILITY_CHECKPOINT`] for a peer that writes its state on
    /// [`Command::Checkpoint`].
    pub capabilities: u32,
    /// The first coupling step this peer computes: 0, or the step of the checkpoint it
    /// resumed from (checked against `Control{Start}.coupling_step`).
    pub first_step: u64,
}

impl PeerSetup {
    /// This setup with the wait of [`PeerSetup::first_step_idle_timeout`] set to `timeouts`
    /// times [`PeerSetup::idle_timeout`] (at least one), as the orchestrator gives step 0
    /// `[dem] first_load_increments` step timeouts: a PNM that waited only the idle timeout
    /// gave up while the DEM was still relaxing a slow first load.
    pub fn with_first_step_timeouts(mut self, timeouts: u32) -> Self {
        self.first_step_idle_timeout = self.idle_timeout * timeouts.max(1);
        self
    }

    /// The [`Hello`] a peer of `role` with this setup announces (this process's pid,
    /// [`PROTOCOL_VERSION`], SI units).
    pub fn hello(&self, role: Role) -> Hello {
        Hello {
            protocol_version: PROTOCOL_VERSION,
            role: role as u32,
            process_id: std::process::id(),
            coupling_mode: coupling_mode_to_wire(self.coupling_mode),
            particle_count: self.particle_count,
            packing_digest: self.packing_digest,
            bond_count: self.bond_count,
            units: UNITS_SI,
            capabilities: self.capabilities,
        }
    }
}

/// The part common to both peers: node, hello, control and ready.
struct Link {
    transport: Transport,
    control: MessageReceiver<Control>,
    // Senders stay alive for the whole run: dropping a publisher discards its unread samples.
    _hello: MessageSender<Hello>,
    ready: Option<MessageSender<Ready>>,
    setup: PeerSetup,
    accepted: Control,
    parent: u32,
}

impl Link {
    fn connect(setup: PeerSetup, role: Role) -> Result<Self, ProtocolError> {
        let transport = Transport::new(&setup.run, Process::from(role), true)?;
        let parent = std::os::unix::process::parent_id();
        let control = transport.message_receiver::<Control>(Channel::Control)?;
        let hello = transport.message_sender::<Hello>(Channel::Hello, &[Process::Orchestrator])?;
        hello.send(setup.hello(role))?;
        let mut link = Self {
            transport,
            control,
            _hello: hello,
            ready: None,
            setup,
            accepted: Control::default(),
            parent,
        };
        let start = link.next_control(link.setup.startup_timeout, "the orchestrator's Start")?;
        // The PNM does not size anything by the DEM's bond count.
        let bonds = (role == Role::Dem).then_some(link.setup.bond_count);
        let setup = &link.setup;
        let mode = coupling_mode_to_wire(setup.coupling_mode);
        validate::start(&start, setup.particle_count, mode, bonds, setup.first_step)?;
        link.accepted = start;
        Ok(link)
    }

    fn alive(&self) -> Result<(), ProtocolError> {
        if std::os::unix::process::parent_id() != self.parent {
            Err(ProtocolError::OrchestratorGone)
        } else {
            Ok(())
        }
    }

    fn next_control(&self, timeout: Duration, what: &str) -> Result<Control, ProtocolError> {
        self.transport.wait_for(
            &|| what.to_string(),
            timeout,
            || self.control.try_receive(),
            || self.alive(),
        )
    }

    fn ready(&mut self, role: Role) -> Result<(), ProtocolError> {
        let ready = self
            .transport
            .message_sender::<Ready>(Channel::Ready, &[Process::Orchestrator])?;
        ready.send(Ready {
            role: role as u32,
            acknowledges: Command::Start as u32,
        })?;
        self.ready = Some(ready);
        Ok(())
    }

    /// Answers a Checkpoint command: the state file is written.
    fn checkpoint_written(&self, role: Role) -> Result<(), ProtocolError> {
        let Some(ready) = &self.ready else {
            return Err(ProtocolError::OutOfTurn("checkpoint answered before Ready"));
        };
        ready.send(Ready {
            role: role as u32,
            acknowledges: Command::Checkpoint as u32,
        })
    }

    fn particles(&self) -> u64 {
        self.accepted.particle_count
    }

    fn two_way(&self) -> bool {
        self.accepted.coupling_mode == coupling_mode_to_wire(CouplingMode::TwoWay)
    }
}

/// A command for the PNM.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PnmCommand {
    /// Compute and send coupling step `n`.
    Step(u64),
    /// Write the state after `n` completed steps, then [`PnmPeer::checkpoint_written`].
    Checkpoint(u64),
    /// End the run.
    Stop,
}

/// Validated vector payload (forces or positions), read in place from shared memory.
pub struct Vectors<H: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static> {
    sample: SliceSample<f64, H>,
}

impl<H: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static> Vectors<H> {
    /// The header.
    pub fn header(&self) -> &H {
        self.sample.user_header()
    }

    /// The 3N values `[x0, y0, z0, x1, ...]`.
    pub fn values(&self) -> &[f64] {
        self.sample.payload()
    }
}

/// The PNM side of a run.
pub struct PnmPeer {
    link: Link,
    forces: SliceSender<f64, ForceHeader>,
    report: MessageSender<PnmReport>,
    positions: Option<SliceReceiver<f64, PositionHeader>>,
    next_step: u64,
}

impl PnmPeer {
    /// Says hello, waits for Start, opens the data services and says ready.
    pub fn connect(setup: PeerSetup) -> Result<Self, ProtocolError> {
        let mut link = Link::connect(setup, Role::Pnm)?;
        let values = link.particles() as usize * 3;
        let t = &link.transport;
        let forces =
            t.slice_sender::<f64, ForceHeader>(Channel::Forces, values, &[Process::Dem])?;
        let report = t.message_sender::<PnmReport>(Channel::PnmReport, &[Process::Orchestrator])?;
        let positions = if link.two_way() {
            Some(t.slice_receiver::<f64, PositionHeader>(Channel::Positions)?)
        } else {
            None
        };
        link.ready(Role::Pnm)?;
        let next_step = link.setup.first_step;
        Ok(Self {
            link,
            forces,
            report,
            positions,
            next_step,
        })
    }

    /// Particle count N accepted for the run.
    pub fn particle_count(&self) -> u64 {
        self.link.particles()
    }

    /// Whether positions come back (two-way coupling).
    pub fn two_way(&self) -> bool {
        self.positions.is_some()
    }

    /// How long to wait while the DEM computes coupling step `dem_step`.
    fn timeout_during(&self, dem_step: u64) -> Duration {
        if dem_step == 0 {
            self.link.setup.first_step_idle_timeout
        } else {
            self.link.setup.idle_timeout
        }
    }

    /// Waits for the next command; Step numbers are checked to run 0, 1, 2, ...
    pub fn next_command(&mut self) -> Result<PnmCommand, ProtocolError> {
        // The command of step k comes once the DEM has answered step k - 1.
        let timeout = match self.next_step.checked_sub(1) {
            Some(dem_step) => self.timeout_during(dem_step),
            None => self.link.setup.idle_timeout,
        };
        let control = self
            .link
            .next_control(timeout, "the orchestrator's next command")?;
        validate::pnm_command(&control, self.next_step)
    }

    /// Tells the orchestrator that the state of the checkpoint asked for is written and
    /// synced.
    pub fn checkpoint_written(&self) -> Result<(), ProtocolError> {
        self.link.checkpoint_written(Role::Pnm)
    }

    /// Two-way only: the DEM positions answering the previous coupling step.
    pub fn receive_positions(&mut self) -> Result<Vectors<PositionHeader>, ProtocolError> {
        let Some(receiver) = &self.positions else {
            return Err(ProtocolError::OutOfTurn(
                "positions requested in one-way coupling",
            ));
        };
        let expected = self
            .next_step
            .checked_sub(1)
            .ok_or(ProtocolError::OutOfTurn(
                "positions requested before the first step",
            ))?;
        let n = self.link.particles();
        let sample = self.link.transport.wait_for(
            &|| format!("dem-proc positions of coupling step {expected}"),
            self.timeout_during(expected),
            || receiver.try_receive(),
            || self.link.alive(),
        )?;
        let header = *sample.user_header();
        let wire = (header.coupling_step, header.particle_count);
        validate::vector_message("positions", expected, n, wire, sample.payload())?;
        Ok(Vectors { sample })
    }

    /// Sends the forces of the current step: `forces` = `[fx0, fy0, fz0, fx1, ...]` in newtons,
    /// copied once into shared memory. The DEM refuses any length but 3N (PROTOCOL.md section
    /// 6), so a wrong length is reported by the receiver, as any peer's would be.
    pub fn send_forces(
        &mut self,
        drying_step: u64,
        time_s: f64,
        saturation: f64,
        forces: &[f64],
    ) -> Result<(), ProtocolError> {
        let header = ForceHeader {
            coupling_step: self.next_step,
            drying_step,
            time_s,
            saturation,
            particle_count: self.link.particles(),
        };
        self.forces.send_slice(header, forces)
    }

    /// Sends the step report to the orchestrator and moves on to the next step.
    pub fn send_report(&mut self, report: PnmReport) -> Result<(), ProtocolError> {
        self.report.send(PnmReport {
            coupling_step: self.next_step,
            ..report
        })?;
        self.next_step += 1;
        Ok(())
    }
}

/// What the DEM gets next.
pub enum DemEvent {
    /// Forces of the next coupling step, validated.
    Forces(Vectors<ForceHeader>),
    /// Write the state after `n` completed steps, then [`DemPeer::checkpoint_written`].
    Checkpoint(u64),
    /// End of the run.
    Stop,
}

/// The DEM side of a run.
pub struct DemPeer {
    link: Link,
    forces: SliceReceiver<f64, ForceHeader>,
    positions: Option<SliceSender<f64, PositionHeader>>,
    report: SliceSender<BondBreak, DemReportHeader>,
    next_step: u64,
}

impl DemPeer {
    /// Says hello, waits for Start, opens the data services and says ready.
    pub fn connect(setup: PeerSetup) -> Result<Self, ProtocolError> {
        let mut link = Link::connect(setup, Role::Dem)?;
        let values = link.particles() as usize * 3;
        let bonds = link.accepted.bond_count as usize;
        let t = &link.transport;
        let forces = t.slice_receiver::<f64, ForceHeader>(Channel::Forces)?;
        let positions = if link.two_way() {
            Some(t.slice_sender::<f64, PositionHeader>(
                Channel::Positions,
                values,
                &[Process::Pnm],
            )?)
        } else {
            None
        };
        let report = t.slice_sender::<BondBreak, DemReportHeader>(
            Channel::DemReport,
            bonds,
            &[Process::Orchestrator],
        )?;
        link.ready(Role::Dem)?;
        let next_step = link.setup.first_step;
        Ok(Self {
            link,
            forces,
            positions,
            report,
            next_step,
        })
    }

    /// Particle count N accepted for the run.
    pub fn particle_count(&self) -> u64 {
        self.link.particles()
    }

    /// Whether positions must be sent back (two-way coupling).
    pub fn two_way(&self) -> bool {
        self.positions.is_some()
    }

    /// Waits for the next forces (validated) or the Stop command.
    pub fn next_forces(&mut self) -> Result<DemEvent, ProtocolError> {
        let n = self.link.particles();
        let expected = self.next_step;
        let link = &self.link;
        let forces = &self.forces;
        let event = link.transport.wait_for(
            &|| format!("pnm-proc forces of coupling step {expected}"),
            link.setup.idle_timeout,
            || {
                if let Some(sample) = forces.try_receive()? {
                    return Ok(Some(DemEvent::Forces(Vectors { sample })));
                }
                // Step commands are for the PNM; only Stop and Checkpoint matter here.
                while let Some(control) = link.control.try_receive()? {
                    match control.command() {
                        Some(Command::Stop) => return Ok(Some(DemEvent::Stop)),
                        Some(Command::Checkpoint) => {
                            validate::step("control", control.coupling_step, expected)?;
                            return Ok(Some(DemEvent::Checkpoint(control.coupling_step)));
                        }
                        _ => {}
                    }
                }
                Ok(None)
            },
            || link.alive(),
        )?;
        if let DemEvent::Forces(forces) = &event {
            let header = *forces.header();
            let wire = (header.coupling_step, header.particle_count);
            validate::vector_message("forces", expected, n, wire, forces.values())?;
        }
        Ok(event)
    }

    /// Tells the orchestrator that the state of the checkpoint asked for is written and
    /// synced.
    pub fn checkpoint_written(&self) -> Result<(), ProtocolError> {
        self.link.checkpoint_written(Role::Dem)
    }

    /// Two-way only: sends the positions after relaxation, `[x0, y0, z0, x1, ...]` in metres
    /// (3N values), copied once into shared memory.
    pub fn send_positions(&mut self, positions: &[f64]) -> Result<(), ProtocolError> {
        let Some(sender) = &self.positions else {
            return Err(ProtocolError::OutOfTurn(
                "positions sent in one-way coupling",
            ));
        };
        let header = PositionHeader {
            coupling_step: self.next_step,
            particle_count: self.link.particles(),
        };
        sender.send_slice(header, positions)
    }

    /// Sends the step report with the bonds broken in this step, and moves on.
    pub fn send_report(
        &mut self,
        header: DemReportHeader,
        broken: &[BondBreak],
    ) -> Result<(), ProtocolError> {
        self.report.send_slice(
            DemReportHeader {
                coupling_step: self.next_step,
                ..header
            },
            broken,
        )?;
        self.next_step += 1;
        Ok(())
    }
}
