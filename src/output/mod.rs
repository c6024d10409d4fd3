//! Writing a run to disk: trajectory and final-state CSV, a LAMMPS text dump (OVITO and ParaView
//! read it), a log of energies and contacts, and a summary. Also the loop that drives a scenario
//! with a progress bar.
//!
//! Numbers are printed with Rust's shortest round-trip formatting (`{:e}`), so every value reads
//! back as the same f64.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use serde::Serialize;

use crate::dem::{EngineError, Simulation, WallShape};
use crate::scenario::Scenario;

/// The exact header of `trajectory.csv` and `final.csv`.
pub const SNAPSHOT_HEADER: &str = "time,id,x,y,z,vx,vy,vz,wx,wy,wz,radius";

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

pub use crate::atomic::write_atomic;

/// Writes `final.csv`-style snapshot of the current state to `path`, atomically.
pub fn write_snapshot(sim: &Simulation, path: &Path) -> Result<()> {
    write_atomic(path, |w| {
        writeln!(w, "{SNAPSHOT_HEADER}")?;
        write_snapshot_rows(sim, w)
    })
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
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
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
                .with_context(|| format!("the checkpoint has no length for {name}"))?;
            let f = fs::OpenOptions::new()
                .append(true)
                .open(&p)
                .with_context(|| format!("reopening {} to continue it", p.display()))?;
            let now = f.metadata()?.len();
            if now < len {
                anyhow::bail!(
                    "{} is shorter ({now} bytes) than at the checkpoint ({len} bytes): it was \
                     changed since; run again without --resume",
                    p.display()
                );
            }
            f.set_len(len)
                .with_context(|| format!("cutting {} back to the checkpoint", p.display()))?;
            f
        } else {
            File::create(&p).with_context(|| format!("creating {}", p.display()))?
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
            return Err(e.context("simulation stopped"));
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
    write_atomic(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value).map_err(std::io::Error::other)?;
        writeln!(w)
    })
}

/// Writes the result of a high-level experiment: `final.csv`, a one-frame `dump.lammpstrj`
/// and `measurements.json`.
pub fn write_experiment(dir: &Path, sim: &Simulation, result: &impl Serialize) -> Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    write_snapshot(sim, &dir.join("final.csv"))?;
    write_atomic(&dir.join("dump.lammpstrj"), |w| write_dump_frame(sim, w))?;
    write_json(&dir.join("measurements.json"), result)
}

/// Whether an error chain holds an engine blow-up (for exit codes and messages).
pub fn is_blow_up(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        matches!(
            c.downcast_ref::<EngineError>(),
            Some(EngineError::BlowUp { .. })
        )
    })
}

/// One particle of a snapshot (`final.csv` columns). SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct SnapshotRow {
    pub time: f64,
    pub id: usize,
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub angular_velocity: [f64; 3],
    pub radius: f64,
}

/// Reads a snapshot with exactly the columns of `final.csv`. Written by hand rather than through
/// a dataframe library: twelve numeric columns, and errors must name the file, line and column.
pub fn read_snapshot(path: &Path) -> Result<Vec<SnapshotRow>> {
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("");
    if header.trim() != SNAPSHOT_HEADER {
        anyhow::bail!(
            "{}: line 1: header must be `{SNAPSHOT_HEADER}`, found `{}`",
            path.display(),
            header.trim()
        );
    }
    let names: Vec<&str> = SNAPSHOT_HEADER.split(',').collect();
    let mut rows = Vec::new();
    for (k, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != names.len() {
            anyhow::bail!(
                "{}: line {}: {} fields, expected {}",
                path.display(),
                k + 2,
                f.len(),
                names.len()
            );
        }
        let mut v = [0.0f64; 12];
        for c in 0..12 {
            v[c] = f[c].trim().parse().map_err(|_| {
                anyhow::anyhow!(
                    "{}: line {}: column `{}`: `{}` is not a number",
                    path.display(),
                    k + 2,
                    names[c],
                    f[c]
                )
            })?;
        }
        rows.push(SnapshotRow {
            time: v[0],
            id: v[1] as usize,
            position: [v[2], v[3], v[4]],
            velocity: [v[5], v[6], v[7]],
            angular_velocity: [v[8], v[9], v[10]],
            radius: v[11],
        });
    }
    Ok(rows)
}

/// Reads the particles of a snapshot: a `final.csv`-style CSV file, or a LAMMPS text dump
/// (the last frame), told apart by the first line.
pub fn read_particles(path: &Path) -> Result<Vec<SnapshotRow>> {
    let head = fs::read_to_string(path)
        .with_context(|| format!("reading {}", path.display()))?
        .lines()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("")
        .to_string();
    if head.trim_start().starts_with("ITEM:") {
        read_lammps_dump(path)
    } else {
        read_snapshot(path)
    }
}

