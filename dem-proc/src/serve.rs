//! The DEM side of a coupled run: `dem-proc serve`, started by the orchestrator.
//!
//! It loads the packing and takes part in the handshake of PROTOCOL.md. The bonded DEM is not
//! in this build yet: the first forces are refused with a clear message and exit code 8
//! rather than answered with made-up positions.

use protocol::cli::ServeArgs;
use protocol::exit_code;
use protocol::peer::{DemEvent, DemPeer};
use std::process::ExitCode;

/// Serves one coupled run.
pub fn run(args: ServeArgs) -> ExitCode {
    let inputs = match args.load() {
        Ok(inputs) => inputs,
        Err(e) => {
            tracing::error!("{e}");
            return ExitCode::from(e.exit_code());
        }
    };
    let result = args
        .peer_setup(&inputs, 0)
        .and_then(DemPeer::connect)
        .and_then(|mut dem| {
            dem.next_forces()
                .map(|event| matches!(event, DemEvent::Stop))
        });
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => {
            tracing::error!(
                "dem-proc cannot relax the aggregate: the bonded DEM is not implemented yet"
            );
            ExitCode::from(exit_code::NOT_IMPLEMENTED)
        }
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}
