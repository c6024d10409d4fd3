//! Discrepancy analysis: when simulation and recordings differ, locate the mismatch.
//!
//! - [`catalog`]: the candidate physics (rolling resistance, wall friction, fines, clumps, the
//!   powder's modulus), their parameters and how each changes a job;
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
pub mod plot;
pub mod recordings;
pub mod residuals;
pub mod surface;

pub use recordings::{
    Conditions, Curve, CurveUncertainty, LoadError, Observable, Observation, PileMethod,
    Recordings, RecordingsError, Setup, load, parse, to_yaml,
};

/// A seeded stream of standard normal deviates (Box–Muller on ChaCha8, so the same on every
/// machine): measurement noise in `conceal`, the bootstraps in `discover`. Written here because
/// rand_distr's normal sampler is a different algorithm (ziggurat) whose stream we would have to
/// pin on a second crate's version.
pub fn normal_stream(seed: u64) -> impl FnMut() -> f64 {
    use rand_core::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    move || {
        let u1 = 1.0 - (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let u2 = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}
