//! Writing a run to disk: trajectory and final-state CSV, a LAMMPS text dump (OVITO and ParaView
//! read it), a log of energies and contacts, and a summary. Also the loop that drives a scenario
//! with a progress bar.
//!
//! Numbers are printed with Rust's shortest round-trip formatting (`{:e}`), so every value reads
//! back as the same f64.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use crate::dem::{Simulation, WallShape};
use crate::scenario::{CheckpointError, Experiment, FileError, RunError, Scenario};
pub use crate::snapshot::{
    SNAPSHOT_HEADER, SnapshotError, SnapshotRow, read_lammps_dump, read_particles, read_snapshot,
};

/// Why a run could not be written to disk, or a scenario file not run. A variant that wraps
/// another error says its text in its own message and does not also give it as its `source`
/// (a printed chain would repeat it); a transparent variant is the inner error unchanged.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A directory or an output file that cannot be created.
    #[error("creating {}: {error}", .path.display())]
    Create {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The scenario file cannot be read, or does not parse or validate.
    #[error(transparent)]
    File(#[from] FileError),
    /// A snapshot named by a `from` entry that cannot be read.
    #[error("reading {} (a `from` entry): {error}", .path.display())]
    ReadFrom {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A resumed run whose checkpoint records no length for one of its files.
    #[error("the checkpoint has no length for {name}")]
    NoLength { name: String },
    /// An output a resumed run cannot reopen.
    #[error("reopening {} to continue it: {error}", .path.display())]
    Reopen {
        path: PathBuf,
        error: std::io::Error,
    },
    /// An output shorter (`now` bytes) than at the checkpoint (`len` bytes).
    #[error(
        "{} is shorter ({now} bytes) than at the checkpoint ({len} bytes): it was changed since; \
         run again without --resume",
        .path.display()
    )]
    Shorter { path: PathBuf, now: u64, len: u64 },
    /// An output that cannot be cut back to its length at the checkpoint.
    #[error("cutting {} back to the checkpoint: {error}", .path.display())]
    Cut {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The simulation of an explicit scenario file failed while it ran.
    #[error("simulation stopped: {0}")]
    Stopped(RunError),
    /// An experiment that failed, or a run that could not start (from its checkpoint).
    #[error(transparent)]
    Scenario(#[from] RunError),
    /// The run's checkpoint could not be removed.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// Running the scenario file at `path`.
    #[error("running {}: {error}", .path.display())]
    Running {
        path: PathBuf,
        error: Box<OutputError>,
    },
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Atomic(#[from] AtomicError),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

impl OutputError {
    /// Whether the error holds an engine blow-up (for exit codes and messages).
    pub fn is_blow_up(&self) -> bool {
        match self {
            OutputError::Stopped(e) | OutputError::Scenario(e) => e.is_blow_up(),
            OutputError::Running { error, .. } => error.is_blow_up(),
            _ => false,
        }
    }
}

type Result<T, E = OutputError> = std::result::Result<T, E>;

/// The error of creating `path` (a directory or a file).
fn creating(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError {
    let path = path.to_path_buf();
    move |error| OutputError::Create { path, error }
}

/// Appends one CSV row per live particle at the current time.
pub fn write_snapshot_rows(sim: &Simulation, w: &mut impl Write) -> std::io::Result<()> {
    let t = sim.time();
    let (x, v, om, r, alive) = (
        sim.positions(),
        sim.velocities(),
        sim.angular_velocities(),
        sim.radii(),
        sim.alive(),
    );
    for i in 0..sim.len() {
        if alive[i] {
            writeln!(
                w,
                "{t:e},{i},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
                x[i].x, x[i].y, x[i].z, v[i].x, v[i].y, v[i].z, om[i].x, om[i].y, om[i].z, r[i]
            )?;
        }
    }
    Ok(())
}

pub use crate::atomic::{AtomicError, write as write_atomic};

/// Writes `final.csv`-style snapshot of the current state to `path`, atomically.
pub fn write_snapshot(sim: &Simulation, path: &Path) -> Result<()> {
    Ok(write_atomic(path, |w| {
        writeln!(w, "{SNAPSHOT_HEADER}")?;
        write_snapshot_rows(sim, w)
    })?)
}

/// Appends one frame of a LAMMPS text dump (`ITEM: ATOMS id type radius x y z ...`).
pub fn write_dump_frame(sim: &Simulation, w: &mut impl Write) -> std::io::Result<()> {
    let d = sim.domain();
    let alive = sim.alive();
    let n = alive.iter().filter(|a| **a).count();
    let b = |k: usize| if d.periodic[k] { "pp" } else { "ff" };
    writeln!(
        w,
        "ITEM: TIMESTEP\n{}\nITEM: NUMBER OF ATOMS\n{n}",
        sim.steps()
    )?;
    writeln!(w, "ITEM: BOX BOUNDS {} {} {}", b(0), b(1), b(2))?;
    for k in 0..3 {
        writeln!(w, "{:e} {:e}", d.min[k], d.max[k])?;
    }
    writeln!(
        w,
        "ITEM: ATOMS id type radius x y z vx vy vz omegax omegay omegaz"
    )?;
    let (x, v, om, r) = (
        sim.positions(),
        sim.velocities(),
        sim.angular_velocities(),
        sim.radii(),
    );
    for i in 0..sim.len() {
        if alive[i] {
            writeln!(
                w,
                "{} {} {:e} {:e} {:e} {:e} {:e} {:e} {:e} {:e} {:e} {:e}",
                i + 1,
                sim.material_of(i) + 1,
                r[i],
                x[i].x,
                x[i].y,
                x[i].z,
                v[i].x,
                v[i].y,
                v[i].z,
                om[i].x,
                om[i].y,
                om[i].z
            )?;
        }
    }
    Ok(())
}

/// The header of `log.csv`.
pub const LOG_HEADER: &str = "time,step,kinetic_translational,kinetic_rotational,potential_gravity,\
pair_contacts,wall_contacts,max_overlap_over_diameter,particles,removed,lost,rebuilds,blade_x";

/// Appends one line of `log.csv`: energies [J], contact counts, the largest overlap over the
/// smaller diameter, particle counts, neighbour rebuilds and the blade's front x [m] (empty
/// without a blade).
pub fn write_log_line(sim: &Simulation, w: &mut impl Write) -> std::io::Result<()> {
    let e = sim.energies();
    let (pc, wc) = sim.contact_counts();
    let live = sim.alive().iter().filter(|a| **a).count();
    let blade = sim
        .walls()
        .iter()
        .find_map(|wall| match wall.shape {
            WallShape::Blade { front, .. } => {
                Some(format!("{:e}", front + wall.shift(sim.time()).x))
            }
            _ => None,
        })
        .unwrap_or_default();
    writeln!(
        w,
        "{:e},{},{:e},{:e},{:e},{pc},{wc},{:e},{live},{},{},{},{blade}",
        sim.time(),
        sim.steps(),
        e.kinetic_translational,
        e.kinetic_rotational,
        e.potential_gravity,
        sim.max_overlap_over_diameter(),
        sim.removed(),
        sim.lost(),
        sim.rebuilds()
    )
}

/// What a run reports in `summary.json` (deterministic: same bytes for the same inputs).
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    pub particles: usize,
    pub remaining: usize,
    pub removed: usize,
    pub lost: usize,
    /// [s]
    pub time_step: f64,
    /// [s]
    pub rayleigh_time_min: f64,
    pub steps: u64,
    /// [s]
    pub simulated_time: f64,
    pub neighbor_rebuilds: u64,
    /// Jam events: intervals in which powder lifted a mounted wall off its stop.
    pub jams: Vec<crate::dem::JamEvent>,
}

/// How long a run took, in `timing.json` (kept apart: it differs from run to run).
#[derive(Debug, Clone, Serialize)]
pub struct RunTiming {
    pub wall_seconds: f64,
    pub particle_steps_per_second: f64,
    pub threads: usize,
}

/// Which files a run writes.
#[derive(Debug, Clone, Copy)]
pub struct OutputOptions {
    /// Write `trajectory.csv` (every frame).
    pub trajectory: bool,
    /// Write `dump.lammpstrj` (every frame).
    pub dump: bool,
    /// Show a progress bar (only drawn on a terminal).
    pub progress: bool,
}

impl Default for OutputOptions {
    fn default() -> Self {
        OutputOptions {
            trajectory: true,
            dump: true,
            progress: true,
        }
    }
}

/// Where `run_to_dir` had got to: the next frame and the lengths of the files it appends to.
#[derive(Debug, Serialize, serde::Deserialize)]
struct DirProgress {
    frame: u64,
    lengths: Vec<(String, u64)>,
}

/// Runs a scenario to its duration, writing outputs into `dir`. With a checkpointer it saves
/// its state as checkpoints fall due and, when `dir` holds one, continues from it: the files it
/// appends to are cut back to their length at that checkpoint, so every output is bitwise that
/// of an uninterrupted run.
pub fn run_to_dir(
    scenario: Scenario,
    dir: &Path,
    opts: OutputOptions,
    mut ck: Option<&mut crate::scenario::Checkpointer>,
) -> Result<(RunSummary, RunTiming)> {
    fs::create_dir_all(dir).map_err(creating(dir))?;
    let fresh = DirProgress {
        frame: 0,
        lengths: Vec::new(),
    };
    let (mut sim, at) = crate::scenario::checkpoint::start(scenario.spec, &ck, fresh)?;
    let resumed = at.frame > 0;
    let open = |name: &str| -> Result<(String, BufWriter<File>)> {
        let p = dir.join(name);
        let f = if resumed {
            let len = at
                .lengths
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, l)| *l)
                .ok_or_else(|| OutputError::NoLength { name: name.into() })?;
            let f = fs::OpenOptions::new()
                .append(true)
                .open(&p)
                .map_err(|error| OutputError::Reopen {
                    path: p.clone(),
                    error,
                })?;
            let now = f.metadata()?.len();
            if now < len {
                return Err(OutputError::Shorter { path: p, now, len });
            }
            f.set_len(len).map_err(|error| OutputError::Cut {
                path: p.clone(),
                error,
            })?;
            f
        } else {
            File::create(&p).map_err(creating(&p))?
        };
        Ok((name.to_string(), BufWriter::new(f)))
    };
    let mut files = vec![open("log.csv")?];
    if opts.trajectory {
        files.push(open("trajectory.csv")?);
    }
    if opts.dump {
        files.push(open("dump.lammpstrj")?);
    }
    if !resumed {
        writeln!(files[0].1, "{LOG_HEADER}")?;
        if opts.trajectory {
            writeln!(files[1].1, "{SNAPSHOT_HEADER}")?;
        }
    }
    let frames = (scenario.duration / scenario.output_interval)
        .round()
        .max(1.0) as u64;
    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(frames);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} frames  {elapsed} < {eta}  {msg}",
            )
            .expect("static template"),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let started = Instant::now();
    let steps0 = sim.steps();
    let emit = |sim: &Simulation, files: &mut [(String, BufWriter<File>)]| -> Result<()> {
        for (name, w) in files.iter_mut() {
            match name.as_str() {
                "log.csv" => write_log_line(sim, w)?,
                "trajectory.csv" => write_snapshot_rows(sim, w)?,
                _ => write_dump_frame(sim, w)?,
            }
        }
        Ok(())
    };
    if !resumed {
        emit(&sim, &mut files)?;
    }
    for k in at.frame.max(1)..=frames {
        let target = (k as f64 * scenario.output_interval).min(scenario.duration);
        // The files are flushed before a checkpoint records their lengths.
        let mut lengths = Vec::with_capacity(files.len());
        for (name, w) in files.iter_mut() {
            w.flush()?;
            if ck.is_some() {
                // On disk before a checkpoint can record the length.
                w.get_ref().sync_data()?;
            }
            lengths.push((name.clone(), w.get_ref().metadata()?.len()));
        }
        let progress = DirProgress { frame: k, lengths };
        if let Err(e) = crate::scenario::checkpoint::advance(&mut sim, target, &mut ck, &progress) {
            // Keep what was written up to the failure, then report it.
            emit(&sim, &mut files).ok();
            return Err(OutputError::Stopped(e));
        }
        emit(&sim, &mut files)?;
        bar.set_position(k);
        bar.set_message(format!("t = {:.3e} s", sim.time()));
    }
    for (_, w) in files.iter_mut() {
        w.flush()?;
    }
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    write_snapshot(&sim, &dir.join("final.csv"))?;
    let live = sim.alive().iter().filter(|a| **a).count();
    let steps = sim.steps() - steps0;
    let summary = RunSummary {
        particles: sim.len(),
        remaining: live,
        removed: sim.removed(),
        lost: sim.lost(),
        time_step: sim.dt(),
        rayleigh_time_min: sim.rayleigh_time_min(),
        steps: sim.steps(),
        simulated_time: sim.time(),
        neighbor_rebuilds: sim.rebuilds(),
        jams: sim.jams().to_vec(),
    };
    let timing = RunTiming {
        wall_seconds: wall,
        particle_steps_per_second: if wall > 0.0 {
            sim.len() as f64 * steps as f64 / wall
        } else {
            0.0
        },
        threads: rayon::current_num_threads(),
    };
    write_json(&dir.join("summary.json"), &summary)?;
    write_json(&dir.join("timing.json"), &timing)?;
    if let Some(ck) = ck {
        ck.remove()?;
    }
    Ok((summary, timing))
}

