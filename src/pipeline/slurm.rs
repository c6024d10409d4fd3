//! The Slurm executor: the pipeline's jobs as tasks of Slurm job arrays, on a cluster whose
//! nodes share the results directory.
//!
//! How it works:
//! - For every job of a wave that is not in the store, the runner writes a task file
//!   `results/.slurm/<profile>/jobs/<key>.json` (the job with its cache-key inputs) and submits
//!   one array, `sbatch --array=0-(n-1)%N`, whose task i runs `replicate job KEY_i` on its node.
//!   The task checks the key against the inputs and the engine fingerprint of its own binary,
//!   runs the job exactly as a local run does (`pipeline::execute`, bitwise identical for any
//!   thread count) and moves its output into the store with the same atomic rename and
//!   manifest-last rule. Its log is `results/.slurm/<profile>/logs/<array>_<task>.log`.
//! - **Dependent stages are submitted by the runner when their inputs land, not with
//!   `--dependency=afterok`.** A downstream job's specification, and so its cache key, depends
//!   on the *values* upstream produced: the raking and sweep jobs use the surface energy that
//!   `calibrate_gamma` fits. Until those values exist there is no job to submit, and a key
//!   computed later could not be given to a task queued earlier. So the runner waits for a
//!   wave (polling the store and `squeue`), writes the stage summaries exactly as a local run
//!   does, and submits the next wave. With `--detach` it submits what can be submitted and
//!   exits; the next `replicate all --executor slurm` picks up from the store.
//! - Every submission is appended to `results/.slurm/<profile>/submissions.jsonl`. A rerun
//!   never submits a job whose output is in the store, nor one whose task is still pending or
//!   running; a job whose task failed (or vanished without output) is submitted again.
//! - Task states come from `squeue -t all -r` (clusters without accounting, as in CI) and,
//!   for tasks `squeue` has forgotten, from `sacct` where accounting answers. A task Slurm no
//!   longer knows and whose output is not in the store counts as failed.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use super::execute::{ExecuteError, Keyed};
use super::job::Job;
use super::key;
use super::store::StoreIoError;

