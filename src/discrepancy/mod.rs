//! Discrepancy analysis: when simulation and recordings differ, locate the mismatch.
//!
//! - [`catalog`]: the candidate physics (rolling resistance, wall friction, fines, clumps), their
//!   parameters and how each changes a job;
//! - [`recordings`]: the recordings file (measured observations with uncertainty, conditions,
//!   set-up and source), parsed and checked with errors that name the file, the observation and
//!   the key;
//! - [`residuals`]: pure functions from recordings and replicate simulations to standardised
//!   residuals, flags, whole-curve statistics, trends with particle size, speed and gap, the total
//!   misfit, and the pattern in words.

pub mod catalog;
pub mod conceal;
pub mod discover;
pub mod model;
pub mod recordings;
pub mod residuals;

pub use recordings::{
    Conditions, Curve, CurveUncertainty, Observable, Observation, PileMethod, Recordings,
    RecordingsError, Setup, load, parse, to_yaml,
};
