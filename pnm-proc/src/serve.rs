//! The PNM side of a coupled run: `pnm-proc serve`, started by the orchestrator.
//!
//! It loads the packing, takes part in the handshake, and answers the step commands of
//! PROTOCOL.md. The capillary forces of a coupling step need the drying and force stages,
//! which are not in this build yet: the first Step is refused with a clear message and exit
//! code 8 rather than answered with made-up forces.

use protocol::cli::ServeArgs;
use protocol::exit_code;
use protocol::peer::{PnmCommand, PnmPeer};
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
        .and_then(PnmPeer::connect)
        .and_then(|mut pnm| pnm.next_command());
    match result {
        Ok(PnmCommand::Stop) => ExitCode::SUCCESS,
        Ok(PnmCommand::Step(step)) => {
            tracing::error!(
                "pnm-proc cannot compute coupling step {step}: capillary forces from the drying network are not implemented yet"
            );
            ExitCode::from(exit_code::NOT_IMPLEMENTED)
        }
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}
