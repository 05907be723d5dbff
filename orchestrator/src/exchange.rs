//! The orchestrator's side of the exchange: hello, start, ready, step commands and the two
//! step reports, with every wait supervised (a dead child ends the wait at once).
//!
//! [`Exchange`] is the control plane, open before any peer exists; a successful
//! [`Exchange::handshake`] gives the [`Coupling`], the only thing that can run steps.

use crate::error::{RunError, Stage};
use crate::supervisor::Peer;
use output::Counters;
use protocol::handshake::{self, Accepted};
use protocol::messages::*;
use protocol::services::{Channel, Process, RunId};
use protocol::transport::{MessageReceiver, MessageSender, SliceReceiver, Transport};
use protocol::{validate, ProtocolError};
use std::time::{Duration, Instant};

/// The orchestrator's control-plane ports.
pub struct Exchange {
    transport: Transport,
    hello: MessageReceiver<Hello>,
    ready: MessageReceiver<Ready>,
    control: MessageSender<Control>,
}

/// The accepted handshake with the report ports: what the coupling loop runs on.
pub struct Coupling<'a> {
    exchange: &'a Exchange,
    pnm_report: MessageReceiver<PnmReport>,
    dem_report: SliceReceiver<BondBreak, DemReportHeader>,
    accepted: Accepted,
}

/// One completed coupling step as the two peers reported it.
pub struct StepReports {
    /// PNM report.
    pub pnm: PnmReport,
    /// DEM report header.
    pub dem: DemReportHeader,
    /// Bonds broken in this step.
    pub broken: Vec<BondBreak>,
}

/// What the run expects of both hellos besides agreeing with each other.
#[derive(Clone, Copy, Debug)]
pub struct Expected {
    /// Coupling mode on the wire, from the config.
    pub coupling_mode: u32,
    /// Digest of the run's packing file.
    pub packing_digest: u64,
    /// The first step of the run: 0, or the checkpoint's step (sent in Start).
    pub first_step: u64,
}

/// Checks both children; the first one that ended becomes a [`RunError::PeerDied`].
pub fn check_peers(peers: &mut [Peer], stage: Stage) -> Result<(), RunError> {
    for peer in peers.iter_mut() {
        if let Some(ending) = peer.poll() {
            return Err(RunError::PeerDied {
                process: peer.name,
                pid: peer.pid(),
                ending,
                stage,
                last_line: peer.last_error_line(),
            });
        }
    }
    Ok(())
}

impl Exchange {
    /// Creates the control-plane services before any peer exists, so no hello is lost.
    pub fn open(run: &RunId) -> Result<Self, RunError> {
        let err = |e| RunError::protocol(e, Stage::Startup);
        let transport = Transport::new(run, Process::Orchestrator, true).map_err(err)?;
        let hello = transport
            .message_receiver::<Hello>(Channel::Hello)
            .map_err(err)?;
        let ready = transport
            .message_receiver::<Ready>(Channel::Ready)
            .map_err(err)?;
        let control = transport
            .message_sender::<Control>(Channel::Control, &[Process::Pnm, Process::Dem])
            .map_err(err)?;
        Ok(Self {
            transport,
            hello,
            ready,
            control,
        })
    }

    /// The iceoryx2 version of the run's services, from iceoryx2 itself (`None` if it cannot
    /// be read, which only a broken shared-memory set-up would cause).
    pub fn iceoryx2_version(&self) -> Option<String> {
        self.transport.iceoryx2_version().ok()
    }

    /// Removes what iceoryx2 knows of nodes whose process died.
    pub fn cleanup_dead_nodes(&self) {
        self.transport.cleanup_dead_nodes();
    }

