//! `[coupling]` section: how the orchestrator drives the exchange between the two processes.

use super::{require_positive, ConfigError};
use serde::{Deserialize, Serialize};

/// Whether DEM positions flow back into the pore network.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum CouplingMode {
    /// Forces PNM -> DEM, reports DEM -> orchestrator; positions do not change the network.
    #[default]
    OneWay,
    /// As one-way, and DEM positions go back to the PNM before its next step.
    TwoWay,
}

/// `[coupling]` settings.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct CouplingConfig {
    /// `"one-way"` (default) or `"two-way"`.
    pub mode: CouplingMode,
    /// Upper bound on the number of coupling steps (the PNM may finish earlier).
    pub max_steps: u64,
    /// Seconds a peer may take to start, say hello and get ready. Default 30 s.
    pub startup_timeout_s: f64,
    /// Seconds either peer may stay silent within one coupling step before the run is stopped.
    /// Default 60 s. The first step, in which the DEM relaxes the first load in
    /// `[dem] first_load_increments` increments, gets that many times this. (A peer waiting for
    /// the other gives up by itself after 4 step timeouts: in two-way runs a first-load ramp
    /// longer than that needs a larger value.)
    pub step_timeout_s: f64,
    /// Seconds a peer gets to exit after the stop command before it is killed. Default 5 s.
    pub shutdown_timeout_s: f64,
    /// Saturation decrement between coupling steps. 0 (default) couples after every drying
    /// step (one emptied pore); 0.01 lets the PNM empty pores until the saturation has dropped
    /// by at least 0.01 since the last coupling step, so the DEM relaxes about 100 times.
    pub saturation_interval: f64,
}

impl Default for CouplingConfig {
    fn default() -> Self {
        Self {
            mode: CouplingMode::OneWay,
            max_steps: 1_000_000,
            startup_timeout_s: 30.0,
            step_timeout_s: 60.0,
            shutdown_timeout_s: 5.0,
            saturation_interval: 0.0,
        }
    }
}

impl CouplingConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        require_positive("coupling.startup_timeout_s", self.startup_timeout_s)?;
        require_positive("coupling.step_timeout_s", self.step_timeout_s)?;
        require_positive("coupling.shutdown_timeout_s", self.shutdown_timeout_s)?;
        if !(self.saturation_interval.is_finite() && (0.0..1.0).contains(&self.saturation_interval))
        {
            return Err(ConfigError::invalid(
                "coupling.saturation_interval",
                self.saturation_interval,
                "must be in [0, 1): 0 couples after every drying step",
            ));
        }
        Ok(())
    }
}
