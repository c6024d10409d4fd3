//! Why a raking or angle-of-repose specification cannot become an engine specification
//! ([`super::RakeSpec::simulation_spec`], [`super::DropSpec::simulation_spec`]): the key and the
//! value at fault, or why its particles cannot be generated. A variant that wraps an engine
//! error says its text in its own message, so it does not also give it as its `source` (a
//! printed chain would repeat it).

use crate::dem::{GenerateError, MaterialError};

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
    /// The particles cannot be generated in their region.
    #[error(transparent)]
    Generate(#[from] GenerateError),
}

impl SpecError {
    /// The error of material `which` (`powder` or `steel`).
    pub(crate) fn material(which: &'static str) -> impl FnOnce(MaterialError) -> SpecError {
        move |error| SpecError::Material { which, error }
    }
}