/// Reads the last frame of a LAMMPS text dump (`dump custom` / `write_dump custom`). Needs the
/// columns `id`, positions (`x y z`, unwrapped `xu yu zu`, or scaled `xs ys zs`, which are
/// converted with the frame's box) and `radius` or `diameter`; velocities and angular velocities
/// (`vx vy vz omegax omegay omegaz`) are read when present, zero otherwise. `time` is NaN: a
/// dump holds the step, not the time. Written by hand: the format is a few `ITEM:` headers, and
/// no maintained crate reads it.
pub fn read_lammps_dump(path: &Path) -> Result<Vec<SnapshotRow>> {
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let lines: Vec<&str> = text.lines().collect();
    let starts: Vec<usize> = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.trim() == "ITEM: TIMESTEP")
        .map(|(i, _)| i)
        .collect();
    let Some(&start) = starts.last() else {
        anyhow::bail!(
            "{}: no `ITEM: TIMESTEP` line: not a LAMMPS text dump",
            path.display()
        );
    };
    let err =
        |i: usize, what: String| anyhow::anyhow!("{}: line {}: {what}", path.display(), i + 1);
    let mut i = start + 2;
    let mut n: Option<usize> = None;
    let mut bounds = [[0.0f64; 2]; 3];
    while i < lines.len() {
        let l = lines[i].trim();
        if l == "ITEM: NUMBER OF ATOMS" {
            n = Some(
                lines
                    .get(i + 1)
                    .and_then(|t| t.trim().parse().ok())
                    .ok_or_else(|| err(i + 1, "expected the number of atoms".into()))?,
            );
            i += 2;
        } else if l.starts_with("ITEM: BOX BOUNDS") {
            for (k, b) in bounds.iter_mut().enumerate() {
                let f: Vec<f64> = lines
                    .get(i + 1 + k)
                    .map(|t| {
                        t.split_whitespace()
                            .filter_map(|x| x.parse().ok())
                            .collect()
                    })
                    .unwrap_or_default();
                if f.len() < 2 {
                    return Err(err(i + 1 + k, "expected `lo hi` box bounds".into()));
                }
                *b = [f[0], f[1]];
            }
            i += 4;
        } else if let Some(cols) = l.strip_prefix("ITEM: ATOMS") {
            let cols: Vec<&str> = cols.split_whitespace().collect();
            let col = |names: &[&str]| {
                names
                    .iter()
                    .find_map(|nm| cols.iter().position(|c| c == nm))
            };
            let id = col(&["id"]).ok_or_else(|| err(i, "no `id` column".into()))?;
            let opt3 = |a: &str, b: &str, c: &str| match (col(&[a]), col(&[b]), col(&[c])) {
                (Some(a), Some(b), Some(c)) => Some([a, b, c]),
                _ => None,
            };
            let (pos, scaled) = if let Some(p) = opt3("x", "y", "z") {
                (p, false)
            } else if let Some(p) = opt3("xu", "yu", "zu") {
                (p, false)
            } else if let Some(p) = opt3("xs", "ys", "zs") {
                (p, true)
            } else {
                return Err(err(
                    i,
                    "no position columns (x y z, xu yu zu or xs ys zs)".into(),
                ));
            };
            let (rad, is_diam) = match (col(&["radius"]), col(&["diameter"])) {
                (Some(r), _) => (r, false),
                (None, Some(d)) => (d, true),
                _ => return Err(err(i, "no `radius` or `diameter` column".into())),
            };
            let vel = opt3("vx", "vy", "vz");
            let om = opt3("omegax", "omegay", "omegaz");
            let n =
                n.ok_or_else(|| err(i, "`ITEM: ATOMS` before `ITEM: NUMBER OF ATOMS`".into()))?;
            let mut rows = Vec::with_capacity(n);
            for k in 0..n {
                let li = i + 1 + k;
                let f: Vec<&str> = lines
                    .get(li)
                    .ok_or_else(|| err(li, format!("file ends after {k} of {n} atoms")))?
                    .split_whitespace()
                    .collect();
                if f.len() < cols.len() {
                    return Err(err(
                        li,
                        format!("{} fields, expected {}", f.len(), cols.len()),
                    ));
                }
                let num = |c: usize| -> Result<f64> {
                    f[c].parse::<f64>().map_err(|_| {
                        err(
                            li,
                            format!("column `{}`: `{}` is not a number", cols[c], f[c]),
                        )
                    })
                };
                let mut p = [num(pos[0])?, num(pos[1])?, num(pos[2])?];
                if scaled {
                    for a in 0..3 {
                        p[a] = bounds[a][0] + p[a] * (bounds[a][1] - bounds[a][0]);
                    }
                }
                let three = |c: Option<[usize; 3]>| -> Result<[f64; 3]> {
                    Ok(match c {
                        Some([a, b, c]) => [num(a)?, num(b)?, num(c)?],
                        None => [0.0; 3],
                    })
                };
                let r = num(rad)?;
                rows.push(SnapshotRow {
                    time: f64::NAN,
                    id: num(id)? as usize,
                    position: p,
                    velocity: three(vel)?,
                    angular_velocity: three(om)?,
                    radius: if is_diam { 0.5 * r } else { r },
                });
            }
            rows.sort_by_key(|r| r.id);
            return Ok(rows);
        } else {
            i += 1;
        }
    }
    anyhow::bail!(
        "{}: the last frame (line {}) has no `ITEM: ATOMS` section",
        path.display(),
        start + 1
    )
}
