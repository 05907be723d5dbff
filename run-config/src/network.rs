//! `[network]` section: how `pnm-proc network` cuts the void space of a packing into pores and
//! throats (thesis 3.1-3.2, 3.4, 4.2; model.md sections 1-5). Lengths in metres.

use protocol::config::{require_positive, ConfigError};
use serde::{Deserialize, Serialize};

/// `[network]` settings.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    /// Build the gas-side boundary layer (BL) on top of the aggregate (thesis 3.4, 4.2).
    /// Default true.
    pub boundary_layer: bool,
    /// BL thickness delta in m. Default 2.4e-3 (thesis 4.2, small 3 x 3 x 4.5 mm aggregates);
    /// the large 8 x 8 x 12 mm aggregates use 6.5e-3.
    pub boundary_layer_thickness: f64,
    /// Packing file whose shifted copy forms the BL (thesis 4.2 uses Mono 100 for every small
    /// aggregate). Empty (default) = the main packing itself.
    pub boundary_layer_packing: String,
    /// Lower corner of the box in m. Absent (default) = the sphere extents (model.md sec. 1).
    pub box_min: Option<[f64; 3]>,
    /// Upper corner of the box in m. Absent (default) = the sphere extents. With a BL the top
    /// wall is raised to the top of the BL spheres.
    pub box_max: Option<[f64; 3]>,
    /// Radius of the six fictitious wall spheres as a multiple of the packing's y-extent.
    /// Default 5e4 (Yade's choice, model.md sec. 1).
    pub wall_radius_factor: f64,
    /// Floor of the throat length L_ij as a fraction of the mean main sphere radius; power centres
    /// of cospherical cells coincide so L can be zero (model.md sec. 2). Default 1e-3.
    pub min_throat_length_factor: f64,
    /// Tolerance of the MS-P root solve on r_ce, relative to its upper bound. Default 1e-10.
    pub entry_radius_tolerance: f64,
    /// Two-way coupling: a main sphere whose DEM centre is farther than this from its centre
    /// in the pore network moves the network (model.md section 9); closer ones stay, so the
    /// network is always the exact network of centres each within this distance of the DEM's.
    /// In m, >= 0 (0: every change moves). Default [`DEFAULT_DISPLACEMENT_THRESHOLD_M`] = 1e-9:
    /// 1e-5 of a thesis particle radius (0.1-0.4 mm) and below 1e-4 of the entry radii that
    /// set the invasion order (docs/two-way.md). Written to a config only when it differs
    /// from the default.
    #[serde(skip_serializing_if = "is_default_threshold")]
    pub displacement_threshold_m: f64,
}

/// Default of [`NetworkConfig::displacement_threshold_m`], m.
pub const DEFAULT_DISPLACEMENT_THRESHOLD_M: f64 = 1e-9;

fn is_default_threshold(v: &f64) -> bool {
    *v == DEFAULT_DISPLACEMENT_THRESHOLD_M
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            boundary_layer: true,
            boundary_layer_thickness: 2.4e-3,
            boundary_layer_packing: String::new(),
            box_min: None,
            box_max: None,
            wall_radius_factor: 5e4,
            min_throat_length_factor: 1e-3,
            entry_radius_tolerance: 1e-10,
            displacement_threshold_m: DEFAULT_DISPLACEMENT_THRESHOLD_M,
        }
    }
}

impl NetworkConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        require_positive(
            "network.boundary_layer_thickness",
            self.boundary_layer_thickness,
        )?;
        require_positive("network.wall_radius_factor", self.wall_radius_factor)?;
        require_positive(
            "network.min_throat_length_factor",
            self.min_throat_length_factor,
        )?;
        require_positive(
            "network.entry_radius_tolerance",
            self.entry_radius_tolerance,
        )?;
        if self.entry_radius_tolerance >= 0.1 {
            return Err(ConfigError::invalid(
                "network.entry_radius_tolerance",
                self.entry_radius_tolerance,
                "must be < 0.1",
            ));
        }
        if !(self.displacement_threshold_m.is_finite() && self.displacement_threshold_m >= 0.0) {
            return Err(ConfigError::invalid(
                "network.displacement_threshold_m",
                self.displacement_threshold_m,
                "must be finite and >= 0",
            ));
        }
        for (key, corner) in [
            ("network.box_min", self.box_min),
            ("network.box_max", self.box_max),
        ] {
            if let Some(c) = corner {
                if c.iter().any(|v| !v.is_finite()) {
                    return Err(ConfigError::invalid(
                        key,
                        format!("{c:?}"),
                        "must be finite",
                    ));
                }
            }
        }
        if let (Some(lo), Some(hi)) = (self.box_min, self.box_max) {
            if (0..3).any(|k| lo[k] >= hi[k]) {
                return Err(ConfigError::invalid(
                    "network.box_max",
                    format!("{hi:?}"),
                    "must exceed network.box_min on every axis",
                ));
            }
        }
        Ok(())
    }
}