/// Why jobs could not be submitted to Slurm, their tasks' states not be read, or a task not
/// run. A variant that wraps another error says its text in its own message and does not also
/// give it as its `source`; a transparent variant is the inner error unchanged.
#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    /// A directory of `.slurm/` that cannot be created.
    #[error("creating {}: {error}", .path.display())]
    Create {
        path: PathBuf,
        error: std::io::Error,
    },
    /// `sbatch` cannot be started.
    #[error(
        "cannot run sbatch ({0}); is Slurm installed and SLURM_CONF set? \
         (a one-node test cluster: `eval \"$(ci/slurm/start.sh)\"`)"
    )]
    Sbatch(std::io::Error),
    /// `sbatch` refused the array (its exit status and standard error).
    #[error("sbatch failed ({status}): {stderr}")]
    SbatchFailed {
        status: std::process::ExitStatus,
        stderr: String,
    },
    /// `sbatch --parsable` printed something else than a job id.
    #[error("sbatch printed `{printed}`, not a job id")]
    NoJobId { printed: String },
    /// `submissions.jsonl` cannot be opened for appending.
    #[error("opening {}: {error}", .path.display())]
    Open {
        path: PathBuf,
        error: std::io::Error,
    },
    /// Neither `squeue` nor `sacct` can be started.
    #[error(
        "neither squeue nor sacct can be run; is Slurm installed and SLURM_CONF set? \
         (a one-node test cluster: `eval \"$(ci/slurm/start.sh)\"`)"
    )]
    NoSlurm,
    /// A task file that cannot be read.
    #[error("reading {}: {error}", .path.display())]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A task file that does not parse, for `replicate job`.
    #[error("{}: not a task file written by `replicate all --executor slurm`: {error}", .path.display())]
    NotATaskFile {
        path: PathBuf,
        error: serde_json::Error,
    },
    /// A task file that does not parse, for `replicate resubmit`.
    #[error("reading {}: {error}", .path.display())]
    BadTaskFile {
        path: PathBuf,
        error: serde_json::Error,
    },
    /// A task file whose inputs hash to `computed`, not to its `key`.
    #[error(
        "{}: its inputs hash to {computed}, not to its key {key}; the file was altered — \
         resubmit the job from the runner (`replicate all --executor slurm`)",
        .path.display()
    )]
    Altered {
        path: PathBuf,
        computed: String,
        key: String,
    },
    /// A task keyed for another engine than this binary's.
    #[error(
        "{}: the job was keyed for engine {engine}, but this replicate binary has engine {}; \
         the nodes must run the same build as the submitting machine",
        .path.display(),
        key::ENGINE_FINGERPRINT
    )]
    OtherEngine { path: PathBuf, engine: String },
    /// A key argument that is not hexadecimal or shorter than 8 digits.
    #[error("`{key}` is not a job key (at least 8 hex digits; `replicate status` lists them)")]
    NotAKey { key: String },
    /// No task file under `base` (`results/.slurm`) for `key`.
    #[error(
        "no task file for key {key} under {}: a job is written there when \
         `replicate all --executor slurm` submits it",
        .base.display()
    )]
    NoTaskFile { key: String, base: PathBuf },
    /// A key prefix that matches several task files.
    #[error(
        "key prefix {key} is ambiguous: {}",
        .found.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    Ambiguous { key: String, found: Vec<PathBuf> },
    #[error(transparent)]
    Store(#[from] StoreIoError),
    #[error(transparent)]
    Execute(#[from] ExecuteError),
    #[error(transparent)]
    Atomic(#[from] crate::atomic::AtomicError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

type Result<T, E = SlurmError> = std::result::Result<T, E>;

/// Options of `--executor slurm`.
#[derive(Debug, Clone)]
pub struct SlurmOptions {
    /// `sbatch --partition`.
    pub partition: Option<String>,
    /// Tasks of one array running at once (`--array=…%N`).
    pub max_parallel: usize,
    /// CPUs per task (`--cpus-per-task`); the task uses them all as threads.
    pub cpus_per_task: usize,
    /// Further `sbatch` arguments (account, QOS, time limit …), passed as given.
    pub sbatch_args: Vec<String>,
    /// Submit and exit instead of waiting for the wave.
    pub detach: bool,
    /// Seconds between polls of the store and `squeue`.
    pub poll_seconds: f64,
    /// The `replicate` binary the tasks run (must be reachable at this path on the nodes).
    pub binary: PathBuf,
}

/// What a task reads: the job and the inputs its key hashes.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TaskFile {
    pub profile: String,
    pub key: String,
    pub job: Job,
    pub inputs: serde_json::Value,
}

/// One line of `submissions.jsonl`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Submission {
    pub key: String,
    pub stage: String,
    pub label: String,
    /// Array job id and task index: the Slurm task is `<array>_<task>`.
    pub array: String,
    pub task: usize,
    /// The task's log file.
    pub log: PathBuf,
    /// Unix time of submission [s].
    pub submitted: u64,
}

impl Submission {
    /// The Slurm id of the task, `ARRAY_TASK`.
    pub fn task_id(&self) -> String {
        format!("{}_{}", self.array, self.task)
    }
}

/// The state of a task as far as Slurm and the store tell.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TaskState {
    Pending(String),
    Running,
    /// Slurm says it ended; `ok` when its state was COMPLETED.
    Ended {
        state: String,
        ok: bool,
    },
    /// Neither squeue nor sacct knows it any more.
    Unknown,
}

impl TaskState {
    pub fn in_flight(&self) -> bool {
        matches!(self, TaskState::Pending(_) | TaskState::Running)
    }
}

/// The `.slurm/<profile>` directory of a results directory.
pub fn slurm_dir(results: &Path, profile: &str) -> PathBuf {
    results.join(".slurm").join(profile)
}

fn task_file_path(results: &Path, profile: &str, key: &str) -> PathBuf {
    slurm_dir(results, profile)
        .join("jobs")
        .join(format!("{key}.json"))
}

/// All submissions of a profile, oldest first (unreadable lines are skipped with a warning).
pub fn submissions(results: &Path, profile: &str) -> Vec<Submission> {
    let p = slurm_dir(results, profile).join("submissions.jsonl");
    let Ok(text) = std::fs::read_to_string(&p) else {
        return Vec::new();
    };
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .filter_map(|(i, l)| match serde_json::from_str(l) {
            Ok(s) => Some(s),
            Err(e) => {
                eprintln!("warning: {}: line {}: {e}; ignored", p.display(), i + 1);
                None
            }
        })
        .collect()
}

