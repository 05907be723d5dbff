//! # protocol
//!
//! The contract between the processes of a drysim run: the packing file, the configuration
//! sections every peer reads, the shared-memory message types, the iceoryx2 service names and
//! their sizing, the handshake, the frames rule, and the exit codes. A replacement DEM written
//! in another language needs only `PROTOCOL.md` beside this crate; Rust peers can use [`peer`]
//! directly.

#![deny(missing_docs)]

pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod error;
pub mod frames;
pub mod handshake;
pub mod messages;
pub mod packing;
pub mod peer;
pub mod resources;
pub mod services;
pub mod transport;
pub mod validate;

pub use error::{exit_code, InputError, ProtocolError};
