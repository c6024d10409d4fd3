//! rakedem: a DEM engine and a reproducible pipeline replicating "Raking Process for Powder Bed
//! Fusion of Ti-6Al-4V Alloy Powder Analyzed by Discrete Element Method" (Materials
//! Transactions, doi:10.2320/matertrans.MT-MLA2022010).
//!
//! # Layering
//!
//! Each module, bottom to top, with the modules of the crate it may use (`crate::…`). Nothing
//! uses a module above it, so there are no import circles; `src/main.rs` (the command line) is
//! above all of them.
//!
//! | module | what it is | may use |
//! | --- | --- | --- |
//! | [`atomic`] | the one atomic file write | — |
//! | [`digest`] | SHA-256 as hex | — |
//! | [`parallel`] | the core count and the worker pool | — |
//! | [`yaml`] | YAML deserialising with the key path and line of an error | — |
//! | [`dem`] | the engine: spheres, Hertz–Mindlin + JKR contacts, walls, blade, funnel | — |
//! | [`snapshot`] | the snapshot row and its readers (CSV, LAMMPS dump) | — |
//! | [`analysis`] | measurements of a snapshot | `dem`, `snapshot` |
//! | [`scenario`] | the experiments in silico and the scenario files | `dem`, `analysis`, `snapshot`, `atomic`, `yaml` |
//! | [`output`] | a run on disk: writers, the run loop, `replicate sim` | `dem`, `scenario`, `snapshot`, `atomic`, `digest` |
//! | [`lammps`] | a scenario as a LAMMPS deck | `dem`, `scenario`, `atomic` |
//! | [`bench`] | the engine benchmark | `dem`, `output` |
//! | [`pipeline`] | stages, jobs, cache keys, the store, executors, bands, run costs | `dem`, `analysis`, `scenario`, `output`, `bench`, `atomic`, `digest`, `parallel`, `yaml` |
//! | [`figures`] | SVG + CSV of the stage summaries | `pipeline`, `atomic` |
//! | [`discrepancy`] | recordings, concealment, discovery | `dem`, `snapshot`, `analysis`, `scenario`, `output`, `lammps`, `atomic`, `digest`, `parallel`, `yaml`, `pipeline`, `figures` |
//! | [`report`] | the report page `figures/<profile>/index.html` | `pipeline`, `atomic` |
//! | [`commands`] | what the discovery commands print and parse | `discrepancy` |
//!
//! Inside [`pipeline`], each file and the files it may use: `job`, `summary` (none); `config`,
//! `key` (`job`); `store` (`key`); `plan`, `stages` (`config`, `job`, `summary`); `check`
//! (`summary`); `execute` (`config`, `job`, `key`, `store`, `summary`); `slurm` (`execute`, `job`,
//! `key`, `store`); `cost` (`execute`, `job`, `store`); the runner `pipeline/mod.rs` (all of them).
//!
//! Inside [`discrepancy`]: `noise`, `recordings` (none); `catalog`, `residuals` (`recordings`);
//! `surface` (`catalog`, `noise`, `recordings`); `model` (`catalog`, `recordings`, `residuals`);
//! `lammps_truth` (`model`, `residuals`); `plot` (none); `conceal` (`catalog`, `lammps_truth`,
//! `model`, `noise`, `recordings`, `residuals`); `discover` (`catalog`, `model`, `plot`,
//! `recordings`, `residuals`, `surface`); `discrepancy/mod.rs` only declares and re-exports.
//!
//! Tests may reach further: `scenario`'s checkpoint test writes its bed with [`bench`], and
//! `report`'s tests draw their figures with [`figures`].

// `!(x > 0.0)` is deliberate throughout: unlike `x <= 0.0` it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod analysis;
pub mod atomic;
pub mod bench;
pub mod commands;
pub mod dem;
pub mod digest;
pub mod discrepancy;
pub mod figures;
pub mod lammps;
pub mod output;
pub mod parallel;
pub mod pipeline;
pub mod report;
pub mod scenario;
pub mod snapshot;
pub mod yaml;
