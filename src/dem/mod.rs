//! The DEM engine: spheres with Hertz–Mindlin contacts and JKR cohesion, rigid walls (planes,
//! a moving blade, surfaces of revolution), rigid clumps of spheres ([`clump`]), periodic axes,
//! velocity-Verlet integration, cell + Verlet-skin neighbour lists with contact history,
//! deterministic rayon parallelism.
//!
//! The engine knows nothing of files or command lines: a [`SimulationSpec`] goes in, a
//! [`Simulation`] steps it, and its state can be read back. SI units throughout.
//!
//! The step reads like the algorithm (see [`Simulation::step`]): half kick and drift → rebuild the
//! neighbour list if the skin is used up → contact forces (pairs and walls) → half kick; clump
//! members' forces are summed onto their clumps, which are kicked and drifted as rigid bodies.

pub mod checkpoint;
pub mod clump;
pub mod contact;
pub mod generate;
pub mod material;
pub mod neighbor;
pub mod restitution;
pub mod simulation;
pub mod walls;

pub use checkpoint::{CheckpointError, EngineState};
pub use contact::{ContactModel, DampingModel, RollingModel, TangentialModel};
pub use generate::{
    DiameterDistribution, GenerateError, Placement, Satellites, generate_block,
    generate_clumped_block,
};
pub use material::{Material, MaterialError, PairOverride, PairParams};
pub use simulation::{
    Domain, Energies, EngineError, ParticleInit, Simulation, SimulationSpec, TimeStep,
    rayleigh_time,
};
pub use walls::{JamEvent, Mount, MountError, MountState, Wall, WallShape};

/// The engine's 3-vector.
pub type V3 = nalgebra::Vector3<f64>;

/// Builds a [`V3`] from an array.
#[inline]
pub fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}
