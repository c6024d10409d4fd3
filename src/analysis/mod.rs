//! Measurements: pure functions of a snapshot (sphere centres and radii), each defined in its doc
//! comment and tested on configurations with exact answers.
//!
//! - [`bed`]: area ratio and volume fraction in cells, mean height over diameter;
//! - [`angles`]: three-particle contact angles;
//! - [`repose`]: the angle of repose of a pile;
//! - [`gap`]: cluster heights, critical diameters, the sweep's threshold;
//! - [`geometry`]: exact clipped disk areas and sphere volumes;
//! - [`measure`]: a snapshot file measured as `replicate measure` prints it, and the raking
//!   experiment's bed measurement.

pub mod angles;
pub mod bed;
pub mod error;
pub mod gap;
pub mod geometry;
pub mod measure;
pub mod repose;

pub use angles::{ContactAngles, contact_angles};
pub use error::{MeasureError, SnapshotMeasureError};
pub use repose::{Repose, ReposeOptions, angle_of_repose};

pub use bed::{CellStats, Region, area_ratio, mean_height_over_diameter, volume_fraction};
pub use geometry::{slab_volume_fraction, sphere_slab_volume};
pub use measure::{BED_CELL, BedMeasure, DepositedBed, Measurement, measure, measure_bed};

/// A sphere of a snapshot: centre [m] and radius [m].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    pub c: [f64; 3],
    pub r: f64,
}

impl From<&crate::snapshot::SnapshotRow> for Sphere {
    fn from(r: &crate::snapshot::SnapshotRow) -> Self {
        Sphere {
            c: r.position,
            r: r.radius,
        }
    }
}

/// The live particles of a simulation as spheres.
pub fn spheres_of(sim: &crate::dem::Simulation) -> Vec<Sphere> {
    indexed_spheres_of(sim).1
}

/// The live particles of a simulation: their indices in the simulation, and their spheres in
/// the same order.
pub fn indexed_spheres_of(sim: &crate::dem::Simulation) -> (Vec<usize>, Vec<Sphere>) {
    (0..sim.len())
        .filter(|&i| sim.alive()[i])
        .map(|i| {
            let s = Sphere {
                c: sim.positions()[i].into(),
                r: sim.radii()[i],
            };
            (i, s)
        })
        .unzip()
}
