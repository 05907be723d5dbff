//! The run configuration: one TOML file read by every process of a run.
//!
//! Every process parses the whole file with the same schema, so an unknown key anywhere is
//! rejected by name no matter which process reads it. Each section lives in its own module and
//! documents its SI units and defaults (thesis Tab. 4.1 and 4.6).
//!
//! ```
//! use protocol::config::RunConfig;
//! let cfg = RunConfig::from_toml_str("[run]\nseed = 7\n").unwrap();
//! assert_eq!(cfg.run.seed, 7);
//! assert!(RunConfig::from_toml_str("[run]\nsede = 7\n").is_err());
//! ```

mod coupling;
mod dem;
mod drying;
mod network;
mod output;
mod packing;
mod processes;

pub use coupling::{CouplingConfig, CouplingMode};
pub use dem::DemConfig;
pub use drying::{DryingConfig, LinearSolver, MassExchangeArea, CELSIUS_TO_KELVIN};
pub use network::NetworkConfig;
pub use output::OutputConfig;
pub use packing::{PackingConfig, SizeDistribution};
pub use processes::{ProcessCommand, ProcessesConfig};

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {reason}")]
    Io {
        /// File path.
        path: String,
        /// OS error text.
        reason: String,
    },
    /// Not valid TOML, a wrong type, or an unknown key (the message names it).
    #[error("invalid config{}: {message}", path.as_ref().map(|p| format!(" {p}")).unwrap_or_default())]
    Parse {
        /// File path, when read from a file.
        path: Option<String>,
        /// Parser message, naming the key and line.
        message: String,
    },
    /// A value is out of its allowed range.
    #[error("invalid config value `{key}` = {value}: {reason}")]
    Invalid {
        /// Dotted key, e.g. `packing.particles`.
        key: String,
        /// The offending value as text.
        value: String,
        /// What is allowed.
        reason: String,
    },
}

impl ConfigError {
    /// Shorthand for [`ConfigError::Invalid`].
    pub fn invalid(key: &str, value: impl std::fmt::Display, reason: &str) -> Self {
        Self::Invalid {
            key: key.to_string(),
            value: value.to_string(),
            reason: reason.to_string(),
        }
    }
}

/// General settings of a run.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RunSection {
    /// Name used for the results directory and in logs.
    pub name: String,
    /// Seed of every random choice in the run (packing generation, test payloads).
    pub seed: u64,
    /// Packing file (`id,x,y,z,radius`) the coupled run starts from. Relative paths are taken
    /// from the config file's directory. Empty: the run has no packing yet.
    pub packing: String,
}

impl Default for RunSection {
    fn default() -> Self {
        Self {
            name: "run".to_string(),
            seed: 1,
            packing: String::new(),
        }
    }
}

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
        let cfg: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: None,
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads and validates a config file.
    pub fn read(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text).map_err(|e| match e {
            ConfigError::Parse { message, .. } => ConfigError::Parse {
                path: Some(path.display().to_string()),
                message,
            },
            other => other,
        })
    }

    /// The configuration as TOML text (recorded in every results directory).
    pub fn to_toml_string(&self) -> String {
        // Serialising plain structs of numbers, strings and tables cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks every section's ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.run.name.is_empty()
            || !self
                .run
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        {
            return Err(ConfigError::invalid(
                "run.name",
                format!("{:?}", self.run.name),
                "must be non-empty and use only ASCII letters, digits, '-', '_', '.'",
            ));
        }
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

/// Checks that `value` is finite and strictly positive.
pub fn require_positive(key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(key, value, "must be finite and > 0"))
    }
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
