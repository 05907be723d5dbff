//! `[dem]` section (placeholder until its issue fills it in).

use super::ConfigError;
use serde::{Deserialize, Serialize};

/// `[dem]` settings.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DemConfig {}

impl DemConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        Ok(())
    }
}
