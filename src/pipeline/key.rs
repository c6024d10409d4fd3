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
