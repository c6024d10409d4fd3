//! Keying and running one job: its cache key ([`keyed`]), the run into the store ([`execute`]),
//! and reading back a stored result or stage summary. Below both executors: the local runner
//! ([`super::run`]) and the Slurm task ([`super::slurm`]).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use super::config::Pipeline;
use super::job::{Job, JobResult, JobSpec};
use super::key;
use super::store::{self, Manifest, Store, StoreIoError};
use super::summary::Summary;
use crate::scenario::{CheckpointError, Experiment, RunError};

/// Why a job could not be run into the store, or its stored result not read. A variant that
/// wraps another error says its text in its own message and does not also give it as its
/// `source`; a transparent variant is the inner error unchanged.
#[derive(Debug, thiserror::Error)]
pub enum ExecuteError {
    /// The simulation of the job failed.
    #[error(transparent)]
    Scenario(#[from] RunError),
    /// The job's checkpoint could not be removed.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A stored result that cannot be read.
    #[error("reading {}: {error}", .path.display())]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error(transparent)]
    Store(#[from] StoreIoError),
    #[error(transparent)]
    Pool(#[from] rayon::ThreadPoolBuildError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// The record of a job's earlier segments could not be written.
    #[error(transparent)]
    Atomic(#[from] crate::atomic::AtomicError),
}

/// A job's time before its last checkpoint, over the segments of it that a kill ended, kept
/// beside the checkpoint (`<key>.ckpt.seconds`) so that its manifest gives the whole run's
/// wall time, not its last segment's.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
struct Segments {
    /// Seconds of the segments before the current one, each up to its last checkpoint.
    prior: f64,
    /// When the current segment started [s since the Unix epoch].
    segment_start: f64,
}

/// The seconds the earlier segments of a job spent, up to the checkpoint it continues from:
/// the record's `prior` plus its last segment's time from its start to the checkpoint's
/// modification time (`saved`, s since the epoch). The time after a segment's last checkpoint
/// is work the next segment redoes, so it counts once, there. No record (a checkpoint written
/// before records were kept): 0, the old accounting.
fn prior_seconds(record: Option<Segments>, saved: f64) -> f64 {
    record.map_or(0.0, |r| r.prior + (saved - r.segment_start).max(0.0))
}

fn unix_seconds(t: std::time::SystemTime) -> f64 {
    t.duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

type Result<T, E = ExecuteError> = std::result::Result<T, E>;

/// A planned job with its key.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Keyed {
    pub job: Job,
    pub key: String,
    pub inputs: serde_json::Value,
}

/// Keys the jobs of a stage.
pub fn keyed(pipe: &Pipeline, profile: &str, jobs: Vec<Job>) -> Vec<Keyed> {
    jobs.into_iter()
        .map(|job| {
            let kind = pipe.file.stages[&job.stage].kind();
            keyed_as(kind, profile, job)
        })
        .collect()
}

/// Keys a job under the stage kind `kind` (a pipeline stage's kind, or a command such as
/// `conceal` or `discover` for the jobs of discovery).
pub fn keyed_as(kind: &str, profile: &str, job: Job) -> Keyed {
    let inputs = key::key_inputs(&job, kind, profile, key::ENGINE_FINGERPRINT);
    let key = key::sha256_hex(key::canonical(&inputs).as_bytes());
    Keyed { job, key, inputs }
}

/// Runs one job into a temporary directory of the store and moves it into place.
pub fn execute(
    store: &Store,
    profile: &str,
    k: &Keyed,
    threads: usize,
) -> Result<(JobResult, PathBuf)> {
    let tmp = store.temp_dir(&k.key)?;
    let started = Instant::now();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    // A job killed before it is committed continues from its checkpoint on the next run.
    let mut ck = store.checkpoint(&k.key)?;
    let resumed = ck.path().exists();
    if resumed {
        eprintln!(
            "{}: continuing from its checkpoint {}",
            k.job.label(),
            ck.path().display()
        );
    }
    let record = ck.path().with_extension("ckpt.seconds");
    let prior = if resumed {
        let last: Option<Segments> = std::fs::read(&record)
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok());
        let saved = std::fs::metadata(ck.path())
            .and_then(|m| m.modified())
            .map_or(0.0, unix_seconds);
        prior_seconds(last, saved)
    } else {
        0.0
    };
    let segments = Segments {
        prior,
        segment_start: unix_seconds(std::time::SystemTime::now()),
    };
    let bytes = serde_json::to_vec(&segments)?;
    crate::atomic::write(&record, |w| std::io::Write::write_all(w, &bytes))?;
    let run: Result<_, RunError> = pool.install(|| {
        Ok(match &k.job.spec {
            JobSpec::Drop(d) => {
                let (r, s) = d.run_checkpointed(Some(&mut ck))?;
                (JobResult::Drop(r), s)
            }
            JobSpec::Rake(r) => {
                let (x, s) = r.run_checkpointed(Some(&mut ck))?;
                (JobResult::Rake(x), s)
            }
        })
    });
    let (result, sim) = match run {
        Ok(x) => x,
        // A checkpoint that cannot be continued (damaged, another engine) is not this job's
        // state: say so, drop it, and run the job from the start.
        Err(e) if resumed && e.is_unusable_checkpoint() => {
            eprintln!("{}: {e}; running the job from the start", k.job.label());
            ck.remove()?;
            return execute(store, profile, k, threads);
        }
        Err(e) => return Err(e.into()),
    };
    // The whole run's wall time: this segment's and, where it continued from a checkpoint,
    // the earlier segments' up to it.
    let seconds = prior + started.elapsed().as_secs_f64();
    let result_bytes = serde_json::to_vec_pretty(&result)?;
    let mut outputs = BTreeMap::new();
    outputs.insert(
        "result.json".into(),
        store::write_hashed(&tmp, "result.json", &result_bytes)?,
    );
    let mut snap = Vec::new();
    snap.extend_from_slice(crate::output::SNAPSHOT_HEADER.as_bytes());
    snap.push(b'\n');
    crate::output::write_snapshot_rows(&sim, &mut snap)?;
    let mut artifacts = BTreeMap::new();
    artifacts.insert(
        "final.csv".into(),
        store::write_hashed(&tmp, "final.csv", &snap)?,
    );
    let spec_bytes = serde_json::to_vec_pretty(&k.inputs)?;
    store::write_hashed(&tmp, "job.json", &spec_bytes)?;
    let mut versions = BTreeMap::new();
    versions.insert("rakedem".into(), env!("CARGO_PKG_VERSION").into());
    versions.insert("engine".into(), key::ENGINE_FINGERPRINT.into());
    versions.insert(
        "target".into(),
        format!("{}-{}", std::env::consts::ARCH, std::env::consts::OS),
    );
    let manifest = Manifest {
        key: k.key.clone(),
        stage: k.job.stage.clone(),
        label: k.job.label(),
        inputs: k.inputs.clone(),
        outputs,
        artifacts,
        seconds,
        threads,
        versions,
        twin_of: None,
    };
    // The manifest last: a directory with a manifest is complete.
    store::write_hashed(
        &tmp,
        "manifest.json",
        &serde_json::to_vec_pretty(&manifest)?,
    )?;
    let dest = store.commit(&tmp, profile, &k.job.stage, &k.key)?;
    ck.remove()?;
    match std::fs::remove_file(&record) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e.into()),
        _ => {}
    }
    Ok((result, dest))
}

/// Stores a job whose simulation is stored under another key (its twin, `stage`/`key` in the
/// same profile: another stage's job with the same engine and spec, or one planned from an
/// older summary; see [`key::simulation_key`]), without running it: the twin's `result.json`
/// and, where present, its snapshot are copied after checking them against the twin's manifest,
/// under this job's own key and inputs. The manifest names the twin (`twin_of`) and records
/// 0 seconds and the twin's threads: the copy ran no simulation, so run costs ([`super::cost`])
/// leave it out. `Ok(None)`, and nothing written, when the twin is not a complete, unchanged job
/// of the same simulation.
pub fn copy_twin(
    store: &Store,
    profile: &str,
    k: &Keyed,
    twin_stage: &str,
    twin_key: &str,
) -> Result<Option<PathBuf>> {
    let Some(twin) = store.manifest(profile, twin_stage, twin_key) else {
        return Ok(None);
    };
    let same = key::simulation_key(&twin.inputs).is_some()
        && key::simulation_key(&twin.inputs) == key::simulation_key(&k.inputs);
    if !same || !matches!(store.verify(profile, twin_stage, twin_key), Ok(true)) {
        return Ok(None);
    }
    let from = store.job_dir(profile, twin_stage, twin_key);
    let tmp = store.temp_dir(&k.key)?;
    let read = |name: &str| {
        std::fs::read(from.join(name)).map_err(|error| ExecuteError::Read {
            path: from.join(name),
            error,
        })
    };
    let mut outputs = BTreeMap::new();
    for (name, hash) in &twin.outputs {
        let copied = store::write_hashed(&tmp, name, &read(name)?)?;
        if copied != *hash {
            std::fs::remove_dir_all(&tmp).ok();
            return Ok(None);
        }
        outputs.insert(name.clone(), copied);
    }
    // The snapshot is an artifact: it may be absent (it is not committed); a present one must
    // be the twin's.
    for (name, hash) in &twin.artifacts {
        if let Ok(bytes) = std::fs::read(from.join(name))
            && key::sha256_hex(&bytes) == *hash
        {
            store::write_hashed(&tmp, name, &bytes)?;
        }
    }
    let spec_bytes = serde_json::to_vec_pretty(&k.inputs)?;
    store::write_hashed(&tmp, "job.json", &spec_bytes)?;
    let manifest = Manifest {
        key: k.key.clone(),
        stage: k.job.stage.clone(),
        label: k.job.label(),
        inputs: k.inputs.clone(),
        outputs,
        artifacts: twin.artifacts.clone(),
        seconds: 0.0,
        threads: twin.threads,
        versions: twin.versions.clone(),
        twin_of: Some(format!("{twin_stage}/{twin_key}")),
    };
    store::write_hashed(
        &tmp,
        "manifest.json",
        &serde_json::to_vec_pretty(&manifest)?,
    )?;
    Ok(Some(store.commit(&tmp, profile, &k.job.stage, &k.key)?))
}

/// The stored jobs `(stage, key)` of `candidates` other than `k` itself (its own stale directory
/// is a twin of it; the one under its own key is not).
pub fn others<'a>(
    candidates: &'a [(String, String)],
    k: &'a Keyed,
) -> impl Iterator<Item = &'a (String, String)> + 'a {
    candidates
        .iter()
        .filter(move |(stage, key)| *stage != k.job.stage || *key != k.key)
}

