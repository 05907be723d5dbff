//! Test peers and helpers for the integration tests.
