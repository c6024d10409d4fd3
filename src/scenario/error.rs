//! The errors of `scenario`:
//! - [`SpecError`]: why a raking or angle-of-repose specification cannot become an engine
//!   specification ([`super::RakeSpec::simulation_spec`], [`super::DropSpec::simulation_spec`]):
//!   the key and the value at fault, or why its particles cannot be generated;
//! - [`CheckpointError`]: a checkpoint that cannot be read, continued, written or removed
//!   ([`super::checkpoint`]), with its path;
//! - [`RunError`]: why a run of a scenario failed (any of the above, the engine's error, or a
//!   measurement that cannot be made);
//! - [`FileError`]: a scenario file that cannot be read or parsed ([`super::read_any`]);
//! - [`BedScenarioError`]: a scenario file that gives no bed measurement
//!   ([`super::bed_measurement`]).
//!
//! A variant that wraps another error says its text in its own message, so it does not also give
//! it as its `source` (a printed chain would repeat it); a transparent variant is the inner error
//! unchanged. The messages are those the command line printed before these types, to the letter.

use std::path::PathBuf;

use super::file::KeyError;
use crate::analysis::MeasureError;
use crate::atomic::AtomicError;
use crate::dem::{EngineError, GenerateError, MaterialError};

/// A raking or angle-of-repose specification that cannot be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecError {
    /// A property of the `powder` or `steel` material.
    #[error("{which}.{error}")]
    Material {
        which: &'static str,
        error: MaterialError,
    },
    /// The diameter distribution.
    #[error("diameter: {0}")]
    Diameter(GenerateError),
    /// A length [m], speed [m/s] or time [s] that must be positive.
    #[error("{key} = {value} must be positive")]
    NotPositive { key: &'static str, value: f64 },
    /// A `blade_mount` parameter that must be positive.
    #[error("blade_mount.{key} = {value} must be positive")]
    MountNotPositive { key: &'static str, value: f64 },
    /// A negative `blade_mount.damping_ratio`.
    #[error("blade_mount.damping_ratio = {0} must be >= 0")]
    MountDamping(f64),
    /// A blade gap [m] below the platform.
    #[error("gap = {0} puts the blade below the platform; it must be >= 0")]
    NegativeGap(f64),
    /// A largest diameter [m] over half the box's width or height [m].
    #[error(
        "largest diameter {dmax:.3e} m is too large for the box (width {width:.3e} m, height \
         {height:.3e} m)"
    )]
    TooLarge { dmax: f64, width: f64, height: f64 },
    /// No particles.
    #[error("count must be positive")]
    NoParticles,
    /// A dish radius [m] below 5 largest diameters.
    #[error("dish radius {radius:.3e} m is less than 5 largest diameters: more particles needed")]
    SmallDish { radius: f64 },
    /// A pour method's parameter out of its range.
    #[error(transparent)]
    Method(#[from] MethodError),
    /// The particles cannot be generated in their region.
    #[error(transparent)]
    Generate(#[from] GenerateError),
}

/// A parameter of a [`super::PourMethod`] outside its range ([`super::PourMethod::check`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("method.{key} is {value}: {why}")]
pub struct MethodError {
    /// The key below `method`: `drop_ratio`, `outlet_diameters`, `radius_ratio`, `lift_speed`.
    pub key: &'static str,
    /// The value given.
    pub value: f64,
    /// What the value must be.
    pub why: &'static str,
}

impl SpecError {
    /// The error of material `which` (`powder` or `steel`).
    pub(crate) fn material(which: &'static str) -> impl FnOnce(MaterialError) -> SpecError {
        move |error| SpecError::Material { which, error }
    }
}

/// A checkpoint that cannot be read, continued, written or removed. `path` is the checkpoint
/// file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file exists but cannot be read.
    #[error("reading {}: {error}", .path.display())]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    /// Not an engine checkpoint of this build: damaged, of another format, or written by
    /// another engine (fingerprint).
    #[error("checkpoint {}: {error}", .path.display())]
    Unusable {
        path: PathBuf,
        error: crate::dem::CheckpointError,
    },
    /// The engine's checkpoint holds a caller's block that does not read as one.
    #[error("checkpoint {}: damaged: {error}", .path.display())]
    Damaged {
        path: PathBuf,
        error: serde_json::Error,
    },
    /// A checkpoint made under another tag (`found`; this run's is `ours`).
    #[error(
        "checkpoint {} belongs to another run ({found:.16}…, this one {ours:.16}…): remove it, or \
         run without resuming",
        .path.display()
    )]
    OtherRun {
        path: PathBuf,
        found: String,
        ours: String,
    },
    /// The scenario's progress in the checkpoint does not decode as the scenario's loop state.
    #[error(
        "checkpoint {}: the scenario's progress does not read back: {error}",
        .path.display()
    )]
    Progress {
        path: PathBuf,
        error: serde_json::Error,
    },
    /// The engine refuses the state of the checkpoint for the run's specification.
    #[error("continuing from {}: {error}", .path.display())]
    Restore { path: PathBuf, error: EngineError },
    /// The scenario's progress cannot be encoded.
    #[error(transparent)]
    Encode(serde_json::Error),
    /// The checkpoint cannot be written.
    #[error(transparent)]
    Write(#[from] AtomicError),
    /// The checkpoint cannot be removed.
    #[error("removing {}: {error}", .path.display())]
    Remove {
        path: PathBuf,
        error: std::io::Error,
    },
}

