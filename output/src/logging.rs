//! One logging setup for every drysim binary: `tracing` to standard error.
//!
//! The level comes from `DRYSIM_LOG` (e.g. `DRYSIM_LOG=debug`), default `info`. iceoryx2's own
//! log goes through the same subscriber (its `tracing` feature).

/// Installs the global subscriber; safe to call more than once.
pub fn init() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("DRYSIM_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    use std::io::IsTerminal;
    let _ = tracing_subscriber::fmt()
        .with_ansi(std::io::stderr().is_terminal())
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}
