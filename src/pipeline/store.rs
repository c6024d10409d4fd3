//! The store: `results/<profile>/<stage>/<key>/` per job (its `result.json`, the final snapshot
//! and a `manifest.json`), `results/<profile>/<stage>/summary.json` per stage, a lock against
//! concurrent writers, and atomic moves so that nothing half-written is ever read.
//!
//! A job is written into `results/.tmp/<key>.<pid>/` and renamed into place in one step once
//! complete (its manifest last). A killed run leaves at most a temporary directory, removed by
//! the next run. On reuse the output's SHA-256 is checked against the manifest; a mismatch is
//! reported and the job rerun, never used.

use serde::{Deserialize, Serialize};
use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::key::sha256_hex;

/// What a job's directory holds besides its output.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    /// The cache key.
    pub key: String,
    /// Stage and job label.
    pub stage: String,
    pub label: String,
    /// The object the key hashes.
    pub inputs: serde_json::Value,
    /// SHA-256 of each output file, by name (`result.json`; the key part of the entry).
    pub outputs: std::collections::BTreeMap<String, String>,
    /// SHA-256 of auxiliary files (the final snapshot), by name; may be absent on disk.
    pub artifacts: std::collections::BTreeMap<String, String>,
    /// Wall time [s] and threads of the run; a job continued from a checkpoint adds its
    /// earlier segments' time, each up to its last checkpoint (`execute`).
    pub seconds: f64,
    pub threads: usize,
    /// Versions: rakedem, rustc target, engine fingerprint.
    pub versions: std::collections::BTreeMap<String, String>,
    /// `<stage>/<key>` of the stored job whose outputs this one's are, copied because both run
    /// the same simulation ([`super::key::simulation_key`]); its `seconds` is then the copy's
    /// (the run's own are the twin's). Absent for a job that ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twin_of: Option<String>,
}

/// The store of one results directory.
pub struct Store {
    pub root: PathBuf,
    /// Where jobs are written before they are moved into place.
    tmp: PathBuf,
    _lock: Option<File>,
    /// Wall-clock interval between a running job's checkpoints (see [`Store::checkpoint`]).
    pub checkpoint_every: Duration,
}

/// A stored job that cannot be used: its directory exists but its manifest or outputs do not
/// check out (the job is rerun with a warning).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StoreError {
    /// No readable `manifest.json` in the job's directory.
    #[error("{} has no readable manifest", .dir.display())]
    NoManifest { dir: PathBuf },
    /// The manifest records another cache key than the directory's name.
    #[error("{}: manifest key {found} is not the directory's key {key}", .dir.display())]
    KeyMismatch {
        dir: PathBuf,
        found: String,
        key: String,
    },
    /// An output whose bytes no longer match the SHA-256 in the manifest.
    #[error("{}: {name} no longer matches its recorded hash", .dir.display())]
    Changed { dir: PathBuf, name: String },
    /// An output named in the manifest that is not there.
    #[error("{}: {name} is missing", .dir.display())]
    Missing { dir: PathBuf, name: String },
}

/// A checkpoint interval that cannot be used (`RAKEDEM_CHECKPOINT_EVERY`, `--checkpoint-every`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntervalError {
    /// Not a duration (humantime's reason).
    #[error("not a duration ({0}): write e.g. 30s or 10m")]
    NotADuration(String),
    /// Shorter than 1 ms (the text as given).
    #[error("{0} is too short: checkpoints need an interval of at least 1ms")]
    TooShort(String),
}

