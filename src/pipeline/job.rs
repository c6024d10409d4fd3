//! Jobs: one simulation of a stage ([`Job`], what it simulates [`JobSpec`]) and its stored
//! result ([`JobResult`]). Shared by planning ([`super::plan`]), keys ([`super::key`]), the
//! executors and the summaries ([`super::stages`]); uses only the scenarios.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use crate::scenario::{DropResult, DropSpec, RakeResult, RakeSpec};

/// What one job simulates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum JobSpec {
    Drop(Box<DropSpec>),
    Rake(Box<RakeSpec>),
}

impl JobSpec {
    /// Its particles (clumps count as one).
    pub fn particles(&self) -> usize {
        match self {
            JobSpec::Drop(d) => d.count,
            JobSpec::Rake(r) => r.count,
        }
    }

    /// Its time step as a fraction of the Rayleigh time.
    pub fn rayleigh_fraction(&self) -> f64 {
        match self {
            JobSpec::Drop(d) => d.rayleigh_fraction,
            JobSpec::Rake(r) => r.rayleigh_fraction,
        }
    }

    /// Sets its time step as a fraction of the Rayleigh time.
    pub fn set_rayleigh_fraction(&mut self, fraction: f64) {
        match self {
            JobSpec::Drop(d) => d.rayleigh_fraction = fraction,
            JobSpec::Rake(r) => r.rayleigh_fraction = fraction,
        }
    }

    /// Rough cost in particle-steps, to run long jobs first.
    pub fn cost(&self) -> f64 {
        match self {
            JobSpec::Drop(d) => d.count as f64 * d.max_time / 5e-7,
            JobSpec::Rake(r) => r.count as f64 * r.duration() / (r.diameter.min_diameter() * 1e-2),
        }
    }
}

/// One job of a stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    /// The stage it belongs to.
    pub stage: String,
    /// Its conditions, for tables and labels (e.g. `{"range": "45-75", "gamma": 1e-4}`).
    pub params: BTreeMap<String, serde_json::Value>,
    /// Replicate seed.
    pub seed: u64,
    /// The simulation.
    pub spec: JobSpec,
    /// Upstream summaries it read: stage → content hash.
    pub reads: BTreeMap<String, String>,
}

impl Job {
    /// A short human label: `45-75 gamma=0.0001 seed=1`.
    pub fn label(&self) -> String {
        let mut s: Vec<String> = self
            .params
            .iter()
            .map(|(k, v)| match v {
                serde_json::Value::String(t) => format!("{k}={t}"),
                other => format!("{k}={other}"),
            })
            .collect();
        s.push(format!("seed={}", self.seed));
        s.join(" ")
    }
}

/// A job's result as stored in `result.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum JobResult {
    Drop(DropResult),
    Rake(RakeResult),
}
