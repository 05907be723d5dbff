//! # fuzz
//!
//! One fuzz target per parser of outside input ([`targets`]) and the engine that runs them
//! ([`engine`]) on stable Rust, for a fixed time, from a committed seed corpus
//! (`fuzz/corpus/<target>/`). `cargo run -p fuzz --release -- --seconds 60` runs every target;
//! `cargo test -p fuzz` replays the corpus and the regression inputs and fuzzes each target for
//! `DRYSIM_FUZZ_SECONDS` (default 20). See docs/fuzzing.md for the choice of engine.
//!
//! A target is a plain `fn(&[u8]) -> Outcome`, so a libFuzzer or AFL wrapper is one line
//! each where a nightly toolchain is at hand.

#![deny(missing_docs)]

pub mod alloc;
pub mod engine;
pub mod targets;

pub use engine::{fuzz, replay, Finding, Outcome, Report, Settings};
pub use targets::{Target, TARGETS};
