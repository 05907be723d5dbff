//! The orchestrator's side of the exchange: hello, start, ready, step commands and the two
//! step reports, with every wait supervised (a dead child ends the wait at once).

use crate::error::{RunError, Stage};
use crate::supervisor::Peer;
use protocol::handshake::{self, Accepted};
use protocol::messages::*;
use protocol::services::{Channel, Process, RunId};
use protocol::transport::{MessageReceiver, MessageSender, SliceReceiver, Transport};
use protocol::{validate, ProtocolError};
use std::time::{Duration, Instant};

/// The orchestrator's ports.
pub struct Exchange {
    transport: Transport,
    hello: MessageReceiver<Hello>,
    ready: MessageReceiver<Ready>,
    control: MessageSender<Control>,
    pnm_report: Option<MessageReceiver<PnmReport>>,
    dem_report: Option<SliceReceiver<BondBreak, DemReportHeader>>,
    accepted: Option<Accepted>,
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
            pnm_report: None,
            dem_report: None,
            accepted: None,
        })
    }

    /// The transport (for cleanup of dead nodes).
    pub fn transport(&self) -> &Transport {
        &self.transport
    }

    /// Supervised wait: polls, checks the children, sleeps on the wake-up listener.
    fn wait<R>(
        &self,
        peers: &mut [Peer],
        stage: Stage,
        timeout: Duration,
        what: &dyn Fn() -> String,
        mut poll: impl FnMut(&Self) -> Result<Option<R>, ProtocolError>,
    ) -> Result<R, RunError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(value) = poll(self).map_err(|e| RunError::protocol(e, stage))? {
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

    /// Waits for both hellos, checks them against each other, the run's packing and mode,
    /// opens the report services and sends Start; then waits for both Ready messages.
    pub fn handshake(
        &mut self,
        peers: &mut [Peer],
        timeout: Duration,
        coupling_mode: u32,
        packing_digest: u64,
    ) -> Result<Accepted, RunError> {
        let stage = Stage::Startup;
        let mut pnm: Option<Hello> = None;
        let mut dem: Option<Hello> = None;
        let deadline = Instant::now() + timeout;
        while pnm.is_none() || dem.is_none() {
            let missing = || {
                let names: Vec<&str> = [(pnm.is_none(), "pnm-proc"), (dem.is_none(), "dem-proc")]
                    .iter()
                    .filter(|(m, _)| *m)
                    .map(|(_, n)| *n)
                    .collect();
                format!("the hello of {}", names.join(" and "))
            };
            let remaining = deadline.saturating_duration_since(Instant::now());
            let hello = self.wait(peers, stage, remaining, &missing, |x| x.hello.try_receive())?;
            match Role::from_wire(hello.role) {
                Some(Role::Pnm) => pnm = Some(hello),
                Some(Role::Dem) => dem = Some(hello),
                None => {
                    return Err(RunError::protocol(
                        ProtocolError::Unexpected(format!(
                            "hello with unknown role {}",
                            hello.role
                        )),
                        stage,
                    ))
                }
            }
        }
        let (Some(pnm), Some(dem)) = (pnm, dem) else {
            unreachable!("loop ends only when both hellos are in")
        };
        let accepted = handshake::check(&pnm, &dem, coupling_mode)
            .map_err(|e| RunError::protocol(e, stage))?;
        if pnm.packing_digest != packing_digest {
            return Err(RunError::protocol(
                ProtocolError::Unexpected(format!(
                    "pnm-proc and dem-proc loaded packing {:#018x}, the run's packing file is {packing_digest:#018x}",
                    pnm.packing_digest
                )),
                stage,
            ));
        }
        let err = |e| RunError::protocol(e, stage);
        self.pnm_report = Some(
            self.transport
                .message_receiver::<PnmReport>(Channel::PnmReport)
                .map_err(err)?,
        );
        self.dem_report = Some(
            self.transport
                .slice_receiver::<BondBreak, DemReportHeader>(Channel::DemReport)
                .map_err(err)?,
        );
        self.control
            .send(Control {
                command: Command::Start as u32,
                coupling_mode,
                coupling_step: 0,
                particle_count: accepted.particle_count,
                bond_count: accepted.bond_count,
            })
            .map_err(err)?;
        let mut ready = [false; 2];
        while !(ready[0] && ready[1]) {
            let remaining = deadline.saturating_duration_since(Instant::now());
            let what = || "both peers to report ready".to_string();
            let r = self.wait(peers, stage, remaining, &what, |x| x.ready.try_receive())?;
            match Role::from_wire(r.role) {
                Some(Role::Pnm) => ready[0] = true,
                Some(Role::Dem) => ready[1] = true,
                None => {}
            }
        }
        self.accepted = Some(accepted);
        Ok(accepted)
    }

    /// Runs coupling step `step`: sends Step, waits for the PNM report and the DEM report,
    /// validates both. Returns the reports and the time spent waiting for each peer.
    pub fn step(
        &mut self,
        peers: &mut [Peer],
        step: u64,
        timeout: Duration,
    ) -> Result<(StepReports, Duration, Duration), RunError> {
        let stage = Stage::Step(step);
        let err = |e| RunError::protocol(e, stage);
        let accepted = self
            .accepted
            .ok_or_else(|| err(ProtocolError::Unexpected("step before handshake".into())))?;
        let started = Instant::now();
        self.control
            .send(Control {
                command: Command::Step as u32,
                coupling_mode: accepted.coupling_mode,
                coupling_step: step,
                particle_count: accepted.particle_count,
                bond_count: accepted.bond_count,
            })
            .map_err(err)?;
        let what = || format!("the pnm-proc report of coupling step {step}");
        let pnm = self.wait(peers, stage, timeout, &what, |x| match &x.pnm_report {
            Some(r) => r.try_receive(),
            None => Ok(None),
        })?;
        validate::step("pnm-report", pnm.coupling_step, step).map_err(err)?;
        let pnm_done = Instant::now();
        let what = || format!("the dem-proc report of coupling step {step}");
        let (dem, broken) = self.wait(peers, stage, timeout, &what, |x| {
            let Some(r) = &x.dem_report else {
                return Ok(None);
            };
            Ok(r.try_receive()?
                .map(|s| (*s.user_header(), s.payload().to_vec())))
        })?;
        validate::step("dem-report", dem.coupling_step, step).map_err(err)?;
        for b in &broken {
            // Modes 1, 2 and 3 (unknown, for a DEM whose break rule cannot tell) are valid.
            let bad = b.mode().is_none()
                || b.particles.iter().any(|&p| p >= accepted.particle_count)
                || b.bond_id >= accepted.bond_count
                || b.position.iter().any(|v| !v.is_finite());
            if bad {
                return Err(err(ProtocolError::Unexpected(format!(
                    "dem-proc reported an invalid broken bond in coupling step {step}: {b:?}"
                ))));
            }
        }
        let dem_done = Instant::now();
        Ok((
            StepReports { pnm, dem, broken },
            pnm_done - started,
            dem_done - pnm_done,
        ))
    }

    /// Tells both peers to stop (best effort: a dead peer cannot hear it).
    pub fn stop(&self, steps_done: u64) {
        let _ = self.control.send(Control {
            command: Command::Stop as u32,
            coupling_mode: self.accepted.map(|a| a.coupling_mode).unwrap_or(0),
            coupling_step: steps_done,
            particle_count: self.accepted.map(|a| a.particle_count).unwrap_or(0),
            bond_count: self.accepted.map(|a| a.bond_count).unwrap_or(0),
        });
    }
}