/// Why the store cannot be opened or written: the step and the path at fault. A variant that
/// wraps another error says its text in its own message and does not also give it as its
/// `source` (a printed chain would repeat it); a transparent variant is the inner error
/// unchanged.
#[derive(Debug, thiserror::Error)]
pub enum StoreIoError {
    /// A directory or file that cannot be created.
    #[error("creating {}: {error}", .path.display())]
    Create {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The lock file cannot be opened.
    #[error("opening {}: {error}", .path.display())]
    Open {
        path: PathBuf,
        error: std::io::Error,
    },
    /// Another process holds the lock (`holder`: what its lock file says, e.g. `pid 123`).
    #[error(
        "{} is in use by another replicate process ({holder}); wait for it to finish \
         (the lock is released when that process ends, even if it is killed)",
        .root.display()
    )]
    Locked { root: PathBuf, holder: String },
    /// Taking the lock failed for another reason than another holder.
    #[error("locking the results directory: {0}")]
    Lock(std::io::Error),
    /// A directory that cannot be removed.
    #[error("removing {}: {error}", .path.display())]
    Remove {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A job directory that cannot be moved into place.
    #[error("moving {} into {}: {error}", .from.display(), .to.display())]
    Move {
        from: PathBuf,
        to: PathBuf,
        error: std::io::Error,
    },
    /// `RAKEDEM_CHECKPOINT_EVERY` holds `value`, which is not an interval.
    #[error("RAKEDEM_CHECKPOINT_EVERY = `{value}`: {error}")]
    Interval { value: String, error: IntervalError },
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Atomic(#[from] crate::atomic::AtomicError),
}

type Result<T, E = StoreIoError> = std::result::Result<T, E>;

/// The error of creating `path` (a directory or a file).
fn creating(path: &Path) -> impl FnOnce(std::io::Error) -> StoreIoError {
    let path = path.to_path_buf();
    move |error| StoreIoError::Create { path, error }
}

/// Where running jobs keep their checkpoints: never cleaned by a runner (a killed job continues
/// from its checkpoint on the next run, under the local or the Slurm executor), and each removed
/// when its job is committed.
const CHECKPOINTS: &str = ".checkpoints";

/// A job's last checkpoint ([`Store::checkpoint_progress`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckpointProgress {
    /// Steps taken at the checkpoint.
    pub steps: u64,
    /// Simulated time at the checkpoint [s].
    pub time: f64,
    /// When the checkpoint was written (its file's modification time).
    pub saved: Option<std::time::SystemTime>,
}

/// Default interval between checkpoints of a running job: a killed job loses at most this much
/// work, and saving costs a few milliseconds per 10,000 particles.
pub const DEFAULT_CHECKPOINT_EVERY: Duration = Duration::from_secs(300);

/// The checkpoint interval from `RAKEDEM_CHECKPOINT_EVERY` (e.g. `30s`, `10m`; Slurm tasks
/// inherit it from the submitting environment), else [`DEFAULT_CHECKPOINT_EVERY`].
pub fn checkpoint_every_from_env() -> Result<Duration> {
    match std::env::var("RAKEDEM_CHECKPOINT_EVERY") {
        Ok(v) => parse_checkpoint_interval(&v).map_err(|error| StoreIoError::Interval {
            value: v.clone(),
            error,
        }),
        Err(_) => Ok(DEFAULT_CHECKPOINT_EVERY),
    }
}

/// A checkpoint interval (`30s`, `10m`, `250ms`): positive, since a run that saves at every
/// chance would never take a step between two checkpoints.
pub fn parse_checkpoint_interval(s: &str) -> Result<Duration, IntervalError> {
    let d = humantime::parse_duration(s).map_err(|e| IntervalError::NotADuration(e.to_string()))?;
    if d < Duration::from_millis(1) {
        return Err(IntervalError::TooShort(s.into()));
    }
    Ok(d)
}

/// Temporary directories of the process holding the lock (removed when a new one takes it).
const TMP: &str = ".tmp";
/// Temporary directories of Slurm tasks, which write while the submitting runner holds the lock
/// or after it has exited; never cleaned by a runner, since a task may still be writing there.
const TASK_TMP: &str = ".slurm/tmp";

impl Store {
    /// Opens the store for reading only (no lock): `status`, `figures`, `check`.
    pub fn open_read(root: &Path) -> Store {
        Store {
            root: root.to_path_buf(),
            tmp: root.join(TMP),
            _lock: None,
            checkpoint_every: DEFAULT_CHECKPOINT_EVERY,
        }
    }

    /// Opens the store for one job run by a Slurm task (`replicate job KEY`): no lock, since
    /// the runner that submitted the task may hold it, and temporary directories apart from the
    /// runner's. Every write is still a complete directory renamed into place, so concurrent
    /// tasks and the runner never see each other's partial output.
    pub fn open_task(root: &Path) -> Result<Store> {
        let tmp = root.join(TASK_TMP);
        fs::create_dir_all(&tmp).map_err(creating(&tmp))?;
        Ok(Store {
            root: root.to_path_buf(),
            tmp,
            _lock: None,
            checkpoint_every: checkpoint_every_from_env()?,
        })
    }

