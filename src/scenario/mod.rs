//! Scenarios: the paper's experiments in silico, and the files `replicate sim` reads.
//!
//! - [`file`]: the explicit scenario file (materials, particles, walls, run control);
//! - [`rake`]: the raking experiment (Figs. 9–12);
//! - [`drop`]: the angle-of-repose experiment (Table 1), by funnel or lifted cylinder;
//! - [`error`]: why a raking or angle-of-repose specification cannot be simulated ([`SpecError`]),
//!   a checkpoint not used ([`CheckpointError`]), a run failed ([`RunError`]), a scenario file
//!   not read ([`FileError`]) or one that gives no bed measurement ([`BedScenarioError`]).
//!
//! A scenario file with `kind: rake` or `kind: drop` holds a [`rake::RakeSpec`] or
//! [`drop::DropSpec`] (besides `kind`); without `kind` it is an explicit [`file::SimFile`].

pub mod checkpoint;
pub mod drop;
pub mod error;
pub mod file;
pub mod rake;

pub use checkpoint::Checkpointer;

use crate::dem::Simulation;

/// A scenario that runs to its measurement: a pour ([`DropSpec`]) or a raking ([`RakeSpec`]).
pub trait Experiment {
    /// What the run measures.
    type Outcome;

    /// Runs the experiment from the start, or from `ck`'s checkpoint if it holds one, saving new
    /// checkpoints as they fall due ([`checkpoint`]); the result is bitwise that of an
    /// uninterrupted run.
    fn run_checkpointed(
        &self,
        ck: Option<&mut Checkpointer>,
    ) -> Result<(Self::Outcome, Simulation), RunError>;

    /// Runs the experiment from the start, without checkpoints.
    fn run(&self) -> Result<(Self::Outcome, Simulation), RunError> {
        self.run_checkpointed(None)
    }
}
pub use drop::{DropResult, DropSpec, PourMethod};
pub use error::{BedScenarioError, CheckpointError, FileError, RunError, SpecError};
pub use file::{KeyError, Scenario, SimFile, parse};
pub use rake::{RakeResult, RakeSpec};

pub use crate::analysis::measure::{BED_CELL, BedMeasure, measure_bed};

/// A scenario file of any kind.
pub enum AnyScenario {
    Explicit(Box<SimFile>),
    Rake(Box<RakeSpec>),
    Drop(Box<DropSpec>),
}

fn typed<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, KeyError> {
    crate::yaml::from_str(text).map_err(|e| KeyError {
        message: e.message,
        key: e.key,
    })
}

/// Parses a scenario file, dispatching on its `kind` key.
pub fn parse_any(text: &str) -> Result<AnyScenario, KeyError> {
    let value: serde_yaml::Value = serde_yaml::from_str(text).map_err(|e| KeyError {
        key: "(top level)".into(),
        message: e.to_string(),
    })?;
    let kind = value
        .get("kind")
        .and_then(|k| k.as_str())
        .map(str::to_string);
    let strip = |mut v: serde_yaml::Value| {
        if let Some(m) = v.as_mapping_mut() {
            m.remove("kind");
        }
        serde_yaml::to_string(&v).expect("re-serialising parsed YAML")
    };
    match kind.as_deref() {
        None => Ok(AnyScenario::Explicit(Box::new(parse(text)?))),
        Some("rake") => Ok(AnyScenario::Rake(Box::new(typed(&strip(value))?))),
        Some("drop") => Ok(AnyScenario::Drop(Box::new(typed(&strip(value))?))),
        Some(other) => Err(KeyError {
            key: "kind".into(),
            message: format!(
                "`{other}` is not a scenario kind: use rake, drop, or no `kind` for an explicit file"
            ),
        }),
    }
}

/// Reads and parses a scenario file of any kind ([`parse_any`]): its text and its scenario.
pub fn read_any(path: &std::path::Path) -> Result<(String, AnyScenario), FileError> {
    let text = std::fs::read_to_string(path).map_err(|error| FileError::Read {
        path: path.to_path_buf(),
        error,
    })?;
    let parsed = parse_any(&text).map_err(FileError::in_file(path))?;
    Ok((text, parsed))
}