/// Copies a job from the first stored twin in `candidates` that checks out ([`copy_twin`]);
/// returns the twin's `stage/key` label, or `None` when none does.
pub fn copy_from_any(
    store: &Store,
    profile: &str,
    k: &Keyed,
    candidates: &[(String, String)],
) -> Result<Option<String>> {
    for (stage, key) in others(candidates, k) {
        if copy_twin(store, profile, k, stage, key)?.is_some() {
            return Ok(Some(format!("{stage}/{}", &key[..16.min(key.len())])));
        }
    }
    Ok(None)
}

/// Reads a stored job result.
pub fn load_result(store: &Store, profile: &str, k: &Keyed) -> Result<JobResult> {
    let p = store
        .job_dir(profile, &k.job.stage, &k.key)
        .join("result.json");
    let bytes = std::fs::read(&p).map_err(|error| ExecuteError::Read {
        path: p.clone(),
        error,
    })?;
    Ok(serde_json::from_slice(&bytes)?)
}

/// Reads a stored stage summary, if present, with its hash.
pub fn load_summary(store: &Store, profile: &str, stage: &str) -> Option<Summary> {
    let bytes = std::fs::read(store.summary_path(profile, stage)).ok()?;
    let mut s: Summary = serde_json::from_slice(&bytes).ok()?;
    s.hash = key::sha256_hex(&bytes);
    Some(s)
}

