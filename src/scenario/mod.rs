//! Scenarios: what `replicate sim` reads and turns into an engine specification.
//!
//! - [`file`]: the explicit scenario file (materials, particles, walls, run control).

pub mod file;

pub use file::{KeyError, Scenario, SimFile, parse};
