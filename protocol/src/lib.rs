//! # protocol
//!
//! Everything that crosses a process boundary in drysim: the packing file, the run
//! configuration, the shared-memory message types, the iceoryx2 service names and their sizing,
//! and the exit codes. A replacement DEM written in another language needs only
//! `PROTOCOL.md` beside this crate; Rust peers can use [`peer`] directly.

pub mod cli;
pub mod config;
pub mod error;
pub mod logging;
pub mod messages;
pub mod output;
pub mod packing;
pub mod resources;
pub mod services;
pub mod transport;

pub use error::{exit_code, ProtocolError};
pub mod handshake;
pub mod peer;
pub mod validate;
