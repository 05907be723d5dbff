//! Subcommands of the `dem-proc` binary.

pub mod generate;
