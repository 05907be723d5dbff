//! The whole run configuration of drysim's own processes: one TOML file, every section.
//!
//! The protocol's sections (`[run]`, `[coupling]`, `[processes]`, `[output]`) are defined in
//! [`protocol::config`] and re-exported here; the sections of drysim's own processes live here,
//! one module each, with their SI units and defaults (thesis Tab. 4.1 and 4.6):
//! [`PackingConfig`] (`dem-proc generate`), [`DemConfig`] (the bonded DEM), [`NetworkConfig`]
//! (the pore network) and [`DryingConfig`] (the TPNM drying).
//!
//! Every one of drysim's processes parses the whole file with [`RunConfig`], so an unknown key
//! anywhere is rejected by name no matter which process reads it.
//!
//! ```
//! use run_config::RunConfig;
//! let cfg = RunConfig::from_toml_str("[run]\nseed = 7\n").unwrap();
//! assert_eq!(cfg.run.seed, 7);
//! assert!(RunConfig::from_toml_str("[run]\nsede = 7\n").is_err());
//! ```

#![deny(missing_docs)]

mod dem;
mod drying;
mod network;
mod packing;

pub use dem::{ContactAfterBreak, DemConfig, Relaxation};
pub use drying::{
    DryingConfig, DryingMode, LinearSolver, MassExchangeArea, CELSIUS_TO_KELVIN, DEFAULT_TOLERANCE,
    MAX_PROFILE_SLICES,
};
pub use network::{NetworkConfig, DEFAULT_DISPLACEMENT_THRESHOLD_M};
pub use packing::{PackingConfig, SizeDistribution};
pub use protocol::config::{
    require_positive, ConfigError, CouplingConfig, CouplingMode, OutputConfig, ProcessCommand,
    ProcessesConfig, RunSection,
};
pub use protocol::error::InputError;

use serde::{Deserialize, Serialize};
use std::path::Path;

/// The whole configuration file. Every section is optional and has documented defaults.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// `[run]`: name and seed.
    pub run: RunSection,
    /// `[coupling]`: how the orchestrator drives the PNM/DEM exchange.
    pub coupling: CouplingConfig,
    /// `[processes]`: which executables play the PNM and DEM roles.
    pub processes: ProcessesConfig,
    /// `[packing]`: how `dem-proc generate` builds the aggregate.
    pub packing: PackingConfig,
    /// `[dem]`: bonded DEM parameters of the relaxation.
    pub dem: DemConfig,
    /// `[network]`: pore network construction.
    pub network: NetworkConfig,
    /// `[drying]`: process conditions and the drying algorithm's options.
    pub drying: DryingConfig,
    /// `[output]`: VTK frames and plots.
    pub output: OutputConfig,
}

impl RunConfig {
    /// Parses TOML text; unknown keys, wrong types and out-of-range values are errors.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        protocol::config::parse_toml(text, Self::validate)
    }

    /// Reads and validates a config file.
    pub fn read(path: &Path) -> Result<Self, ConfigError> {
        protocol::config::read_toml(path, Self::validate)
    }

    /// The configuration as TOML text (recorded in every results directory).
    pub fn to_toml_string(&self) -> String {
        // Serialising plain structs of numbers, strings and tables cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks every section's ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.run.validate()?;
        self.coupling.validate()?;
        self.processes.validate()?;
        self.packing.validate()?;
        self.dem.validate()?;
        self.network.validate()?;
        self.drying.validate()?;
        self.output.validate()?;
        Ok(())
    }
}

/// What every peer loads before it connects.
pub struct ServeInputs {
    /// The run configuration.
    pub config: RunConfig,
    /// The packing.
    pub packing: protocol::packing::Packing,
}

/// Reads and validates the config and the packing named on a peer's `serve` command line.
pub fn load_serve_inputs(args: &protocol::cli::ServeArgs) -> Result<ServeInputs, InputError> {
    let config = RunConfig::read(&args.config)?;
    let packing = protocol::packing::Packing::read(&args.packing)?;
    Ok(ServeInputs { config, packing })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip() {
        let cfg = RunConfig::default();
        let back = RunConfig::from_toml_str(&cfg.to_toml_string()).unwrap();
        assert_eq!(back, cfg);
    }

    /// The displacement threshold is written only when set (a default config's text is the
    /// one written before the key existed), read back when set, and refused when negative.
    #[test]
    fn displacement_threshold_is_written_only_when_set() {
        let text = RunConfig::default().to_toml_string();
        assert!(!text.contains("displacement_threshold_m"));
        let set = RunConfig::from_toml_str("[network]\ndisplacement_threshold_m = 0.0\n").unwrap();
        assert_eq!(set.network.displacement_threshold_m, 0.0);
        let text = set.to_toml_string();
        assert!(text.contains("displacement_threshold_m = 0.0"), "{text}");
        assert_eq!(RunConfig::from_toml_str(&text).unwrap(), set);
        assert_eq!(
            RunConfig::default().network.displacement_threshold_m,
            DEFAULT_DISPLACEMENT_THRESHOLD_M
        );
        let err = RunConfig::from_toml_str("[network]\ndisplacement_threshold_m = -1e-9\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("network.displacement_threshold_m"), "{err}");
    }

    /// Found by reading the slicing (`Slices::bottom_up` costs slices x pores): a profile of
    /// 10^12 slices was accepted and hung `pnm-proc dry`.
    #[test]
    fn profile_slices_are_bounded() {
        let at = |n: usize| RunConfig::from_toml_str(&format!("[drying]\nprofile_slices = {n}\n"));
        assert!(at(MAX_PROFILE_SLICES).is_ok());
        for n in [0, MAX_PROFILE_SLICES + 1, 1_000_000_000_000] {
            let err = at(n).unwrap_err().to_string();
            assert!(
                err.contains("drying.profile_slices") && err.contains("10000"),
                "{err}"
            );
        }
    }

    #[test]
    fn unknown_key_is_named() {
        let err = RunConfig::from_toml_str("[coupling]\nmode = \"one-way\"\nstepz = 3\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("stepz"), "{err}");
        let err = RunConfig::from_toml_str("[nonsense]\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("nonsense"), "{err}");
    }
}