/// Writes pretty JSON atomically.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    Ok(write_atomic(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value).map_err(std::io::Error::other)?;
        writeln!(w)
    })?)
}

/// Writes the result of a high-level experiment: `final.csv`, a one-frame `dump.lammpstrj`
/// and `measurements.json`.
pub fn write_experiment(dir: &Path, sim: &Simulation, result: &impl Serialize) -> Result<()> {
    fs::create_dir_all(dir).map_err(creating(dir))?;
    write_snapshot(sim, &dir.join("final.csv"))?;
    write_atomic(&dir.join("dump.lammpstrj"), |w| write_dump_frame(sim, w))?;
    write_json(&dir.join("measurements.json"), result)
}

/// Whether an error holds an engine blow-up (for exit codes and messages).
pub fn is_blow_up(e: &OutputError) -> bool {
    e.is_blow_up()
}

/// What `replicate sim` is asked to do besides running the file.
#[derive(Debug, Clone, Copy, Default)]
pub struct SimOptions {
    /// Skip `trajectory.csv`.
    pub no_trajectory: bool,
    /// Skip `dump.lammpstrj`.
    pub no_dump: bool,
    /// Save the whole state into `OUT/checkpoint.ckpt` at this wall-clock interval.
    pub checkpoint_every: Option<std::time::Duration>,
    /// Continue from `OUT/checkpoint.ckpt` when there is one.
    pub resume: bool,
}

