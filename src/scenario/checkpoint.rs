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

use anyhow::{Context, Result};
use serde::{Serialize, de::DeserializeOwned};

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
    pub fn load<P: DeserializeOwned>(&self) -> Result<Option<(EngineState, P)>> {
        let bytes = match fs::read(&self.path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e).with_context(|| format!("reading {}", self.path.display())),
        };
        let (state, caller) = dem::checkpoint::decode(&bytes)
            .with_context(|| format!("checkpoint {}", self.path.display()))?;
        let block: Block<serde_json::Value> = serde_json::from_slice(&caller)
            .with_context(|| format!("checkpoint {}: damaged", self.path.display()))?;
        if block.tag != self.tag {
            anyhow::bail!(
                "checkpoint {} belongs to another run ({:.16}…, this one {:.16}…): remove it, or \
                 run without resuming",
                self.path.display(),
                block.tag,
                self.tag
            );
        }
        let progress = serde_json::from_value(block.progress).with_context(|| {
            format!(
                "checkpoint {}: the scenario's progress does not read back",
                self.path.display()
            )
        })?;
        Ok(Some((state, progress)))
    }

    /// Saves the simulation's state and the scenario's progress now.
    pub fn save(&mut self, sim: &Simulation, progress: &impl Serialize) -> Result<()> {
        let caller = serde_json::to_vec(&Block {
            tag: self.tag.clone(),
            progress,
        })?;
        let bytes = dem::checkpoint::encode(&sim.state(), &caller);
        crate::atomic::write_atomic(&self.path, |w| w.write_all(&bytes))?;
        self.last = Instant::now();
        self.saved += 1;
        Ok(())
    }

    /// Removes the checkpoint (the run it belongs to has finished).
    pub fn remove(&self) -> Result<()> {
        match fs::remove_file(&self.path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(e) => Err(e).with_context(|| format!("removing {}", self.path.display())),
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
) -> Result<()> {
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
) -> Result<(Simulation, P)> {
    if let Some(ck) = ck
        && let Some((state, progress)) = ck.load::<P>()?
    {
        let sim = Simulation::restore(spec, state)
            .with_context(|| format!("continuing from {}", ck.path().display()))?;
        return Ok((sim, progress));
    }
    Ok((Simulation::new(spec)?, start))
}
