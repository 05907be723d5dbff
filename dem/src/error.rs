//! Errors of the DEM library.

/// Why a DEM operation was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DemError {
    /// The force vector does not have 3 N entries.
    #[error("external forces: expected {expected} values (3 per particle), got {found}")]
    ForceLength {
        /// 3 N.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// A force component is NaN or infinite.
    #[error("external force of particle {particle}, component {component}: {value} is not finite")]
    ForceNotFinite {
        /// Particle id.
        particle: usize,
        /// 0 = x, 1 = y, 2 = z.
        component: usize,
        /// Offending value.
        value: f64,
    },
    /// The output buffer does not have 3 N entries.
    #[error("positions buffer: expected {expected} values (3 per particle), got {found}")]
    PositionLength {
        /// 3 N.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigErrorText),
}

/// A config error kept as text (so `DemError` stays comparable).
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{0}")]
pub struct ConfigErrorText(pub String);

impl From<protocol::config::ConfigError> for DemError {
    fn from(e: protocol::config::ConfigError) -> Self {
        DemError::Config(ConfigErrorText(e.to_string()))
    }
}
