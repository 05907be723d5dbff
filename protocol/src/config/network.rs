//! `[network]` section (placeholder until its issue fills it in).

use super::ConfigError;
use serde::{Deserialize, Serialize};

/// `[network]` settings.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {}

impl NetworkConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        Ok(())
    }
}
