//! `[output]` section: what the processes write into the results directory besides the
//! tables (VTK frames for ParaView, PNG plots).

use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Default of [`OutputConfig::checkpoint_every_s`], s.
pub const DEFAULT_CHECKPOINT_EVERY_S: f64 = 600.0;

/// `[output]` settings.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// Saturation decrement between VTK frames (particles with forces, pores with saturation,
    /// bonds). Frames are written at the first coupling step, at the first step at or below
    /// each multiple of this value, and at S = 0. Default 0.1 (12 frames); 0 writes every
    /// coupling step; frames can be switched off with `vtk = false`.
    pub vtk_saturation_interval: f64,
    /// Write VTK frames at all. Default true.
    pub vtk: bool,
    /// Write the PNG plots at the end of the run. Default true.
    pub plots: bool,
    /// Checkpoint the run every this many coupling steps (docs/restart.md); 0 = not by step
    /// count. Default 0.
    pub checkpoint_every_steps: u64,
    /// Checkpoint the run at the first coupling-step boundary at least this many seconds
    /// (wall clock) after the previous checkpoint or the start; 0 = not by time. Default 600 s
    /// (a checkpoint of Mono 1600 costs well under a second: docs/performance.md).
    pub checkpoint_every_s: f64,
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            vtk_saturation_interval: 0.1,
            vtk: true,
            plots: true,
            checkpoint_every_steps: 0,
            checkpoint_every_s: DEFAULT_CHECKPOINT_EVERY_S,
        }
    }
}

impl OutputConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let v = self.vtk_saturation_interval;
        if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
            return Err(ConfigError::invalid(
                "output.vtk_saturation_interval",
                v,
                "must be in [0, 1]",
            ));
        }
        let c = self.checkpoint_every_s;
        if !(c.is_finite() && c >= 0.0) {
            return Err(ConfigError::invalid(
                "output.checkpoint_every_s",
                c,
                "must be finite and >= 0 (0 = off)",
            ));
        }
        Ok(())
    }
}