/// The bed measurement of a raking scenario file (`kind: rake`), as its run measures it: the
/// platform `[0, length] × [0, width]` and the gap as layer height (`replicate measure bed`).
pub fn bed_measurement(
    path: &std::path::Path,
) -> Result<crate::analysis::Measurement, BedScenarioError> {
    let (_, parsed) = read_any(path)?;
    let AnyScenario::Rake(spec) = parsed else {
        return Err(BedScenarioError::NotRake {
            path: path.to_path_buf(),
        });
    };
    Ok(crate::analysis::Measurement::Bed {
        region: crate::analysis::Region::from_bounds([0.0, spec.length, 0.0, spec.width]),
        layer_height: spec.gap,
    })
}

/// Validates the materials (`powder`, `steel`) and the diameter distribution of an experiment,
/// in that order: the first checks of [`RakeSpec`] and [`DropSpec`].
fn check_materials(
    powder: &crate::dem::Material,
    steel: &crate::dem::Material,
    diameter: &crate::dem::DiameterDistribution,
) -> Result<(), SpecError> {
    powder.validate().map_err(SpecError::material("powder"))?;
    steel.validate().map_err(SpecError::material("steel"))?;
    diameter.validate().map_err(SpecError::Diameter)
}

/// What a raking and an angle-of-repose experiment share in their engine specification: the
/// powder (material 0) on steel (material 1) with the powder–steel override, the contact law,
/// gravity, and the engine's default skin and overlap guard.
struct PowderOnSteel<'a> {
    powder: &'a crate::dem::Material,
    steel: &'a crate::dem::Material,
    wall_contact: &'a crate::dem::PairOverride,
    contact: crate::dem::ContactModel,
}

impl<'a> PowderOnSteel<'a> {
    fn new(
        powder: &'a crate::dem::Material,
        steel: &'a crate::dem::Material,
        wall_contact: &'a crate::dem::PairOverride,
        contact: crate::dem::ContactModel,
    ) -> Self {
        PowderOnSteel {
            powder,
            steel,
            wall_contact,
            contact,
        }
    }

    /// The engine specification with the experiment's time step (a fraction of the Rayleigh
    /// time) and its own box, powder, walls and floor.
    fn spec(
        &self,
        rayleigh_fraction: f64,
        domain: crate::dem::Domain,
        (particles, clumps): (Vec<crate::dem::ParticleInit>, Vec<Vec<usize>>),
        walls: Vec<crate::dem::Wall>,
        remove_below: Option<f64>,
    ) -> crate::dem::SimulationSpec {
        crate::dem::SimulationSpec {
            materials: vec![self.powder.clone(), self.steel.clone()],
            overrides: vec![((0, 1), self.wall_contact.clone())],
            contact: self.contact,
            gravity: crate::dem::V3::new(0.0, 0.0, -9.81),
            domain,
            particles,
            walls,
            remove_below,
            time_step: crate::dem::TimeStep::Auto {
                fraction: rayleigh_fraction,
            },
            skin: None,
            max_overlap_fraction: 0.2,
            allow_initial_overlap: false,
            clumps,
        }
    }
}

/// `count` powder particles (material 0) at rest on a lattice in the box `lo`–`hi`, with the
/// clumps among them when some carry satellites.
fn powder_block(
    count: usize,
    diameter: &crate::dem::DiameterDistribution,
    (lo, hi): (crate::dem::V3, crate::dem::V3),
    seed: u64,
    satellites: Option<&crate::dem::Satellites>,
) -> Result<(Vec<crate::dem::ParticleInit>, Vec<Vec<usize>>), SpecError> {
    let (block, clumps) = crate::dem::generate_clumped_block(
        count,
        diameter,
        lo,
        hi,
        crate::dem::Placement::Lattice,
        seed,
        satellites,
    )?;
    let particles = block
        .into_iter()
        .map(|(p, r)| crate::dem::ParticleInit {
            material: 0,
            radius: r,
            position: p,
            velocity: crate::dem::V3::zeros(),
            angular_velocity: crate::dem::V3::zeros(),
        })
        .collect();
    Ok((particles, clumps))
}
