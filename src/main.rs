//! `replicate`: the command line of rakedem. `main` only parses and dispatches.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use rakedem::output::{self, OutputOptions};
use rakedem::scenario;

#[derive(Parser)]
#[command(
    name = "replicate",
    version,
    about = "DEM replication of powder raking for PBF (Ti-6Al-4V)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario file and write its outputs into a directory.
    Sim {
        /// The scenario YAML file.
        scenario: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Skip trajectory.csv (every frame of every particle).
        #[arg(long)]
        no_trajectory: bool,
        /// Skip dump.lammpstrj.
        #[arg(long)]
        no_dump: bool,
    },
    /// Benchmark particle-steps/s and memory on a dense cohesive bed pushed by a blade.
    Bench {
        /// Particle counts.
        #[arg(long, value_delimiter = ',', default_value = "1000,4000,10000")]
        sizes: Vec<usize>,
        /// Thread counts (MPI ranks for LAMMPS).
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        /// Measured steps per run.
        #[arg(long, default_value_t = 2000)]
        steps: u64,
        /// Also run LAMMPS (`lmp`, and `mpirun` for 2 ranks) on the same beds.
        #[arg(long)]
        lammps: bool,
        /// Working directory: cached beds, decks, results.json.
        #[arg(long, default_value = "target/bench")]
        dir: PathBuf,
        /// Seed of the bed's particle sizes and positions.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// One benchmark measurement in this process (used by `bench`; prints JSON).
    #[command(hide = true)]
    BenchOne {
        #[arg(long)]
        particles: usize,
        #[arg(long)]
        steps: u64,
        #[arg(long)]
        bed: PathBuf,
        /// Verlet skin [m] (default: the engine's).
        #[arg(long)]
        skin: Option<f64>,
    },
}

fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Sim {
            scenario: path,
            out,
            no_trajectory,
            no_dump,
        } => {
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("reading {}", path.display()))?;
            let parsed =
                scenario::parse_any(&text).with_context(|| format!("in {}", path.display()))?;
            let file = match parsed {
                scenario::AnyScenario::Explicit(f) => f,
                scenario::AnyScenario::Rake(spec) => {
                    let (result, sim) = spec
                        .run(|_| {})
                        .with_context(|| format!("running {}", path.display()))?;
                    output::write_experiment(&out, &sim, &result)?;
                    println!("{}", serde_json::to_string_pretty(&result)?);
                    return Ok(ExitCode::SUCCESS);
                }
                scenario::AnyScenario::Drop(spec) => {
                    let (result, sim) = spec
                        .run(|_| {})
                        .with_context(|| format!("running {}", path.display()))?;
                    output::write_experiment(&out, &sim, &result)?;
                    println!("{}", serde_json::to_string_pretty(&result)?);
                    return Ok(ExitCode::SUCCESS);
                }
            };
            let sc = file
                .to_spec()
                .with_context(|| format!("in {}", path.display()))?;
            let opts = OutputOptions {
                trajectory: !no_trajectory,
                dump: !no_dump,
                progress: true,
            };
            let (s, t) = output::run_to_dir(sc, &out, opts)
                .with_context(|| format!("running {}", path.display()))?;
            eprintln!(
                "{} particles ({} remaining, {} removed, {} lost), {} steps of {:.3e} s in {:.1} s \
                 ({:.3e} particle-steps/s on {} threads); outputs in {}",
                s.particles,
                s.remaining,
                s.removed,
                s.lost,
                s.steps,
                s.time_step,
                t.wall_seconds,
                t.particle_steps_per_second,
                t.threads,
                out.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench {
            sizes,
            threads,
            steps,
            lammps,
            dir,
            seed,
        } => {
            let opts = rakedem::bench::BenchOptions {
                sizes,
                threads,
                steps,
                dir,
                lammps,
                seed,
            };
            let ms = rakedem::bench::run(&opts)?;
            println!("{}", rakedem::bench::table(&ms));
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchOne {
            particles,
            steps,
            bed,
            skin,
        } => {
            let m = rakedem::bench::measure_rakedem(particles, &bed, steps, skin)?;
            println!("{}", serde_json::to_string(&m)?);
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
