//! `[output]` section: what the processes write into the results directory besides the
//! tables (VTK frames for ParaView, PNG plots).

use super::ConfigError;
use serde::{Deserialize, Serialize};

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
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            vtk_saturation_interval: 0.1,
            vtk: true,
            plots: true,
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
        Ok(())
    }
}