impl CheckpointError {
    /// Whether the file is no engine checkpoint of this build (damaged, another format or
    /// another engine): not the state of the run, which can only start again.
    pub fn is_unusable(&self) -> bool {
        matches!(self, CheckpointError::Unusable { .. })
    }
}

/// Why a run of a scenario (an experiment's, or an explicit file's loop) failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The experiment's specification cannot be simulated.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// The engine refused the specification or stopped the run.
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// A checkpoint that cannot be continued from or saved.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The run's measurement cannot be made.
    #[error(transparent)]
    Measure(#[from] MeasureError),
}

impl RunError {
    /// Whether the engine blew up (in the run, or in the first step of a continued one).
    pub fn is_blow_up(&self) -> bool {
        matches!(
            self,
            RunError::Engine(EngineError::BlowUp { .. })
                | RunError::Checkpoint(CheckpointError::Restore {
                    error: EngineError::BlowUp { .. },
                    ..
                })
        )
    }

    /// Whether the run's checkpoint is no engine checkpoint of this build
    /// ([`CheckpointError::is_unusable`]).
    pub fn is_unusable_checkpoint(&self) -> bool {
        matches!(self, RunError::Checkpoint(e) if e.is_unusable())
    }
}

/// A scenario file that cannot be read, or does not parse or validate. `path` is the file.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file cannot be read.
    #[error("reading {}: {error}", .path.display())]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The file does not parse or validate as a scenario.
    #[error("in {}{}: {error}", .path.display(), .error.line.map(|l| format!(", line {l}")).unwrap_or_default())]
    In { path: PathBuf, error: KeyError },
}

impl FileError {
    /// The error of a key of the scenario file at `path`, whose text is `text`: at the line the
    /// parser gave, or else at the key's line in the file as written.
    pub fn in_file<'a>(
        path: &'a std::path::Path,
        text: &'a str,
    ) -> impl Fn(KeyError) -> FileError + 'a {
        move |mut error| {
            if error.line.is_none() {
                error.line = crate::yaml::line_of(text, &error.key);
            }
            FileError::In {
                path: path.to_path_buf(),
                error,
            }
        }
    }
}

/// A scenario file that gives no bed measurement (`replicate measure bed`). `path` is the file.
#[derive(Debug, thiserror::Error)]
pub enum BedScenarioError {
    /// The file cannot be read or parsed.
    #[error(transparent)]
    File(#[from] FileError),
    /// A scenario of another kind than raking.
    #[error("{}: `measure bed` needs a raking scenario (`kind: rake`)", .path.display())]
    NotRake { path: PathBuf },
}
