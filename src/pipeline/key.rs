//! The cache key of a job: SHA-256 of a canonical form of everything its output depends on.
//!
//! Canonical form: JSON with object keys sorted (serde_json's map is ordered), numbers in
//! shortest round-trip form, no whitespace. The key-scheme version salts the hash and is bumped
//! whenever what goes into the key changes (as Snakemake does); a test pins one golden key.

use serde::Serialize;
use serde_json::{Value, json};

use super::job::Job;

/// Version of the key scheme.
pub const KEY_SCHEME: u32 = 1;

/// The engine fingerprint: SHA-256 of the engine, scenario and measurement sources (build.rs).
pub const ENGINE_FINGERPRINT: &str = env!("RAKEDEM_ENGINE_FINGERPRINT");

pub use crate::digest::sha256_hex;

/// The canonical JSON text of a value.
pub fn canonical(v: &impl Serialize) -> String {
    // Through `Value` so that maps are sorted whatever the source type's field order.
    let value: Value = serde_json::to_value(v).expect("serialisable");
    serde_json::to_string(&value).expect("serialisable")
}

/// Everything a job's output depends on, as the object that is hashed.
pub fn key_inputs(job: &Job, stage_kind: &str, profile: &str, engine: &str) -> Value {
    json!({
        "scheme": KEY_SCHEME,
        "stage_kind": stage_kind,
        "params": job.params,
        "job": job.spec,
        "profile": profile,
        "seed": job.seed,
        "reads": job.reads,
        "engine": engine,
    })
}

/// The key of a job's simulation: SHA-256 of the key scheme, the engine and the job's spec (its
/// seed and every parameter of the run) taken from its key inputs, without the stage, its
/// conditions, the profile or the summaries it was planned from. A job's outputs are a function
/// of these alone (the run reads nothing else, and is bitwise the same for any thread count), so
/// two jobs with the same simulation key are twins: the store keeps one run and copies it
/// ([`super::execute::copy_twin`]). `None` for inputs without an engine or a spec.
pub fn simulation_key(inputs: &Value) -> Option<String> {
    let (engine, job) = (inputs.get("engine")?, inputs.get("job")?);
    let what = json!({"scheme": KEY_SCHEME, "engine": engine, "job": job});
    Some(sha256_hex(canonical(&what).as_bytes()))
}

/// The cache key of a job.
pub fn job_key(job: &Job, stage_kind: &str, profile: &str, engine: &str) -> String {
    sha256_hex(canonical(&key_inputs(job, stage_kind, profile, engine)).as_bytes())
}

/// Which top-level parts of two key-input objects differ (for `replicate status`), with the
/// first differing path inside each.
pub fn diff(old: &Value, new: &Value) -> Vec<String> {
    fn first_path(a: &Value, b: &Value, path: &str) -> Option<String> {
        match (a, b) {
            (Value::Object(x), Value::Object(y)) => {
                let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
                keys.sort();
                keys.dedup();
                keys.into_iter().find_map(|k| match (x.get(k), y.get(k)) {
                    (Some(p), Some(q)) => first_path(p, q, &format!("{path}.{k}")),
                    _ => Some(format!("{path}.{k}")),
                })
            }
            _ if a == b => None,
            _ => Some(format!("{path} ({a} → {b})")),
        }
    }
    let mut out = Vec::new();
    if let (Value::Object(x), Value::Object(y)) = (old, new) {
        for k in [
            "scheme",
            "stage_kind",
            "params",
            "job",
            "profile",
            "seed",
            "reads",
            "engine",
        ] {
            if x.get(k) != y.get(k) {
                let detail = match (x.get(k), y.get(k)) {
                    (Some(p), Some(q)) if k != "engine" => {
                        first_path(p, q, k).unwrap_or_else(|| k.to_string())
                    }
                    _ => k.to_string(),
                };
                out.push(detail);
            }
        }
    }
    out
}