/// A summary's bytes as the store holds them (its hash is `sha256` of these).
pub fn summary_bytes(s: &Summary) -> Vec<u8> {
    let mut b =
        serde_json::to_vec_pretty(&serde_json::to_value(s).expect("summary")).expect("summary");
    b.push(b'\n');
    b
}

#[cfg(test)]
mod tests {
    use super::{Segments, prior_seconds};

    #[test]
    fn a_resumed_job_counts_its_earlier_segments_up_to_their_checkpoint() {
        // A first segment from t = 1000 s checkpointed at 1090 s (and was killed later): 90 s.
        let first = Segments {
            prior: 0.0,
            segment_start: 1000.0,
        };
        assert_eq!(prior_seconds(Some(first), 1090.0), 90.0);
        // Its continuation from 1200 s, checkpointed at 1230 s: 90 + 30.
        let second = Segments {
            prior: 90.0,
            segment_start: 1200.0,
        };
        assert_eq!(prior_seconds(Some(second), 1230.0), 120.0);
        // A checkpoint older than the record's segment (a clock step) adds nothing; no record
        // (a checkpoint from before records were kept) counts nothing.
        assert_eq!(prior_seconds(Some(second), 1100.0), 90.0);
        assert_eq!(prior_seconds(None, 1230.0), 0.0);
    }
}
