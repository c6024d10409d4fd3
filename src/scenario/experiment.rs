//! What the raking and the angle-of-repose experiments share, below both of them: the
//! [`Experiment`] trait, the checks of their materials, their engine specification (powder on
//! steel) and the lattice block of powder they start from.

use super::checkpoint::Checkpointer;
use super::error::{RunError, SpecError};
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

/// Validates the materials (`powder`, `steel`) and the diameter distribution of an experiment,
/// in that order: the first checks of [`RakeSpec`] and [`DropSpec`].
pub(super) fn check_materials(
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
pub(super) struct PowderOnSteel<'a> {
    powder: &'a crate::dem::Material,
    steel: &'a crate::dem::Material,
    wall_contact: &'a crate::dem::PairOverride,
    contact: crate::dem::ContactModel,
}

impl<'a> PowderOnSteel<'a> {
    pub(super) fn new(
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
    pub(super) fn spec(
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
pub(super) fn powder_block(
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
