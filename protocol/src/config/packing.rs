//! `[packing]` section (placeholder until its issue fills it in).

use super::ConfigError;
use serde::{Deserialize, Serialize};

/// `[packing]` settings.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PackingConfig {}

impl PackingConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        Ok(())
    }
}
