//! The stage summary (`summary.json`): what a stage's jobs add up to. Written by
//! [`super::stages::summarise`], read by planning (the calibrated γ), the figures and the bands.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;

/// A stage summary (`summary.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Summary {
    pub stage: String,
    pub kind: String,
    pub profile: String,
    /// One row per condition (averaged over seeds), as JSON objects.
    pub rows: Vec<BTreeMap<String, Value>>,
    /// Stage-specific results.
    pub extra: Value,
    /// The calibrated surface energy [J/m²] (calibrate_gamma only).
    pub calibrated_gamma: Option<f64>,
    /// Particle counts and seeds of its jobs, for captions.
    pub particles: Vec<usize>,
    pub seeds: Vec<u64>,
    /// The keys of its jobs.
    pub job_keys: Vec<String>,
    /// Content hash (not serialised; set when read or written).
    #[serde(skip)]
    pub hash: String,
}
