//! The sections of the run configuration that the protocol defines: what every peer reads
//! (`[coupling]`, `[output]`) and what the orchestrator reads to start the peers (`[run]`,
//! `[processes]`).
//!
//! A run has one TOML file. Its other sections (`[packing]`, `[dem]`, `[network]`, `[drying]`)
//! belong to drysim's own processes and are defined in the `run-config` crate; a DEM of your
//! own reads [`PeerConfig`], which takes the protocol's sections and ignores the rest.
//!
//! ```
//! use protocol::config::PeerConfig;
//! let cfg = PeerConfig::from_toml_str("[coupling]\nmode = \"two-way\"\n[dem]\nanything = 1\n").unwrap();
//! assert_eq!(cfg.coupling.mode, protocol::config::CouplingMode::TwoWay);
//! assert!(PeerConfig::from_toml_str("[coupling]\nmdoe = \"two-way\"\n").is_err());
//! ```

mod coupling;
mod output;
mod processes;

pub use coupling::{CouplingConfig, CouplingMode};
pub use output::{OutputConfig, DEFAULT_CHECKPOINT_EVERY_S};
pub use processes::{ProcessCommand, ProcessesConfig};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Io {
        /// File path.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Not valid TOML, a wrong type, or an unknown key (the parser's message names it).
    #[error("invalid config{}: {source}", path.as_ref().map(|p| format!(" {p}")).unwrap_or_default())]
    Parse {
        /// File path, when read from a file.
        path: Option<String>,
        /// The parser's error, naming the key and line.
        #[source]
        source: Box<toml::de::Error>,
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

/// Checks that `value` is finite and strictly positive.
pub fn require_positive(key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(key, value, "must be finite and > 0"))
    }
}

/// The protocol's sections of a run configuration, as a peer reads them: `[coupling]` and
/// `[output]` checked strictly (unknown keys are named), `[run]` and `[processes]` likewise,
/// every other section ignored (it belongs to another process).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct PeerConfig {
    /// `[run]`: name, seed, packing.
    pub run: RunSection,
    /// `[coupling]`: how the orchestrator drives the exchange.
    pub coupling: CouplingConfig,
    /// `[processes]`: which executables play the PNM and DEM roles.
    pub processes: ProcessesConfig,
    /// `[output]`: VTK frames and plots.
    pub output: OutputConfig,
}

impl PeerConfig {
    /// Parses TOML text; the protocol's sections are checked, the others ignored.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        parse_toml(text, Self::validate)
    }

    /// Reads and checks a config file.
    pub fn read(path: &Path) -> Result<Self, ConfigError> {
        read_toml(path, Self::validate)
    }

    /// Checks the ranges of the protocol's sections.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.run.validate()?;
        self.coupling.validate()?;
        self.processes.validate()?;
        self.output.validate()
    }
}

/// Parses TOML `text` into `T` and checks it with `validate`: the one way every configuration
/// type of a run ([`PeerConfig`] here, the whole file in `run-config`) is read.
pub fn parse_toml<T: DeserializeOwned>(
    text: &str,
    validate: impl FnOnce(&T) -> Result<(), ConfigError>,
) -> Result<T, ConfigError> {
    let cfg: T = toml::from_str(text).map_err(|source| ConfigError::Parse {
        path: None,
        source: Box::new(source),
    })?;
    validate(&cfg)?;
    Ok(cfg)
}

/// [`parse_toml`] on the text of the file at `path`; errors name the file.
pub fn read_toml<T: DeserializeOwned>(
    path: &Path,
    validate: impl FnOnce(&T) -> Result<(), ConfigError>,
) -> Result<T, ConfigError> {
    let text = read_text(path)?;
    parse_toml(&text, validate).map_err(|e| e.in_file(path))
}

/// The text of a config file, or [`ConfigError::Io`] naming it.
fn read_text(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.display().to_string(),
        source,
    })
}

impl ConfigError {
    /// The same error, naming `path` when it is a parse error (which knows no file by itself).
    pub fn in_file(self, path: &Path) -> Self {
        match self {
            ConfigError::Parse { source, .. } => ConfigError::Parse {
                path: Some(path.display().to_string()),
                source,
            },
            other => other,
        }
    }
}

impl RunSection {
    /// Checks the run name (it names the results directory).
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.name.is_empty()
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        {
            return Err(ConfigError::invalid(
                "run.name",
                format!("{:?}", self.name),
                "must be non-empty and use only ASCII letters, digits, '-', '_', '.'",
            ));
        }
        Ok(())
    }
}
