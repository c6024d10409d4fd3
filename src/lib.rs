//! rakedem: a DEM engine and a reproducible pipeline replicating "Raking Process for Powder Bed
//! Fusion of Ti-6Al-4V Alloy Powder Analyzed by Discrete Element Method" (Materials
//! Transactions, doi:10.2320/matertrans.MT-MLA2022010).
//!
//! - [`dem`]: the engine (spheres, Hertz–Mindlin + JKR contacts, walls, blade, funnel).
//! - [`scenario`], [`analysis`]: the experiments in silico and their measurements.
//! - [`pipeline`]: stages, cache keys, the store, local and Slurm executors.
//! - [`lammps`]: a scenario as a LAMMPS deck, for single runs larger than one machine.

// `!(x > 0.0)` is deliberate throughout: unlike `x <= 0.0` it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod analysis;
pub mod atomic;
pub mod bench;
pub mod dem;
pub mod discrepancy;
pub mod figures;
pub mod lammps;
pub mod output;
pub mod pipeline;
pub mod scenario;