    /// Opens the store for writing, taking `results/.lock`; a second writer gets a clear error.
    pub fn open_write(root: &Path) -> Result<Store> {
        fs::create_dir_all(root).map_err(creating(root))?;
        let lock_path = root.join(".lock");
        let f = fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true)
            .open(&lock_path)
            .map_err(|error| StoreIoError::Open {
                path: lock_path.clone(),
                error,
            })?;
        match f.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                let holder = fs::read_to_string(&lock_path).unwrap_or_default();
                return Err(StoreIoError::Locked {
                    root: root.to_path_buf(),
                    holder: holder.trim().to_string(),
                });
            }
            Err(fs::TryLockError::Error(e)) => {
                return Err(StoreIoError::Lock(e));
            }
        }
        let mut w = &f;
        f.set_len(0)?;
        writeln!(w, "pid {}", std::process::id())?;
        let store = Store {
            root: root.to_path_buf(),
            tmp: root.join(TMP),
            _lock: Some(f),
            checkpoint_every: checkpoint_every_from_env()?,
        };
        // Leftovers of killed runs: never read, removed (a checkpoint being written when the
        // run was killed, too; the checkpoint before it is intact).
        let tmp = store.tmp.clone();
        if tmp.exists() {
            fs::remove_dir_all(&tmp).map_err(|error| StoreIoError::Remove {
                path: tmp.clone(),
                error,
            })?;
        }
        if let Ok(rd) = fs::read_dir(root.join(CHECKPOINTS)) {
            for e in rd.flatten() {
                if e.path().extension().is_some_and(|x| x == "partial") {
                    fs::remove_file(e.path()).ok();
                }
            }
        }
        Ok(store)
    }

    /// Directory of a job.
    pub fn job_dir(&self, profile: &str, stage: &str, key: &str) -> PathBuf {
        self.root.join(profile).join(stage).join(&key[..16])
    }

    /// Path of a stage summary.
    pub fn summary_path(&self, profile: &str, stage: &str) -> PathBuf {
        self.root.join(profile).join(stage).join("summary.json")
    }

    /// The checkpointer of a job (its file under `.checkpoints/`, named by its key).
    pub fn checkpoint(&self, key: &str) -> Result<crate::scenario::Checkpointer> {
        let dir = self.root.join(CHECKPOINTS);
        fs::create_dir_all(&dir).map_err(creating(&dir))?;
        Ok(crate::scenario::Checkpointer::new(
            dir.join(format!("{}.ckpt", &key[..16])),
            self.checkpoint_every,
        )
        .with_tag(key))
    }

    /// How far a job not yet in the store has got: its checkpoint's step and simulated time
    /// and when it was saved. `None` without a checkpoint; the engine's error for one that cannot
    /// be read (damaged, or written by another engine: the next run starts the job afresh).
    pub fn checkpoint_progress(
        &self,
        key: &str,
    ) -> Option<Result<CheckpointProgress, crate::dem::CheckpointError>> {
        let path = self
            .root
            .join(CHECKPOINTS)
            .join(format!("{}.ckpt", &key[..16]));
        let bytes = fs::read(&path).ok()?;
        let saved = fs::metadata(&path).and_then(|m| m.modified()).ok();
        Some(
            crate::dem::checkpoint::decode(&bytes).map(|(state, _)| CheckpointProgress {
                steps: state.steps(),
                time: state.time(),
                saved,
            }),
        )
    }

    /// The processes on this machine that are running the job now: a runner's temporary
    /// directory for a job is named `<key>.<pid>.<nonce>` and is removed when the job is
    /// committed, so a directory whose process is alive (`/proc/<pid>`) is a job in flight.
    /// One left by a killed run names a process that is gone, and does not count.
    pub fn running_here(&self, key: &str) -> Vec<u32> {
        let Ok(dir) = fs::read_dir(&self.tmp) else {
            return Vec::new();
        };
        let mut pids: Vec<u32> = dir
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                let mut parts = name.split('.');
                (parts.next()? == &key[..16]).then_some(())?;
                parts.next()?.parse::<u32>().ok()
            })
            .filter(|pid| Path::new("/proc").join(pid.to_string()).exists())
            .collect();
        pids.sort_unstable();
        pids.dedup();
        pids
    }

    /// A fresh temporary directory for a job.
    pub fn temp_dir(&self, key: &str) -> Result<PathBuf> {
        let d = self
            .tmp
            .join(format!("{}.{}.{}", &key[..16], std::process::id(), nonce()));
        fs::create_dir_all(&d).map_err(creating(&d))?;
        Ok(d)
    }

    /// Moves a completed temporary job directory into place (replacing a stale one).
    ///
    /// What can fail comes before the rename, so that an error means the job is not in place:
    /// the job directory's entries are synced (its files are, by `write_hashed`), and so is
    /// the stage directory's entry in the profile's (new with a stage's first job). After the
    /// rename the job is committed; a failed fsync of the stage directory then only means the
    /// rename might not survive a power cut (a kill cannot undo it), so it is a warning, and the
    /// caller goes on to remove the job's checkpoint.
    pub fn commit(&self, tmp: &Path, profile: &str, stage: &str, key: &str) -> Result<PathBuf> {
        let dest = self.job_dir(profile, stage, key);
        let stage_dir = dest.parent().unwrap();
        fs::create_dir_all(stage_dir)?;
        File::open(tmp).and_then(|d| d.sync_all())?;
        crate::atomic::sync_parent(stage_dir)?;
        if dest.exists() {
            let trash = self.tmp.join(format!(
                "old.{}.{}.{}",
                &key[..16],
                std::process::id(),
                nonce()
            ));
            fs::rename(&dest, &trash)?;
            fs::remove_dir_all(&trash).ok();
        }
        fs::rename(tmp, &dest).map_err(|error| StoreIoError::Move {
            from: tmp.to_path_buf(),
            to: dest.clone(),
            error,
        })?;
        if let Err(e) = crate::atomic::sync_parent(&dest) {
            eprintln!("warning: job {} is in place, but {e}", dest.display());
        }
        Ok(dest)
    }

    /// The manifest of a job, if its directory is complete.
    pub fn manifest(&self, profile: &str, stage: &str, key: &str) -> Option<Manifest> {
        let p = self.job_dir(profile, stage, key).join("manifest.json");
        serde_json::from_slice(&fs::read(p).ok()?).ok()
    }

    /// Whether a job's stored outputs match their manifest: `Ok(true)` fresh, `Ok(false)` not
    /// stored, `Err(reason)` stored but corrupt (to be rerun with a warning).
    pub fn verify(&self, profile: &str, stage: &str, key: &str) -> Result<bool, StoreError> {
        let dir = self.job_dir(profile, stage, key);
        if !dir.exists() {
            return Ok(false);
        }
        let Some(m) = self.manifest(profile, stage, key) else {
            return Err(StoreError::NoManifest { dir });
        };
        if m.key != key {
            return Err(StoreError::KeyMismatch {
                dir,
                found: m.key,
                key: key.into(),
            });
        }
        for (name, hash) in &m.outputs {
            match fs::read(dir.join(name)) {
                Ok(b) if sha256_hex(&b) == *hash => {}
                Ok(_) => {
                    return Err(StoreError::Changed {
                        dir,
                        name: name.clone(),
                    });
                }
                Err(_) => {
                    return Err(StoreError::Missing {
                        dir,
                        name: name.clone(),
                    });
                }
            }
        }
        Ok(true)
    }

    /// All manifests of a stage (to explain why a job is stale).
    pub fn manifests_of(&self, profile: &str, stage: &str) -> Vec<Manifest> {
        let dir = self.root.join(profile).join(stage);
        let mut out = Vec::new();
        if let Ok(rd) = fs::read_dir(&dir) {
            let mut paths: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
            paths.sort();
            for p in paths {
                if let Ok(b) = fs::read(p.join("manifest.json"))
                    && let Ok(m) = serde_json::from_slice(&b)
                {
                    out.push(m);
                }
            }
        }
        out
    }

    /// Every stored job of a profile, of every stage and engine, by its simulation key
    /// ([`super::key::simulation_key`]): `(stage, key)` in path order. A job stale under its own
    /// key (planned from another summary) still holds its simulation's outputs. Unchecked here:
    /// [`super::execute::copy_twin`] verifies the one it copies.
    pub fn simulations(
        &self,
        profile: &str,
    ) -> std::collections::BTreeMap<String, Vec<(String, String)>> {
        let mut out: std::collections::BTreeMap<String, Vec<(String, String)>> = Default::default();
        let Ok(rd) = fs::read_dir(self.root.join(profile)) else {
            return out;
        };
        let mut stages: Vec<String> = rd
            .filter_map(|e| e.ok())
            .filter(|e| e.path().is_dir())
            .filter_map(|e| e.file_name().into_string().ok())
            .collect();
        stages.sort();
        for stage in stages {
            for m in self.manifests_of(profile, &stage) {
                if let Some(sk) = super::key::simulation_key(&m.inputs) {
                    out.entry(sk).or_default().push((stage.clone(), m.key));
                }
            }
        }
        out
    }

    /// Writes a stage summary atomically; returns the content hash.
    pub fn write_summary(&self, profile: &str, stage: &str, bytes: &[u8]) -> Result<String> {
        let p = self.summary_path(profile, stage);
        fs::create_dir_all(p.parent().unwrap())?;
        crate::atomic::write(&p, |w| w.write_all(bytes))?;
        Ok(sha256_hex(bytes))
    }
}

fn nonce() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0)
}

/// Writes bytes to `dir/name` and returns their SHA-256. Only into a job's temporary directory
/// ([`Store::temp_dir`]), which [`Store::commit`] renames into place whole: the directory is the
/// atomic unit, so the file itself needs no temporary name.
pub fn write_hashed(dir: &Path, name: &str, bytes: &[u8]) -> Result<String> {
    let p = dir.join(name);
    let mut f = File::create(&p).map_err(creating(&p))?;
    f.write_all(bytes)?;
    f.sync_all()?;
    Ok(sha256_hex(bytes))
}