/// What a scenario file's run gave.
#[derive(Debug, Clone)]
pub enum SimReport {
    /// A `kind: rake` / `kind: drop` experiment: its result as pretty JSON.
    Experiment(String),
    /// An explicit scenario file run by [`run_to_dir`].
    Run(RunSummary, RunTiming),
}

/// Runs a scenario file of any kind ([`crate::scenario::parse_any`]) into `out` (`replicate
/// sim`): an experiment writes [`write_experiment`]'s files, an explicit file [`run_to_dir`]'s.
pub fn run_file(path: &Path, out: &Path, o: &SimOptions) -> Result<SimReport> {
    use crate::scenario::{self, AnyScenario};
    let (text, parsed) = scenario::read_any(path)?;
    fs::create_dir_all(out).map_err(creating(out))?;
    let ck_path = out.join("checkpoint.ckpt");
    if !o.resume && ck_path.exists() {
        fs::remove_file(&ck_path)?;
    }
    // A checkpoint belongs to this scenario text, the snapshots its `from` entries read and the
    // outputs asked for.
    let mut tagged = text.clone().into_bytes();
    if let AnyScenario::Explicit(f) = &parsed {
        let base = path.parent().unwrap_or(Path::new(""));
        for from in f.particles.iter().filter_map(|p| p.from.as_ref()) {
            let file = base.join(&from.file);
            tagged.extend(fs::read(&file).map_err(|error| OutputError::ReadFrom {
                path: file.clone(),
                error,
            })?);
        }
    }
    tagged.extend(format!("trajectory={} dump={}", !o.no_trajectory, !o.no_dump).bytes());
    // Without --checkpoint-every a resumed run saves no new checkpoints.
    let mut ck = (o.checkpoint_every.is_some() || o.resume).then(|| {
        scenario::Checkpointer::new(
            &ck_path,
            o.checkpoint_every.unwrap_or(std::time::Duration::MAX),
        )
        .with_tag(crate::digest::sha256_hex(&tagged))
    });
    let running = |error: OutputError| OutputError::Running {
        path: path.to_path_buf(),
        error: Box::new(error),
    };
    let file = match parsed {
        AnyScenario::Explicit(f) => *f,
        AnyScenario::Rake(spec) => {
            let (result, sim) = spec
                .run_checkpointed(ck.as_mut())
                .map_err(|e| running(e.into()))?;
            return finish_experiment(out, &sim, &result, ck.as_ref());
        }
        AnyScenario::Drop(spec) => {
            let (result, sim) = spec
                .run_checkpointed(ck.as_mut())
                .map_err(|e| running(e.into()))?;
            return finish_experiment(out, &sim, &result, ck.as_ref());
        }
    };
    let sc = file
        .to_spec_for(path)
        .map_err(FileError::in_file(path, &text))?;
    let opts = OutputOptions {
        trajectory: !o.no_trajectory,
        dump: !o.no_dump,
        progress: true,
    };
    let (s, t) = run_to_dir(sc, out, opts, ck.as_mut()).map_err(running)?;
    Ok(SimReport::Run(s, t))
}

/// Writes an experiment's files, drops its checkpoint and returns its result as pretty JSON.
fn finish_experiment(
    out: &Path,
    sim: &Simulation,
    result: &impl Serialize,
    ck: Option<&crate::scenario::Checkpointer>,
) -> Result<SimReport> {
    write_experiment(out, sim, result)?;
    if let Some(ck) = ck {
        ck.remove()?;
    }
    Ok(SimReport::Experiment(serde_json::to_string_pretty(result)?))
}
