//! Subcommands of the `pnm-proc` binary: argument parsing, file I/O and logging around the
//! library stages.

pub mod dry;
pub mod drying_output;
pub mod inputs;
pub mod network;
