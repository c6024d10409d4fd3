//! `replicate`: the command line of rakedem. `main` only parses and dispatches.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use rakedem::analysis::{Measurement, Region, ReposeOptions};
use rakedem::output;
use rakedem::pipeline;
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

/// Options shared by the pipeline commands.
#[derive(clap::Args, Clone)]
struct PipelineArgs {
    /// Work scaling: ci, default or paper.
    #[arg(long, default_value = "default")]
    profile: String,
    /// The stage definitions.
    #[arg(long, default_value = "pipeline.yaml")]
    pipeline: PathBuf,
    /// The results directory.
    #[arg(long, default_value = "results")]
    results: PathBuf,
    /// Where figures go (default figures/<profile>).
    #[arg(long)]
    figures: Option<PathBuf>,
}

impl PipelineArgs {
    fn figures_dir(&self) -> PathBuf {
        self.figures
            .clone()
            .unwrap_or_else(|| PathBuf::from("figures").join(&self.profile))
    }
}

/// The engine of `replicate conceal`'s truth runs.
#[derive(clap::ValueEnum, Clone, Copy, PartialEq, Eq, Debug)]
enum TruthEngine {
    Rakedem,
    Lammps,
}

/// A pour method for `replicate discover --pile-method`.
#[derive(clap::ValueEnum, Clone, Copy, PartialEq, Eq, Debug)]
enum PileMethodArg {
    /// The lifted cylinder (calibrate_gamma's).
    Cylinder,
    /// The paper's funnel.
    Funnel,
}

impl From<PileMethodArg> for rakedem::discrepancy::recordings::PileMethod {
    fn from(m: PileMethodArg) -> Self {
        match m {
            PileMethodArg::Cylinder => Self::Cylinder,
            PileMethodArg::Funnel => Self::Funnel,
        }
    }
}

/// Where pipeline jobs run (`--executor`).
#[derive(clap::ValueEnum, Clone, Copy, PartialEq, Eq, Debug)]
enum ExecutorKind {
    /// Threads of this process.
    Local,
    /// Tasks of Slurm job arrays on a cluster sharing the results directory.
    Slurm,
}

/// Options of the executor.
#[derive(clap::Args, Clone)]
struct ExecutorArgs {
    /// Where the jobs run.
    #[arg(long, value_enum, default_value = "local")]
    executor: ExecutorKind,
    /// Slurm partition (`sbatch --partition`).
    #[arg(long)]
    partition: Option<String>,
    /// Slurm: tasks of one array running at once (`--array=…%N`).
    #[arg(long, default_value_t = 16, value_parser = at_least_one)]
    max_parallel: usize,
    /// Slurm: CPUs per task (`--cpus-per-task`), all used as threads of the job.
    #[arg(long, default_value_t = 1, value_parser = at_least_one)]
    cpus_per_task: usize,
    /// Slurm: a further sbatch argument, e.g. `--sbatch-arg=--time=2-00:00:00` (repeatable).
    #[arg(long = "sbatch-arg", allow_hyphen_values = true)]
    sbatch_args: Vec<String>,
    /// Slurm: submit the jobs whose inputs exist and exit; rerun to continue.
    #[arg(long)]
    detach: bool,
    /// Slurm: seconds between polls of the store and squeue.
    #[arg(long, default_value_t = 2.0, value_parser = positive_seconds)]
    poll: f64,
}

impl ExecutorArgs {
    fn slurm_options(&self) -> Result<rakedem::pipeline::slurm::SlurmOptions> {
        Ok(rakedem::pipeline::slurm::SlurmOptions {
            partition: self.partition.clone(),
            max_parallel: self.max_parallel,
            cpus_per_task: self.cpus_per_task,
            sbatch_args: self.sbatch_args.clone(),
            detach: self.detach,
            poll_seconds: self.poll.max(0.1),
            binary: std::env::current_exe().context("locating the replicate binary")?,
        })
    }