/// The latest submission of each key.
pub fn latest_submissions(results: &Path, profile: &str) -> BTreeMap<String, Submission> {
    let mut m = BTreeMap::new();
    for s in submissions(results, profile) {
        m.insert(s.key.clone(), s);
    }
    m
}

fn absolute(p: &Path) -> Result<PathBuf> {
    if p.is_absolute() {
        Ok(p.to_path_buf())
    } else {
        Ok(std::env::current_dir()?.join(p))
    }
}

/// Writes the task files of `jobs` and submits them as one array; returns the submissions.
pub fn submit(
    results: &Path,
    profile: &str,
    jobs: &[Keyed],
    opts: &SlurmOptions,
) -> Result<Vec<Submission>> {
    if jobs.is_empty() {
        return Ok(Vec::new());
    }
    let results = absolute(results)?;
    let dir = slurm_dir(&results, profile);
    for sub in ["jobs", "logs", "arrays"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(|error| SlurmError::Create {
            path: dir.join(sub),
            error,
        })?;
    }
    for k in jobs {
        let t = TaskFile {
            profile: profile.into(),
            key: k.key.clone(),
            job: k.job.clone(),
            inputs: k.inputs.clone(),
        };
        let p = task_file_path(&results, profile, &k.key);
        let bytes = serde_json::to_vec_pretty(&t)?;
        crate::atomic::write(&p, |w| w.write_all(&bytes))?;
    }
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let list = dir.join("arrays").join(format!("{stamp}.keys"));
    let keys: String = jobs.iter().map(|k| format!("{}\n", k.key)).collect();
    crate::atomic::write(&list, |w| w.write_all(keys.as_bytes()))?;
    let binary = absolute(&opts.binary)?;
    let script = dir.join("arrays").join(format!("{stamp}.sh"));
    let script_text = format!(
        "#!/bin/bash\n\
             # rakedem: one pipeline job per array task (written by `replicate all --executor slurm`).\n\
             set -euo pipefail\n\
             key=$(sed -n \"$((SLURM_ARRAY_TASK_ID + 1))p\" {list})\n\
             exec {bin} job \"$key\" --profile {profile} --results {results}\n",
        list = sh_quote(&list),
        bin = sh_quote(&binary),
        profile = sh_quote(Path::new(profile)),
        results = sh_quote(&results),
    );
    crate::atomic::write(&script, |w| w.write_all(script_text.as_bytes()))?;
    let logs = dir.join("logs");
    let mut cmd = Command::new("sbatch");
    cmd.arg("--parsable")
        .arg(format!(
            "--array=0-{}%{}",
            jobs.len() - 1,
            opts.max_parallel.max(1)
        ))
        .arg(format!("--job-name=rakedem-{profile}"))
        .arg(format!("--cpus-per-task={}", opts.cpus_per_task.max(1)))
        .arg(format!("--output={}/%A_%a.log", logs.display()))
        .arg(format!("--chdir={}", std::env::current_dir()?.display()));
    if let Some(p) = &opts.partition {
        cmd.arg(format!("--partition={p}"));
    }
    cmd.args(&opts.sbatch_args).arg(&script);
    let out = cmd.output().map_err(SlurmError::Sbatch)?;
    if !out.status.success() {
        return Err(SlurmError::SbatchFailed {
            status: out.status,
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    // `--parsable` prints `jobid` or `jobid;cluster`.
    let array = stdout
        .trim()
        .split(';')
        .next()
        .filter(|s| !s.is_empty() && s.chars().all(|c| c.is_ascii_digit()))
        .ok_or_else(|| SlurmError::NoJobId {
            printed: stdout.trim().to_string(),
        })?
        .to_string();
    let now = (stamp / 1_000_000_000) as u64;
    let subs: Vec<Submission> = jobs
        .iter()
        .enumerate()
        .map(|(i, k)| Submission {
            key: k.key.clone(),
            stage: k.job.stage.clone(),
            label: k.job.label(),
            array: array.clone(),
            task: i,
            log: logs.join(format!("{array}_{i}.log")),
            submitted: now,
        })
        .collect();
    let rec = dir.join("submissions.jsonl");
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&rec)
        .map_err(|error| SlurmError::Open {
            path: rec.clone(),
            error,
        })?;
    let mut text = String::new();
    for s in &subs {
        text.push_str(&serde_json::to_string(s)?);
        text.push('\n');
    }
    f.write_all(text.as_bytes())?;
    f.sync_all()?;
    Ok(subs)
}

/// Quotes a path for bash.
fn sh_quote(p: &Path) -> String {
    format!("'{}'", p.display().to_string().replace('\'', r"'\''"))
}

/// States of the given tasks: `squeue -t all -r` first, `sacct` for the ones it has forgotten.
/// An error only when neither command can be run at all.
pub fn task_states(subs: &[&Submission]) -> Result<BTreeMap<String, TaskState>> {
    let mut out = BTreeMap::new();
    if subs.is_empty() {
        return Ok(out);
    }
    let mut arrays: Vec<&str> = subs.iter().map(|s| s.array.as_str()).collect();
    arrays.sort();
    arrays.dedup();
    let sq = Command::new("squeue")
        .args(["-h", "-r", "-t", "all", "-o", "%i %T %r", "-j"])
        .arg(arrays.join(","))
        .output();
    let mut ran_any = false;
    if let Ok(o) = &sq {
        ran_any = true;
        // squeue exits 1 when no id of the list is known any more; its output is then empty.
        for line in String::from_utf8_lossy(&o.stdout).lines() {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() < 2 {
                continue;
            }
            out.insert(f[0].to_string(), parse_state(f[1], f.get(2).copied()));
        }
    }
    let missing: Vec<&&Submission> = subs
        .iter()
        .filter(|s| !out.contains_key(&s.task_id()))
        .collect();
    if !missing.is_empty() {
        let mut ids: Vec<String> = missing.iter().map(|s| s.array.clone()).collect();
        ids.sort();
        ids.dedup();
        if let Ok(o) = Command::new("sacct")
            .args(["-n", "-P", "-X", "-o", "JobID,State", "-j"])
            .arg(ids.join(","))
            .output()
        {
            ran_any = true;
            if o.status.success() {
                for line in String::from_utf8_lossy(&o.stdout).lines() {
                    let mut f = line.split('|');
                    if let (Some(id), Some(st)) = (f.next(), f.next()) {
                        // `CANCELLED by 0` → CANCELLED.
                        let st = st.split_whitespace().next().unwrap_or("");
                        out.entry(id.to_string())
                            .or_insert_with(|| parse_state(st, None));
                    }
                }
            }
        }
    }
    if !ran_any {
        return Err(SlurmError::NoSlurm);
    }
    for s in subs {
        out.entry(s.task_id()).or_insert(TaskState::Unknown);
    }
    Ok(out)
}

fn parse_state(state: &str, reason: Option<&str>) -> TaskState {
    match state {
        "PENDING" | "REQUEUED" | "REQUEUE_HOLD" | "REQUEUE_FED" | "RESV_DEL_HOLD" | "SUSPENDED"
        | "STOPPED" | "RESIZING" => TaskState::Pending(reason.unwrap_or(state).to_string()),
        "RUNNING" | "CONFIGURING" | "COMPLETING" | "STAGE_OUT" | "SIGNALING" => TaskState::Running,
        other => TaskState::Ended {
            state: other.to_string(),
            ok: other == "COMPLETED",
        },
    }
}

/// `replicate job KEY`: runs one job from its task file into the store. Returns the job
/// directory. Idempotent: a job already in the store is not run again.
pub fn run_task(results: &Path, profile: Option<&str>, key: &str) -> Result<PathBuf> {
    let path = find_task_file(results, profile, key)?;
    let bytes = std::fs::read(&path).map_err(|error| SlurmError::Read {
        path: path.clone(),
        error,
    })?;
    let t: TaskFile = serde_json::from_slice(&bytes).map_err(|error| SlurmError::NotATaskFile {
        path: path.clone(),
        error,
    })?;
    let computed = key::sha256_hex(key::canonical(&t.inputs).as_bytes());
    if computed != t.key || !t.key.starts_with(key) {
        return Err(SlurmError::Altered {
            path,
            computed,
            key: t.key,
        });
    }
    let engine = t
        .inputs
        .get("engine")
        .and_then(|v| v.as_str())
        .unwrap_or("");
    if engine != key::ENGINE_FINGERPRINT {
        return Err(SlurmError::OtherEngine {
            path,
            engine: engine.to_string(),
        });
    }
    let store = super::store::Store::open_task(results)?;
    if let Ok(true) = store.verify(&t.profile, &t.job.stage, &t.key) {
        eprintln!(
            "{} {} is already in the store; nothing to do",
            t.job.stage,
            t.job.label()
        );
        return Ok(store.job_dir(&t.profile, &t.job.stage, &t.key));
    }
    let threads = std::env::var("SLURM_CPUS_PER_TASK")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .unwrap_or_else(crate::parallel::cores);
    let k = Keyed {
        job: t.job,
        key: t.key,
        inputs: t.inputs,
    };
    eprintln!(
        "running {} {} (key {}) on {} threads",
        k.job.stage,
        k.job.label(),
        &k.key[..16],
        threads
    );
    let (_, dest) = super::execute::execute(&store, &t.profile, &k, threads)?;
    eprintln!("stored in {}", dest.display());
    Ok(dest)
}

/// The task file of a key (or unique key prefix), in the named profile or any.
pub fn find_task_file(results: &Path, profile: Option<&str>, key: &str) -> Result<PathBuf> {
    if key.len() < 8 || !key.chars().all(|c| c.is_ascii_hexdigit()) {
        return Err(SlurmError::NotAKey { key: key.into() });
    }
    let base = results.join(".slurm");
    let profiles: Vec<String> = match profile {
        Some(p) => vec![p.to_string()],
        None => std::fs::read_dir(&base)
            .map(|rd| {
                rd.filter_map(|e| e.ok())
                    .map(|e| e.file_name().to_string_lossy().to_string())
                    .filter(|n| n != "tmp")
                    .collect()
            })
            .unwrap_or_default(),
    };
    let mut found = Vec::new();
    for p in &profiles {
        if let Ok(rd) = std::fs::read_dir(base.join(p).join("jobs")) {
            for e in rd.filter_map(|e| e.ok()) {
                let n = e.file_name().to_string_lossy().to_string();
                if n.ends_with(".json") && n.starts_with(key) {
                    found.push(e.path());
                }
            }
        }
    }
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(SlurmError::NoTaskFile {
            key: key.into(),
            base,
        }),
        _ => Err(SlurmError::Ambiguous {
            key: key.into(),
            found,
        }),
    }
}

/// Resubmits single jobs by key (or key prefix), each as its own one-task array.
pub fn resubmit(
    results: &Path,
    profile: &str,
    keys: &[String],
    opts: &SlurmOptions,
) -> Result<Vec<Submission>> {
    let store = super::store::Store::open_read(results);
    let latest = latest_submissions(results, profile);
    let mut jobs = Vec::new();
    for key in keys {
        let p = find_task_file(results, Some(profile), key)?;
        let t: TaskFile = serde_json::from_slice(&std::fs::read(&p)?).map_err(|error| {
            SlurmError::BadTaskFile {
                path: p.clone(),
                error,
            }
        })?;
        if let Ok(true) = store.verify(profile, &t.job.stage, &t.key) {
            eprintln!(
                "{} {} is in the store; not resubmitted",
                t.job.stage,
                t.job.label()
            );
            continue;
        }
        if let Some(s) = latest.get(&t.key)
            && let Some(st) = task_states(&[s])?.get(&s.task_id())
            && st.in_flight()
        {
            eprintln!(
                "{} {}: task {} is still {:?}; not resubmitted",
                t.job.stage,
                t.job.label(),
                s.task_id(),
                st
            );
            continue;
        }
        jobs.push(Keyed {
            job: t.job,
            key: t.key,
            inputs: t.inputs,
        });
    }
    let mut all = Vec::new();
    for k in jobs {
        all.extend(submit(results, profile, std::slice::from_ref(&k), opts)?);
    }
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_parse_as_slurm_documents_them() {
        assert_eq!(
            parse_state("PENDING", Some("JobArrayTaskLimit")),
            TaskState::Pending("JobArrayTaskLimit".into())
        );
        assert_eq!(parse_state("RUNNING", None), TaskState::Running);
        assert_eq!(
            parse_state("COMPLETED", None),
            TaskState::Ended {
                state: "COMPLETED".into(),
                ok: true
            }
        );
        for s in [
            "FAILED",
            "CANCELLED",
            "TIMEOUT",
            "NODE_FAIL",
            "OUT_OF_MEMORY",
        ] {
            assert_eq!(
                parse_state(s, None),
                TaskState::Ended {
                    state: s.into(),
                    ok: false
                }
            );
        }
    }

    #[test]
    fn quoting_survives_quotes_and_spaces() {
        assert_eq!(sh_quote(Path::new("/a b/c'd")), r"'/a b/c'\''d'");
    }
}
