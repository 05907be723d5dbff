//! `[processes]` section: the executables that play the PNM and DEM roles.
//!
//! Any executable that speaks PROTOCOL.md can be named here, e.g. a DEM written in another
//! language:
//!
//! ```toml
//! [processes.dem]
//! program = "python3"
//! args = ["my_dem.py"]
//! ```

use super::ConfigError;
use serde::{Deserialize, Serialize};

/// One executable and the arguments put before the protocol arguments.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessCommand {
    /// Program to run. Empty means the default binary beside the orchestrator
    /// (`pnm-proc` or `dem-proc`). A path with a `/` is taken from the config file's
    /// directory; a bare name is the binary of that name beside the orchestrator if there is
    /// one (e.g. `rust-dem`, the example DEM), else looked up on `PATH` (e.g. `python3`).
    pub program: String,
    /// Arguments placed before the ones the orchestrator appends (see PROTOCOL.md).
    pub args: Vec<String>,
}

/// `[processes]` settings.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessesConfig {
    /// The pore network process.
    pub pnm: ProcessCommand,
    /// The DEM process.
    pub dem: ProcessCommand,
}

impl ProcessesConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (key, cmd) in [("processes.pnm", &self.pnm), ("processes.dem", &self.dem)] {
            if cmd.args.iter().any(|a| a.contains('\0')) {
                return Err(ConfigError::invalid(
                    key,
                    "args",
                    "arguments may not contain NUL",
                ));
            }
        }
        Ok(())
    }
}