    fn executor(&self) -> Result<pipeline::Executor> {
        match self.executor {
            ExecutorKind::Local => {
                let slurm_only = [
                    ("--partition", self.partition.is_some()),
                    ("--sbatch-arg", !self.sbatch_args.is_empty()),
                    ("--detach", self.detach),
                ];
                if let Some((flag, _)) = slurm_only.iter().find(|(_, set)| *set) {
                    anyhow::bail!("{flag} only applies with --executor slurm");
                }
                Ok(pipeline::Executor::Local)
            }
            ExecutorKind::Slurm => Ok(pipeline::Executor::Slurm(self.slurm_options()?)),
        }
    }
}

/// `N` comma-separated numbers; `expected` says which in the error.
fn numbers<const N: usize>(s: &str, expected: &str) -> Result<[f64; N], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| format!("`{x}`: {e}")))
        .collect::<Result<_, _>>()?;
    v.try_into()
        .map_err(|_| format!("`{s}`: expected {expected}"))
}

/// A count of at least one (workers, Slurm tasks, CPUs): 0 is refused, not read as 1.
fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        Ok(_) => Err("must be at least 1".into()),
        Err(e) => Err(format!("{e}: a whole number of at least 1")),
    }
}

/// Discovery's replicate seeds: at least 2, since the baseline's spread is estimated from them.
fn replicates(s: &str) -> Result<u64, String> {
    match s.parse::<u64>() {
        Ok(n) if n >= 2 => Ok(n),
        Ok(_) => {
            Err("must be at least 2: the baseline's seed spread needs two seeds (default 5)".into())
        }
        Err(e) => Err(format!("{e}: a whole number of at least 2")),
    }
}

/// A positive, finite number of seconds.
fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x > 0.0 && x.is_finite() => Ok(x),
        Ok(_) => Err("must be a number of seconds > 0".into()),
        Err(e) => Err(format!("{e}: a number of seconds > 0")),
    }
}

fn pair(s: &str) -> Result<[f64; 2], String> {
    numbers(s, "two comma-separated numbers")
}

fn quad(s: &str) -> Result<[f64; 4], String> {
    numbers(s, "XMIN,XMAX,YMIN,YMAX")
}

/// The measurements of `replicate measure`.
#[derive(Subcommand)]
enum MeasureKind {
    /// Area ratio in cells: mean, std, cells.
    AreaRatio {
        #[arg(long)]
        input: PathBuf,
        /// XMIN,XMAX,YMIN,YMAX [m].
        #[arg(long, value_parser = quad)]
        region: [f64; 4],
        /// Cell size DX,DY [m].
        #[arg(long, value_parser = pair, default_value = "4e-4,5e-4")]
        cell: [f64; 2],
        /// Treat the region's y extent as periodic (particles crossing it wrap).
        #[arg(long)]
        periodic_y: bool,
        /// Scan-line spacing [m].
        #[arg(long, default_value_t = rakedem::analysis::bed::AREA_RESOLUTION)]
        resolution: f64,
    },
    /// Volume fraction in cells over [platform, platform + height]: mean, std.
    VolumeFraction {
        #[arg(long)]
        input: PathBuf,
        #[arg(long, value_parser = quad)]
        region: [f64; 4],
        /// Layer height [m].
        #[arg(long)]
        height: f64,
        #[arg(long, value_parser = pair, default_value = "5e-4,4e-4")]
        cell: [f64; 2],
        #[arg(long, default_value_t = 0.0)]
        platform_z: f64,
        #[arg(long)]
        periodic_y: bool,
    },
    /// Mean height over diameter (1 = a single layer on the platform).
    MeanHeight {
        #[arg(long)]
        input: PathBuf,
        #[arg(long, default_value_t = 0.0)]
        platform_z: f64,
    },
    /// Three-particle contact angles: histogram (1° bins) and peak.
    ContactAngles {
        #[arg(long)]
        input: PathBuf,
        /// Only vertices with XMIN <= x <= XMAX [m].
        #[arg(long, value_parser = pair)]
        window: Option<[f64; 2]>,
        /// Contact when centres are closer than (Ri + Rj)(1 + tolerance).
        #[arg(long, default_value_t = rakedem::analysis::angles::CONTACT_TOLERANCE)]
        tolerance: f64,
    },
    /// A raking scenario's bed, measured exactly as the `rake` stage does: area ratio and
    /// volume fraction in 400 × 500 µm cells over the platform, and mean z/d.
    Bed {
        #[arg(long)]
        input: PathBuf,
        /// The raking scenario file (`kind: rake`) the snapshot comes from.
        #[arg(long)]
        scenario: PathBuf,
    },
    /// Angle of repose of a pile: angle_deg and its spread over sectors.
    Repose {
        #[arg(long)]
        input: PathBuf,
        /// Pile axis X,Y [m].
        #[arg(long, value_parser = pair, default_value = "0,0")]
        center: [f64; 2],
        #[arg(long, default_value_t = 0.0)]
        base_z: f64,
        /// Base (dish) radius [m]; default: found from the particles resting on the base.
        #[arg(long)]
        base_radius: Option<f64>,
    },
}

