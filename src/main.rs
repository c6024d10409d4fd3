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
            let file = scenario::parse(&text).with_context(|| format!("in {}", path.display()))?;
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
