//! Discrepancy analysis: when simulation and recordings differ, locate the mismatch.
//!
//! - [`catalog`]: the candidate physics (rolling resistance, wall friction, fines, clumps, the
//!   powder's modulus), their parameters and how each changes a job;
//! - [`noise`]: the seeded normal stream of the measurement noise and the bootstraps;
//! - [`recordings`]: the recordings file (measured observations with uncertainty, conditions,
//!   set-up and source), parsed and checked with errors that name the file, the observation and
//!   the key;
//! - [`residuals`]: pure functions from recordings and replicate simulations to standardised
//!   residuals, flags, whole-curve statistics, trends with particle size, speed and gap, the total
//!   misfit, and the pattern in words;
//! - [`model`]: recorded conditions as job specifications, run through the pipeline's store;
//! - [`surface`]: the fit maths of discovery (response surfaces, χ², intervals, the bootstrap
//!   threshold and the surrogate error);
//! - [`discover`]: `replicate discover`, as its phases (runs, baseline and locate, fit,
//!   threshold, surrogate error, decide, report); [`plot`]: its figure;
//! - [`conceal`]: `replicate conceal`, recordings made from a truth model;
//!   [`lammps_truth`]: its truth runs made by LAMMPS instead (`--engine lammps`).

pub mod catalog;
pub mod conceal;
pub mod discover;
pub mod lammps_truth;
pub mod model;
pub mod noise;
pub mod plot;
pub mod recordings;
pub mod residuals;
pub mod surface;

pub use recordings::{
    Conditions, Curve, CurveUncertainty, LoadError, Observable, Observation, PileMethod,
    Recordings, RecordingsError, Setup, load, parse, to_yaml,
};
