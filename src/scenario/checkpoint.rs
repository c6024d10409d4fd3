//! Checkpoints inside a run: a scenario's loop advances the simulation through [`advance`],
//! which saves the engine state ([`crate::dem::checkpoint`]) together with the scenario's own
//! progress whenever the wall-clock interval has passed, and a rerun continues from the last
//! one. The progress a scenario passes is its loop state *before* the current target time
//! (what the loop needs to take up the same target again), so a run continued from any
//! checkpoint takes exactly the steps and samples of a run never interrupted.
//!
//! Files are written atomically (a temporary name beside the checkpoint, fsync, rename, fsync
//! of the directory): a run killed while writing keeps the previous checkpoint.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::{Serialize, de::DeserializeOwned};

use super::error::{CheckpointError, RunError};
use crate::dem::{self, EngineState, Simulation, SimulationSpec};

/// Where and how often a run saves its state.
#[derive(Debug)]
pub struct Checkpointer {
    path: PathBuf,
    every: Duration,
    last: Instant,
    saved: usize,
    /// What the checkpoint belongs to (e.g. the SHA-256 of the scenario): a checkpoint with
    /// another tag is refused.
    tag: String,
}

/// The caller's block of a checkpoint file.
#[derive(Serialize, serde::Deserialize)]
struct Block<P> {
    tag: String,
    progress: P,
}

impl Checkpointer {
    /// Checkpoints into `path` every `every` of wall-clock time.
    pub fn new(path: impl Into<PathBuf>, every: Duration) -> Self {
        Checkpointer {
            path: path.into(),
            every,
            last: Instant::now(),
            saved: 0,
            tag: String::new(),
        }
    }

    /// Ties the checkpoints to `tag` (a hash of what is being run): loading a checkpoint made
    /// under another tag is an error.
    pub fn with_tag(mut self, tag: impl Into<String>) -> Self {
        self.tag = tag.into();
        self
    }

    /// The checkpoint file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Checkpoints written by this run so far.
    pub fn saved(&self) -> usize {
        self.saved
    }

    /// Whether the interval has passed since the start or the last checkpoint.
    fn due(&self) -> bool {
        self.last.elapsed() >= self.every
    }

    /// The last checkpoint, if there is one: the engine state and the scenario's progress.
    /// A damaged file, another format or another engine build is an error that names the file.
    pub fn load<P: DeserializeOwned>(&self) -> Result<Option<(EngineState, P)>, CheckpointError> {
        let path = || self.path.clone();
        let bytes = match fs::read(&self.path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(error) => {
                return Err(CheckpointError::Read {
                    path: path(),
                    error,
                });
            }
        };
        let (state, caller) =
            dem::checkpoint::decode(&bytes).map_err(|error| CheckpointError::Unusable {
                path: path(),
                error,
            })?;
        let block: Block<serde_json::Value> =
            serde_json::from_slice(&caller).map_err(|error| CheckpointError::Damaged {
                path: path(),
                error,
            })?;
        if block.tag != self.tag {
            return Err(CheckpointError::OtherRun {
                path: path(),
                found: block.tag,
                ours: self.tag.clone(),
            });
        }
        let progress =
            serde_json::from_value(block.progress).map_err(|error| CheckpointError::Progress {
                path: path(),
                error,
            })?;
        Ok(Some((state, progress)))
    }

    /// Saves the simulation's state and the scenario's progress now.
    pub fn save(
        &mut self,
        sim: &Simulation,
        progress: &impl Serialize,
    ) -> Result<(), CheckpointError> {
        let caller = serde_json::to_vec(&Block {
            tag: self.tag.clone(),
            progress,
        })
        .map_err(CheckpointError::Encode)?;
        let bytes = dem::checkpoint::encode(&sim.state(), &caller);
        crate::atomic::write(&self.path, |w| w.write_all(&bytes))?;
        self.last = Instant::now();
        self.saved += 1;
        Ok(())
    }

    /// Removes the checkpoint (the run it belongs to has finished).
    pub fn remove(&self) -> Result<(), CheckpointError> {
        match fs::remove_file(&self.path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(error) => Err(CheckpointError::Remove {
                path: self.path.clone(),
                error,
            }),
        }
    }
}

/// Steps `sim` until `time() >= t` (to within half a step, as [`Simulation::run_until`]),
/// saving a checkpoint with `progress` whenever one is due.
pub fn advance(
    sim: &mut Simulation,
    t: f64,
    ck: &mut Option<&mut Checkpointer>,
    progress: &impl Serialize,
) -> Result<(), RunError> {
    let Some(ck) = ck else {
        sim.run_until(t)?;
        return Ok(());
    };
    loop {
        sim.run_while(|s| s.time() + 0.5 * s.dt() < t && !ck.due())?;
        if sim.time() + 0.5 * sim.dt() >= t {
            return Ok(());
        }
        ck.save(sim, progress)?;
    }
}

/// A fresh simulation of `spec`, or the one continued from the checkpoint, with the
/// scenario's progress (`start` for a fresh one).
pub fn start<P: DeserializeOwned>(
    spec: SimulationSpec,
    ck: &Option<&mut Checkpointer>,
    start: P,
) -> Result<(Simulation, P), RunError> {
    if let Some(ck) = ck
        && let Some((state, progress)) = ck.load::<P>()?
    {
        let sim = Simulation::restore(spec, state).map_err(|error| CheckpointError::Restore {
            path: ck.path().to_path_buf(),
            error,
        })?;
        return Ok((sim, progress));
    }
    Ok((Simulation::new(spec)?, start))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sim() -> Simulation {
        let bed = crate::bench::poured_lattice(4, 1).unwrap();
        Simulation::new(crate::bench::pushed_bed_spec(4, bed)).unwrap()
    }

    /// The messages are those the command line printed when these were `anyhow` chains.
    #[test]
    fn a_checkpoint_that_cannot_be_used_is_refused_with_its_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.ckpt");
        let shown = path.display();
        let mut ck = Checkpointer::new(&path, Duration::MAX).with_tag("a".repeat(64));
        assert!(ck.load::<u32>().unwrap().is_none());
        ck.save(&sim(), &7u32).unwrap();
        assert_eq!(ck.load::<u32>().unwrap().map(|(_, p)| p), Some(7));

        let e = ck.load::<String>().unwrap_err();
        let want = format!("checkpoint {shown}: the scenario's progress does not read back: ");
        assert!(e.to_string().starts_with(&want), "{e}");
        assert!(!e.is_unusable());

        let other = Checkpointer::new(&path, Duration::MAX).with_tag("b".repeat(64));
        let e = other.load::<u32>().unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "checkpoint {shown} belongs to another run (aaaaaaaaaaaaaaaa…, this one \
                 bbbbbbbbbbbbbbbb…): remove it, or run without resuming"
            )
        );
        assert!(!e.is_unusable());

        std::fs::write(&path, b"not a checkpoint").unwrap();
        let e = ck.load::<u32>().unwrap_err();
        let want = format!("checkpoint {shown}: not a rakedem checkpoint, or a damaged one (");
        assert!(e.to_string().starts_with(&want), "{e}");
        assert!(e.is_unusable());
        let run = RunError::from(e);
        assert!(run.is_unusable_checkpoint() && !run.is_blow_up());

        ck.remove().unwrap();
        assert!(!path.exists());
        ck.remove().unwrap();
    }
}
