//! Jobs: one simulation of a stage ([`Job`], what it simulates [`JobSpec`]) and its stored
//! result ([`JobResult`]). Shared by planning ([`super::plan`]), keys ([`super::key`]), the
//! executors and the summaries ([`super::stages`]); uses only the scenarios. Also the two
//! helpers both the pipeline file and the planner need, so that neither uses the other:
//! [`method_name`] (a pour method's name in keys and labels) and [`params_match`] (a row's
//! params against a stage's).

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use crate::scenario::{DropResult, DropSpec, PourMethod, RakeResult, RakeSpec};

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

/// The kind of a pour method as a job param and a label: `cylinder` or `funnel`.
pub fn method_name(m: &PourMethod) -> &'static str {
    match m {
        PourMethod::Cylinder { .. } => "cylinder",
        PourMethod::Funnel { .. } => "funnel",
    }
}

/// Whether a job's params include every one of `want` (numbers equal to 1e-9 relative).
pub fn params_match(
    have: &BTreeMap<String, serde_json::Value>,
    want: &BTreeMap<String, serde_json::Value>,
) -> bool {
    want.iter().all(|(k, w)| match (have.get(k), w) {
        (Some(h), w) if h == w => true,
        (Some(h), w) => match (h.as_f64(), w.as_f64()) {
            (Some(a), Some(b)) => (a - b).abs() <= 1e-9 * a.abs().max(b.abs()),
            _ => false,
        },
        (None, _) => false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn params_match_numbers_to_rounding_and_text_exactly() {
        let have: BTreeMap<String, serde_json::Value> = [
            ("range".to_string(), json!("106-150")),
            ("gamma".to_string(), json!(1.0e-4)),
            ("seed".to_string(), json!(2)),
        ]
        .into_iter()
        .collect();
        let want = |k: &str, v: serde_json::Value| -> BTreeMap<String, serde_json::Value> {
            [(k.to_string(), v)].into_iter().collect()
        };
        assert!(params_match(&have, &want("gamma", json!(0.0001 + 1e-18))));
        assert!(params_match(&have, &want("range", json!("106-150"))));
        assert!(!params_match(&have, &want("range", json!("75-106"))));
        assert!(!params_match(&have, &want("gamma", json!(1.1e-4))));
        assert!(!params_match(&have, &want("speed", json!(0.04))));
        assert!(params_match(&have, &BTreeMap::new()));
    }
}
