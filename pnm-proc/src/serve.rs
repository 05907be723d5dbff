//! The coupled-run side of this process (being written).

use std::process::ExitCode;

/// Serves one coupled run.
pub fn run(_args: protocol::cli::ServeArgs) -> ExitCode {
    ExitCode::from(1)
}
