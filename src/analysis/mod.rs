//! Measurements: pure functions of a snapshot (positions and radii), each defined in its doc
//! comment and tested on configurations with exact answers.

pub mod geometry;

pub use geometry::{slab_volume_fraction, sphere_slab_volume};