    /// Supervised wait: polls, checks the children, sleeps on the wake-up listener.
    fn wait<R>(
        &self,
        peers: &mut [Peer],
        stage: Stage,
        timeout: Duration,
        what: &dyn Fn() -> String,
        mut poll: impl FnMut() -> Result<Option<R>, ProtocolError>,
    ) -> Result<R, RunError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(value) = poll().map_err(|e| RunError::protocol(e, stage))? {
                return Ok(value);
            }
            check_peers(peers, stage)?;
            let now = Instant::now();
            if now >= deadline {
                return Err(RunError::protocol(
                    ProtocolError::Timeout {
                        waiting_for: what(),
                        after: timeout,
                    },
                    stage,
                ));
            }
            self.transport
                .wait((deadline - now).min(protocol::transport::WAIT_TICK))
                .map_err(|e| RunError::protocol(e, stage))?;
        }
    }

    /// Waits for both hellos, checks them against each other and against the run, opens the
    /// report services and sends Start; then waits for both Ready messages.
    pub fn handshake(
        &self,
        peers: &mut [Peer],
        timeout: Duration,
        expected: Expected,
    ) -> Result<Coupling<'_>, RunError> {
        let first_step = expected.first_step;
        let stage = Stage::Startup;
        let err = |e| RunError::protocol(e, stage);
        let mut pnm: Option<Hello> = None;
        let mut dem: Option<Hello> = None;
        let deadline = Instant::now() + timeout;
        let (pnm, dem) = loop {
            if let (Some(pnm), Some(dem)) = (pnm, dem) {
                break (pnm, dem);
            }
            let missing = || {
                let names: Vec<&str> = [(pnm.is_none(), "pnm-proc"), (dem.is_none(), "dem-proc")]
                    .iter()
                    .filter(|(m, _)| *m)
                    .map(|(_, n)| *n)
                    .collect();
                format!("the hello of {}", names.join(" and "))
            };
            let remaining = deadline.saturating_duration_since(Instant::now());
            let hello = self.wait(peers, stage, remaining, &missing, || {
                self.hello.try_receive()
            })?;
            match Role::from_wire(hello.role) {
                Some(Role::Pnm) => pnm = Some(hello),
                Some(Role::Dem) => dem = Some(hello),
                None => {
                    return Err(err(ProtocolError::UnknownRole {
                        channel: Channel::Hello.name(),
                        role: hello.role,
                    }))
                }
            }
        };
        let accepted =
            handshake::check(&pnm, &dem, expected.coupling_mode, expected.packing_digest)
                .map_err(err)?;
        // A resumed run continues only from both peers' state files: a peer without the
        // capability is refused here, before Start (it would take Start's step for its own
        // first one and refuse it, or start from the packing).
        if first_step > 0 {
            if let Some(role) = accepted.without_checkpoints() {
                return Err(RunError::NoCheckpointSupport {
                    process: role.process_name(),
                });
            }
        }
        let pnm_report = self
            .transport
            .message_receiver::<PnmReport>(Channel::PnmReport)
            .map_err(err)?;
        let dem_report = self
            .transport
            .slice_receiver::<BondBreak, DemReportHeader>(Channel::DemReport)
            .map_err(err)?;
        self.send(Command::Start, first_step, Some(&accepted))
            .map_err(err)?;
        let mut ready = [false; 2];
        while !(ready[0] && ready[1]) {
            let remaining = deadline.saturating_duration_since(Instant::now());
            let what = || "both peers to report ready".to_string();
            let r = self.wait(peers, stage, remaining, &what, || self.ready.try_receive())?;
            match Role::from_wire(r.role) {
                Some(Role::Pnm) => ready[0] = true,
                Some(Role::Dem) => ready[1] = true,
                None => {
                    return Err(err(ProtocolError::UnknownRole {
                        channel: Channel::Ready.name(),
                        role: r.role,
                    }))
                }
            }
        }
        Ok(Coupling {
            exchange: self,
            pnm_report,
            dem_report,
            accepted,
        })
    }

    /// Tells both peers to stop after `steps_done` steps (best effort: a dead peer cannot hear
    /// it).
    pub fn stop(&self, steps_done: u64, accepted: Option<&Accepted>) {
        let _ = self.send(Command::Stop, steps_done, accepted);
    }

    fn send(
        &self,
        command: Command,
        coupling_step: u64,
        accepted: Option<&Accepted>,
    ) -> Result<(), ProtocolError> {
        self.control.send(Control {
            command: command as u32,
            coupling_mode: accepted.map_or(0, |a| a.coupling_mode),
            coupling_step,
            particle_count: accepted.map_or(0, |a| a.particle_count),
            bond_count: accepted.map_or(0, |a| a.bond_count),
        })
    }
}

impl Coupling<'_> {
    /// What both peers agreed on.
    pub fn accepted(&self) -> &Accepted {
        &self.accepted
    }

    /// Asks both peers for their state after `steps` completed steps and waits until both
    /// said it is written (`Ready{acknowledges = Checkpoint}`).
    pub fn checkpoint(
        &self,
        peers: &mut [Peer],
        steps: u64,
        timeout: Duration,
    ) -> Result<(), RunError> {
        let stage = Stage::Checkpoint(steps);
        let exchange = self.exchange;
        exchange
            .send(Command::Checkpoint, steps, Some(&self.accepted))
            .map_err(|e| RunError::protocol(e, stage))?;
        let mut written = [false; 2];
        while !(written[0] && written[1]) {
            let what = || format!("both peers to write the checkpoint after {steps} steps");
            let r = exchange.wait(peers, stage, timeout, &what, || {
                exchange.ready.try_receive()
            })?;
            let slot = match Role::from_wire(r.role) {
                Some(Role::Pnm) => 0,
                Some(Role::Dem) => 1,
                None => {
                    return Err(RunError::protocol(
                        ProtocolError::UnknownRole {
                            channel: Channel::Ready.name(),
                            role: r.role,
                        },
                        stage,
                    ))
                }
            };
            if r.acknowledges != Command::Checkpoint as u32 {
                return Err(RunError::protocol(
                    ProtocolError::UnexpectedCommand {
                        expected: "Ready acknowledging Checkpoint (4)",
                        found: r.acknowledges,
                    },
                    stage,
                ));
            }
            written[slot] = true;
        }
        Ok(())
    }

    /// Runs coupling step `step`: sends Step, waits for the PNM report (stage `pnm` of
    /// `timings`) and the DEM report (stage `dem`), validates both.
    pub fn step(
        &self,
        peers: &mut [Peer],
        step: u64,
        timeout: Duration,
        timings: &mut Counters,
    ) -> Result<StepReports, RunError> {
        let stage = Stage::Step(step);
        let err = |e| RunError::protocol(e, stage);
        let exchange = self.exchange;
        let pnm = timings.time("pnm", || {
            exchange
                .send(Command::Step, step, Some(&self.accepted))
                .map_err(err)?;
            let what = || format!("the pnm-proc report of coupling step {step}");
            exchange.wait(peers, stage, timeout, &what, || {
                self.pnm_report.try_receive()
            })
        })?;
        validate::pnm_report(step, &pnm).map_err(err)?;
        let (dem, broken) = timings.time("dem", || {
            let what = || format!("the dem-proc report of coupling step {step}");
            exchange.wait(peers, stage, timeout, &what, || {
                Ok(self
                    .dem_report
                    .try_receive()?
                    .map(|s| (*s.user_header(), s.payload().to_vec())))
            })
        })?;
        let Accepted {
            particle_count,
            bond_count,
            ..
        } = self.accepted;
        validate::dem_report(step, &dem, &broken, particle_count, bond_count).map_err(err)?;
        Ok(StepReports { pnm, dem, broken })
    }
}
