//! Names and sizes of the iceoryx2 services of one run.
//!
//! Every resource of a run lives under its own iceoryx2 prefix `ds_<run id>_`, so concurrent
//! runs (and parallel tests) never see each other and a run's leftovers can be found by name.
//! Service sizes are fixed here, once, and every process opens the services with exactly these
//! values (iceoryx2 refuses a port whose requested sizes exceed the service's).
//!
//! ```
//! use protocol::services::RunId;
//! let run = RunId::new("mono100-42").unwrap();
//! assert_eq!(run.prefix(), "ds_mono100-42_");
//! assert!(RunId::new("no spaces").is_err());
//! ```

use crate::error::ProtocolError;
use iceoryx2::config::Config;
use iceoryx2::prelude::*;

/// Longest run id accepted (keeps file names short).
pub const MAX_RUN_ID_LEN: usize = 40;

/// The identifier of one coupled run; all its service names derive from it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunId(String);

impl RunId {
    /// Accepts 1..=40 ASCII letters, digits, '-' and '_'.
    pub fn new(id: &str) -> Result<Self, ProtocolError> {
        let ok = !id.is_empty()
            && id.len() <= MAX_RUN_ID_LEN
            && id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if ok {
            Ok(Self(id.to_string()))
        } else {
            Err(ProtocolError::InvalidRunId(id.to_string()))
        }
    }

    /// The run id text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// iceoryx2 file prefix of this run: every file in /dev/shm and in the iceoryx2 root
    /// directory that belongs to the run starts with it.
    pub fn prefix(&self) -> String {
        format!("ds_{}_", self.0)
    }

    /// iceoryx2 configuration of this run: default settings with the run's prefix.
    pub fn iceoryx_config(&self) -> Result<Config, ProtocolError> {
        let mut config = Config::default();
        config.global.prefix = FileName::new(self.prefix().as_bytes())
            .map_err(|e| ProtocolError::transport(format!("prefix for run {}", self.0), e))?;
        Ok(config)
    }

    /// Full service name of `channel` in this run.
    pub fn service_name(&self, channel: Channel) -> Result<ServiceName, ProtocolError> {
        let name = format!("drysim/{}/{}", self.0, channel.name());
        ServiceName::new(&name)
            .map_err(|e| ProtocolError::transport(format!("service name {name}"), e))
    }

    /// Name of the wake-up event service of `role`'s process.
    pub fn wake_name(&self, process: Process) -> Result<ServiceName, ProtocolError> {
        let name = format!("drysim/{}/wake/{}", self.0, process.name());
        ServiceName::new(&name)
            .map_err(|e| ProtocolError::transport(format!("service name {name}"), e))
    }
}

/// The three processes of a run; each owns one wake-up event service that the others notify
/// after they publish something for it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Process {
    /// The orchestrator.
    Orchestrator,
    /// The pore network process.
    Pnm,
    /// The DEM process.
    Dem,
}

impl From<crate::messages::Role> for Process {
    /// The process that plays `role`.
    fn from(role: crate::messages::Role) -> Self {
        match role {
            crate::messages::Role::Pnm => Self::Pnm,
            crate::messages::Role::Dem => Self::Dem,
        }
    }
}

impl Process {
    /// Name used in service names and messages.
    pub fn name(self) -> &'static str {
        match self {
            Self::Orchestrator => "orchestrator",
            Self::Pnm => "pnm-proc",
            Self::Dem => "dem-proc",
        }
    }
}

/// The publish-subscribe channels of a run, with their fixed sizes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    /// Peers -> orchestrator: [`crate::messages::Hello`].
    Hello,
    /// Orchestrator -> peers: [`crate::messages::Control`].
    Control,
    /// Peers -> orchestrator: [`crate::messages::Ready`].
    Ready,
    /// PNM -> DEM: [`crate::messages::ForceHeader`] + `[f64]` (3N).
    Forces,
    /// DEM -> PNM: [`crate::messages::PositionHeader`] + `[f64]` (3N), two-way only.
    Positions,
    /// PNM -> orchestrator: [`crate::messages::PnmReport`].
    PnmReport,
    /// DEM -> orchestrator: [`crate::messages::DemReportHeader`] + `[BondBreak]`.
    DemReport,
}

/// Sizes of one publish-subscribe service (see PROTOCOL.md, "Service sizes").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChannelSizes {
    /// Publishers allowed.
    pub max_publishers: usize,
    /// Subscribers allowed.
    pub max_subscribers: usize,
    /// Samples a subscriber can queue.
    pub subscriber_buffer: usize,
    /// Samples a subscriber can hold at once.
    pub subscriber_borrowed: usize,
    /// Samples a publisher can loan at once.
    pub publisher_loans: usize,
    /// Nodes that may open the service.
    pub max_nodes: usize,
}

impl Channel {
    /// Last element of the service name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Hello => "hello",
            Self::Control => "control",
            Self::Ready => "ready",
            Self::Forces => "forces",
            Self::Positions => "positions",
            Self::PnmReport => "pnm-report",
            Self::DemReport => "dem-report",
        }
    }

    /// The fixed sizes. The exchange is lock-step (a step's data is consumed before the next is
    /// sent), so the big payloads need one queued sample; a publisher's segment then holds
    /// subscribers x (buffer + borrowed) + loans = 3 samples.
    pub fn sizes(self) -> ChannelSizes {
        let (max_publishers, max_subscribers, subscriber_buffer) = match self {
            Self::Hello | Self::Ready => (2, 1, 2),
            Self::Control => (1, 2, 2),
            Self::Forces | Self::Positions => (1, 1, 1),
            Self::PnmReport | Self::DemReport => (1, 1, 2),
        };
        ChannelSizes {
            max_publishers,
            max_subscribers,
            subscriber_buffer,
            subscriber_borrowed: 1,
            publisher_loans: 1,
            max_nodes: 4,
        }
    }
}

/// Sizes of the wake-up event services.
pub mod wake {
    /// Notifiers per wake service (the two other processes, plus slack for a restart).
    pub const MAX_NOTIFIERS: usize = 4;
    /// One listener: the owning process.
    pub const MAX_LISTENERS: usize = 1;
    /// Nodes that may open a wake service.
    pub const MAX_NODES: usize = 4;
    /// Largest event id used.
    pub const EVENT_ID_MAX: usize = 8;
}