impl MeasureKind {
    /// The snapshot file and the measurement the flags ask for.
    fn measurement(self) -> Result<(PathBuf, Measurement)> {
        Ok(match self {
            MeasureKind::AreaRatio {
                input,
                region,
                cell,
                periodic_y,
                resolution,
            } => (
                input,
                Measurement::AreaRatio {
                    region: Region::from_bounds(region),
                    cell,
                    periodic_y,
                    resolution,
                },
            ),
            MeasureKind::VolumeFraction {
                input,
                region,
                height,
                cell,
                platform_z,
                periodic_y,
            } => (
                input,
                Measurement::VolumeFraction {
                    region: Region::from_bounds(region),
                    height,
                    cell,
                    platform_z,
                    periodic_y,
                },
            ),
            MeasureKind::MeanHeight { input, platform_z } => {
                (input, Measurement::MeanHeight { platform_z })
            }
            MeasureKind::ContactAngles {
                input,
                window,
                tolerance,
            } => (input, Measurement::ContactAngles { window, tolerance }),
            MeasureKind::Bed { input, scenario } => (input, scenario::bed_measurement(&scenario)?),
            MeasureKind::Repose {
                input,
                center,
                base_z,
                base_radius,
            } => (
                input,
                Measurement::Repose(ReposeOptions {
                    center,
                    base_z,
                    base_radius,
                    ..Default::default()
                }),
            ),
        })
    }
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
        /// Save the whole state into OUT/checkpoint.ckpt at this wall-clock interval (e.g. 30s,
        /// 10m), so that `--resume` can continue a killed run.
        #[arg(long, value_parser = rakedem::pipeline::store::parse_checkpoint_interval)]
        checkpoint_every: Option<std::time::Duration>,
        /// Continue from OUT/checkpoint.ckpt (refused if it belongs to another scenario or
        /// engine); without one the run starts from the beginning.
        #[arg(long)]
        resume: bool,
    },
    /// Generate recordings from a truth model with a concealed mechanism (and truth.yaml apart).
    Conceal {
        /// Catalog mechanism (rolling_resistance, wall_friction, fines, clumps, modulus), `none`,
        /// or an effect outside the catalog: `restitution` (every contact's coefficient) or
        /// `oversize` (a tail above the sieve).
        #[arg(long)]
        mechanism: String,
        /// The mechanism's parameter value (μ_r, roughness, fines or satellite fraction, log₂ of
        /// the powder's modulus factor, the restitution, the oversize fraction); ignored for
        /// none.
        #[arg(long, default_value_t = 0.0)]
        strength: f64,
        /// Seed of the truth runs and of the measurement noise.
        #[arg(long)]
        seed: u64,
        /// Output directory (recordings.yaml, truth.yaml).
        #[arg(long)]
        out: PathBuf,
        /// Surface energy of the truth model [J/m²] (default: the profile's calibrated γ).
        #[arg(long)]
        gamma: Option<f64>,
        /// Design file (observations to record); default: the paper's observables.
        #[arg(long)]
        design: Option<PathBuf>,
        /// The engine that makes the truth runs: `rakedem`, or `lammps` (raking observables
        /// only; the deck of `export-lammps` with rolling resistance in LAMMPS' own terms, a
        /// sharp rigid blade and DMT wall cohesion: recordings another code made).
        #[arg(long, value_enum, default_value_t = TruthEngine::Rakedem)]
        engine: TruthEngine,
        /// The LAMMPS binary for `--engine lammps`.
        #[arg(long, default_value = "lmp")]
        lammps_binary: PathBuf,
        #[command(flatten)]
        common: PipelineArgs,
        #[arg(long, value_parser = at_least_one)]
        jobs: Option<usize>,
    },
    /// Locate the mismatch between recordings and the model, fit candidate physics, decide.
    Discover {
        /// The recordings file.
        recordings: PathBuf,
        /// Output directory (report.md, report.json, fit.svg).
        #[arg(long)]
        out: PathBuf,
        /// The calibrated surface energy [J/m²] (default: from the profile's calibrate_gamma).
        #[arg(long)]
        gamma: Option<f64>,
        /// Replicate seeds of the baseline (5: the spread of 3 is too uncertain, with 2
        /// degrees of freedom, and made sound fits look unacceptable in DISCOVERY.md).
        #[arg(long, default_value_t = 5, value_parser = replicates)]
        replicates: u64,
        /// Candidates (catalog names); default: every available one.
        #[arg(long, value_delimiter = ',')]
        candidates: Vec<String>,
        /// The calibration's 68 % interval of the surface energy, LO,HI [J/m²]: every fit then
        /// carries γ's prior (σ of ln γ = ln(HI/LO)/2), and recordings that need γ more than
        /// 2 σ from the calibrated value are a mismatch, never "nothing missing". Default: γ
        /// moves freely within ½–2 × the calibrated value.
        #[arg(long, value_delimiter = ',', value_name = "LO,HI")]
        gamma_interval: Vec<f64>,
        /// Run every candidate's full 3 × 3 design at once instead of the budgeted search
        /// (screen every candidate, refine those still open).
        #[arg(long)]
        full_design: bool,
        /// Simulate every recorded pile by this method instead of the recorded one (the
        /// model's stand-in, stated in the report): the pipeline's own definition of it.
        #[arg(long, value_enum)]
        pile_method: Option<PileMethodArg>,
        /// Leave the piles at the profile's size even where the pile-size study
        /// (pile_size_convergence) asks for more particles.
        #[arg(long)]
        profile_piles: bool,
        /// Only list the simulations and their estimated time: the search's first round
        /// (baseline and every screen) and every candidate's full design, also on its widened
        /// range (the most it spends).
        #[arg(long)]
        dry_run: bool,
        #[command(flatten)]
        common: PipelineArgs,
        #[arg(long, value_parser = at_least_one)]
        jobs: Option<usize>,
    },
    /// Check a recordings file (measured observations for discovery) and list what it holds.
    Recordings {
        /// The recordings YAML file.
        file: PathBuf,
    },
    /// Write a LAMMPS (29Sep2021, pair_style granular) deck and data file for a scenario.
    ExportLammps {
        /// The scenario file (`kind: rake` or an explicit simulation file).
        scenario: PathBuf,
        /// Output directory (in.rakedem, rakedem.data).
        #[arg(long)]
        out: PathBuf,
        /// Export a blade with a rounded edge as a sharp one (a different blade shape; refused
        /// otherwise, since LAMMPS 29Sep2021 cannot move a rounded blade).
        #[arg(long)]
        sharp_blade: bool,
        /// Export rolling resistance as LAMMPS' own `rolling sds` with constant k_roll and
        /// gamma_roll, taken at a contact under its own weight (refused otherwise: rakedem's
        /// rolling stiffness follows the contact radius, so the run is a different model).
        #[arg(long)]
        lammps_rolling: bool,
    },
    /// Write the jobs of a stage as scenario files (`kind: rake` / `kind: drop`), e.g. to export
    /// a paper-scale raking run to LAMMPS. Uses the stored summaries of the stages it needs.
    Scenarios {
        /// The stage (see `replicate dag`).
        stage: String,
        #[command(flatten)]
        common: PipelineArgs,
        /// Output directory: one YAML file per job, named by its conditions.
        #[arg(long)]
        out: PathBuf,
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
        /// Rounds of every measurement, the engines alternating within each (with `--lammps`,
        /// a table of rakedem's median over LAMMPS' and the ratio's range within a round).
        #[arg(long, default_value_t = 1)]
        repeat: usize,
        /// Which engine settles the beds (cached per engine in --dir); both engines then start
        /// from that bed through the snapshot reader, its overlaps kept as contacts.
        #[arg(long, value_enum, default_value_t = rakedem::bench::SettledBy::Rakedem)]
        settled_by: rakedem::bench::SettledBy,
    },
    /// Run the whole pipeline (every stage), then draw the figures and check the bands.
    All {
        #[command(flatten)]
        common: PipelineArgs,
        #[command(flatten)]
        run: RunFlags,
        /// Fail if any job would have to run (every result must come from the store).
        #[arg(long)]
        require_cached: bool,
        #[command(flatten)]
        exec: ExecutorArgs,
    },
    /// Bring the named stages up to date (with what they need).
    Run {
        /// Stage names (see `replicate dag`).
        #[arg(required = true)]
        stages: Vec<String>,
        #[command(flatten)]
        common: PipelineArgs,
        #[command(flatten)]
        run: RunFlags,
        /// Run only the jobs whose label contains this text (repeatable), e.g.
        /// `--only range=106-150`; a stage with jobs left out gets no summary yet.
        #[arg(long)]
        only: Vec<String>,
        #[command(flatten)]
        exec: ExecutorArgs,
    },
    /// Run one stored job by its key (what a Slurm task runs on its node).
    Job {
        /// The job's cache key, or a unique prefix of at least 8 hex digits.
        key: String,
        /// The results directory the job was submitted from (shared with the nodes).
        #[arg(long, default_value = "results")]
        results: PathBuf,
        /// The profile (default: whichever holds the key).
        #[arg(long)]
        profile: Option<String>,
    },
    /// Submit single jobs to Slurm again by key (e.g. a failed task shown by `status`).
    Resubmit {
        /// Job keys or unique prefixes (`replicate status` shows them).
        #[arg(required = true)]
        keys: Vec<String>,
        #[command(flatten)]
        common: PipelineArgs,
        #[command(flatten)]
        exec: ExecutorArgs,
    },
    /// Each stage and job: fresh, stale (and which part of its key changed) or missing.
    Status {
        #[command(flatten)]
        common: PipelineArgs,
    },
    /// Remove the job directories no current job uses (older engines, pipelines or
    /// calibrations), in every stage whose current jobs are all fresh; lists them.
    Prune {
        #[command(flatten)]
        common: PipelineArgs,
        /// Only list what would be removed.
        #[arg(long)]
        dry_run: bool,
    },
    /// The stage graph.
    Dag {
        #[command(flatten)]
        common: PipelineArgs,
    },
    /// Draw the figures (SVG + CSV) from the stored stage summaries.
    Figures {
        #[command(flatten)]
        common: PipelineArgs,
    },
    /// Check the figure data against the tolerance bands; non-zero exit when a band fails.
    Check {
        #[command(flatten)]
        common: PipelineArgs,
        /// The bands file.
        #[arg(long, default_value = pipeline::BANDS_FILE)]
        bands: PathBuf,
    },
    /// Write the report page <figures>/index.html: profile and scale, Table 1, the band table
    /// and every figure with its caption and CSV.
    Report {
        #[command(flatten)]
        common: PipelineArgs,
        /// The bands file.
        #[arg(long, default_value = pipeline::BANDS_FILE)]
        bands: PathBuf,
    },
    /// Measure a snapshot (the columns of final.csv) and print JSON. SI units in and out.
    Measure {
        #[command(subcommand)]
        kind: MeasureKind,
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
            checkpoint_every,
            resume,
        } => {
            let o = output::SimOptions {
                no_trajectory,
                no_dump,
                checkpoint_every,
                resume,
            };
            match output::run_file(&path, &out, &o)? {
                output::SimReport::Experiment(json) => println!("{json}"),
                output::SimReport::Run(s, t) => eprintln!(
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
                ),
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::All {
            common,
            run,
            require_cached,
            exec,
        } => {
            let executor = exec.executor()?;
            let ran = run_pipeline(&common, vec![], &run, require_cached, vec![], executor)?;
            if run.dry_run {
                return Ok(ExitCode::SUCCESS);
            }
            if exec.detach {
                eprintln!(
                    "detached: rerun the same command to continue; `replicate status --profile {}` shows the tasks",
                    common.profile
                );
                return Ok(ExitCode::SUCCESS);
            }
            draw_figures(&common)?;
            let bands = std::path::Path::new(pipeline::BANDS_FILE);
            let bands_ok = check(&common, bands)?;
            write_report(&common, bands)?;
            Ok(if ran && bands_ok {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Command::Run {
            stages,
            common,
            run,
            only,
            exec,
        } => {
            let executor = exec.executor()?;
            let ok = run_pipeline(&common, stages, &run, false, only, executor)?;
            Ok(if ok || exec.detach {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Command::Job {
            key,
            results,
            profile,
        } => {
            pipeline::slurm::run_task(&results, profile.as_deref(), &key)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Resubmit { keys, common, exec } => {
            let subs = pipeline::slurm::resubmit(
                &common.results,
                &common.profile,
                &keys,
                &exec.slurm_options()?,
            )?;
            for s in &subs {
                println!(
                    "resubmitted {} {} as Slurm task {} (log {})",
                    s.stage,
                    s.label,
                    s.task_id(),
                    s.log.display()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Status { common } => {
            let pipe = load_pipeline(&common)?;
            for l in pipeline::status(&pipe, &common.profile, &common.results)? {
                println!("{l}");
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Prune { common, dry_run } => {
            let pipe = load_pipeline(&common)?;
            let dirs = pipeline::prune(&pipe, &common.profile, &common.results, dry_run)?;
            for d in &dirs {
                println!("{}", d.display());
            }
            eprintln!(
                "{} {} job directories of profile {} that no current job uses",
                if dry_run { "would remove" } else { "removed" },
                dirs.len(),
                common.profile
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Dag { common } => {
            let pipe = load_pipeline(&common)?;
            for l in pipeline::dag(&pipe) {
                println!("{l}");
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Figures { common } => {
            draw_figures(&common)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Check { common, bands } => Ok(if check(&common, &bands)? {
            ExitCode::SUCCESS
        } else {
            ExitCode::FAILURE
        }),
        Command::Report { common, bands } => {
            write_report(&common, &bands)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Measure { kind } => {
            let (input, m) = kind.measurement()?;
            let json = rakedem::analysis::measure(&input, &m)?;
            println!("{}", serde_json::to_string_pretty(&json)?);
            Ok(ExitCode::SUCCESS)
        }
        Command::Scenarios { stage, common, out } => {
            let pipe = load_pipeline(&common)?;
            let sums = pipeline::planning_summaries(&pipe, &common.results, &common.profile)?;
            let files = pipeline::write_scenarios(&pipe, &common.profile, &stage, &sums, &out)?;
            for f in &files {
                println!("{}", f.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Conceal {
            mechanism,
            strength,
            seed,
            out,
            gamma,
            design,
            engine,
            lammps_binary,
            common,
            jobs,
        } => {
            use rakedem::discrepancy::{conceal, model};
            let pipe = load_pipeline(&common)?;
            let ctx = model::Context::new(&pipe, &common.profile)?;
            let gamma =
                pipeline::gamma_or_calibrated(gamma, &pipe, &common.results, &common.profile)?;
            let design = match design {
                Some(p) => conceal::load_design(&p)?,
                None => conceal::default_design(),
            };
            let t = conceal::conceal(
                &ctx,
                &conceal::ConcealOptions {
                    mechanism: &mechanism,
                    strength,
                    seed,
                    gamma,
                    design,
                    results: &common.results,
                    workers: jobs.unwrap_or_else(rakedem::parallel::cores),
                    lammps: (engine == TruthEngine::Lammps).then_some(lammps_binary.as_path()),
                },
                &out,
            )?;
            println!(
                "wrote {}/recordings.yaml and {}/truth.yaml (mechanism {}, strength {})",
                out.display(),
                out.display(),
                t.mechanism,
                t.strength
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Discover {
            recordings,
            out,
            gamma,
            replicates,
            candidates,
            gamma_interval,
            full_design,
            pile_method,
            profile_piles,
            dry_run,
            common,
            jobs,
        } => {
            use rakedem::discrepancy::{discover, model};
            let pipe = load_pipeline(&common)?;
            let mut ctx = model::Context::new(&pipe, &common.profile)?;
            if !profile_piles {
                ctx = ctx.with_stored_pile_study(&common.results);
            }
            let ctx = ctx.with_pile_method(pile_method.map(Into::into));
            let rec = rakedem::discrepancy::load(&recordings)?;
            let gamma =
                pipeline::gamma_or_calibrated(gamma, &pipe, &common.results, &common.profile)?;
            let candidates = rakedem::commands::candidates(&candidates)?;
            let gamma_sigma_ln = discover::gamma_sigma_ln(&gamma_interval, gamma)?;
            let opts = discover::DiscoverOptions {
                gamma,
                replicates,
                candidates,
                results: &common.results,
                workers: jobs.unwrap_or_else(rakedem::parallel::cores),
                gamma_sigma_ln,
                full_design,
            };
            if dry_run {
                let d = discover::dry_run(&ctx, &rec, &opts)?;
                println!(
                    "The search's first round (the baseline's replicates and every candidate's \
                     screen):\n\n{}\n\nEvery candidate's full design, on the catalog's range and on \
                     the ranges a pinned fit is widened to (the most the search can spend):\n\n{}",
                    d.screen.render(),
                    d.full.render()
                );
                return Ok(ExitCode::SUCCESS);
            }
            let r = discover::discover(&ctx, &rec, &opts, &out)?;
            for l in &r.summary {
                println!("{l}");
            }
            println!(
                "verdict: {}; report in {}/report.md",
                r.verdict,
                out.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Recordings { file } => {
            let r = rakedem::discrepancy::load(&file)?;
            println!("{}", rakedem::commands::recordings_table(&file, &r));
            Ok(ExitCode::SUCCESS)
        }
        Command::ExportLammps {
            scenario,
            out,
            sharp_blade,
            lammps_rolling,
        } => {
            let e = rakedem::lammps::export_file(
                &scenario,
                &out,
                rakedem::lammps::ExportOptions {
                    sharp_blade,
                    lammps_rolling,
                },
            )?;
            println!(
                "wrote {} and {}: {} particles, {} steps of {:.6e} s
run: (cd {} && lmp -in in.rakedem -log log.lammps), or mpirun -np N lmp …; measure: replicate measure bed --input {}/final.lammpstrj --scenario {}",
                e.deck.display(),
                e.data.display(),
                e.particles,
                e.steps,
                e.time_step,
                out.display(),
                out.display(),
                scenario.display()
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
            repeat,
            settled_by,
        } => {
            let opts = rakedem::bench::BenchOptions {
                settled_by,
                sizes,
                threads,
                steps,
                dir,
                lammps,
                seed,
                repeat,
            };
            let ms = rakedem::bench::run(&opts)?;
            println!("{}", rakedem::bench::table(&ms));
            let rs = rakedem::bench::ratios(&ms);
            if !rs.is_empty() {
                println!("{}", rakedem::bench::ratio_table(&rs));
            }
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

/// The pipeline file, with `--profile` checked against its profiles (the error lists them).
fn load_pipeline(a: &PipelineArgs) -> Result<pipeline::config::Pipeline> {
    let pipe = pipeline::config::Pipeline::load(&a.pipeline)?;
    pipe.profile(&a.profile)?;
    Ok(pipe)
}

/// How `all` and `run` run their jobs.
#[derive(clap::Args, Debug)]
struct RunFlags {
    /// Simulations at once (default: the number of cores).
    #[arg(long, value_parser = at_least_one)]
    jobs: Option<usize>,
    /// Rerun jobs even when their outputs are stored.
    #[arg(long)]
    force: bool,
    /// Only list what would run, with each job's particle-steps and estimated time.
    #[arg(long)]
    dry_run: bool,
}

fn run_pipeline(
    a: &PipelineArgs,
    stages: Vec<String>,
    run: &RunFlags,
    require_cached: bool,
    only: Vec<String>,
    executor: pipeline::Executor,
) -> Result<bool> {
    let pipe = load_pipeline(a)?;
    let dry_run = run.dry_run;
    let opts = pipeline::RunOptions {
        profile: a.profile.clone(),
        jobs: run.jobs.unwrap_or_else(rakedem::parallel::cores),
        force: run.force,
        dry_run,
        stages,
        results: a.results.clone(),
        require_cached,
        executor,
        only,
    };
    if dry_run {
        // Each job to run with its particles, steps and estimated time; the total.
        println!("{}", pipeline::dry_run(&pipe, &opts)?.render());
        return Ok(true);
    }
    let started = std::time::Instant::now();
    let reports = pipeline::run(&pipe, &opts)?;
    let (table, ok) = pipeline::report_table(&reports);
    println!("{table}");
    eprintln!(
        "profile {}: {:.0} s wall time",
        a.profile,
        started.elapsed().as_secs_f64()
    );
    Ok(ok)
}

fn draw_figures(a: &PipelineArgs) -> Result<()> {
    let pipe = load_pipeline(a)?;
    let sums = pipeline::summaries(&pipe, &a.results, &a.profile);
    let files = rakedem::figures::write_all(&sums, &a.figures_dir())?;
    eprintln!(
        "wrote {} figure files into {}",
        files.len(),
        a.figures_dir().display()
    );
    Ok(())
}

/// Writes the profile's report page (`figures/<profile>/index.html`).
fn write_report(a: &PipelineArgs, bands: &std::path::Path) -> Result<()> {
    let page = rakedem::report::write_report(
        &a.profile,
        &rakedem::report::ReportPaths {
            pipeline: &a.pipeline,
            results: &a.results,
            figures: &a.figures_dir(),
            bands,
        },
    )?;
    eprintln!("wrote {}", page.display());
    Ok(())
}

fn check(a: &PipelineArgs, bands: &std::path::Path) -> Result<bool> {
    let pipe = load_pipeline(a)?;
    let r = pipeline::check_profile(&pipe, &a.results, &a.profile, bands)?;
    println!("{}", r.text);
    if !r.failed.is_empty() {
        eprintln!("bands failed: {}", r.failed.join(", "));
    }
    // An entry that could not be evaluated is not a pass: the check is incomplete.
    if !r.not_run.is_empty() {
        eprintln!(
            "not run (no summary of their stages in profile {}): {}; `replicate run {} --profile {}` computes them",
            a.profile,
            r.not_run.join(", "),
            r.not_run_stages.join(" "),
            a.profile
        );
    }
    Ok(r.failed.is_empty() && r.not_run.is_empty())
}

/// A reader that stops early (`replicate status | head`) closes the pipe: the next print fails
/// with a broken pipe, which Rust's `println!` turns into a panic and a backtrace. Exit instead,
/// as a C tool killed by SIGPIPE would (status 128 + 13). Nothing is lost: every store write is a
/// complete directory renamed into place, and a job in flight continues from its checkpoint.
fn quiet_when_stdout_closes() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let msg = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if msg.contains("failed printing to stdout") && msg.contains("Broken pipe") {
            std::process::exit(141);
        }
        default(info);
    }));
}

fn main() -> ExitCode {
    quiet_when_stdout_closes();
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
