//! Truth runs made by LAMMPS (`replicate conceal --engine lammps`): recordings this project's
//! engine did not make (issue #15, item 7).
//!
//! Each raking condition's truth job (the same [`RakeSpec`] rakedem would run: particles,
//! materials, blade, time step, with the concealed mechanism applied) is exported with
//! [`crate::lammps::export_spec`] and run by `lmp`; its last state (`final.lammpstrj`) is
//! measured by the same bed measurement a rakedem job's end uses ([`measure_bed`]). What the
//! recordings then carry besides the mechanism is the other code's model, stated in every
//! recording's `source`:
//! - rolling resistance in LAMMPS' own terms (`rolling sds` with constant k_roll and gamma_roll,
//!   [`crate::lammps::rolling_in_lammps_terms`]), not rakedem's k_r = 8G*a;
//! - DMT particle–wall cohesion with the JKR pull-off force (docs/lammps.md Q4);
//! - a sharp, rigid blade (rakedem's has a rounded edge on a compliant mount; a moving rounded
//!   region is not possible in LAMMPS 29Sep2021);
//! - LAMMPS' own neighbour lists, integrator and order of summation.
//!
//! Piles (`repose` groups) are refused: the funnel, lifted cylinder and dish are shells of
//! revolution no LAMMPS region reproduces. Clumps are refused by the export.
//!
//! Runs are cached by content: the key is the SHA-256 of the deck and the data file, and a
//! finished run lives in `RESULTS/<profile>/conceal-lammps/<key>/` (`final.lammpstrj`, the
//! log, `final.csv` converted for the readers of stored runs, and `result.json`). A run is moved
//! there only once LAMMPS has finished, so a killed run leaves nothing that looks finished.

use std::path::{Path, PathBuf};
use std::process::Command;

use super::model::{Context, Group, ModelError, Numerics, Run, RunOutput};
use crate::analysis::Sphere;
use crate::lammps::{ExportError, ExportOptions, export_spec};
use crate::pipeline::job::{JobResult, JobSpec};
use crate::scenario::RakeResult;

/// Why a LAMMPS truth run cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum LammpsTruthError {
    /// A pile: its walls cannot be exported.
    #[error(
        "`--engine lammps` makes raking recordings only: the pile at {conditions} needs the \
         funnel, lifted cylinder and dish, shells of revolution no LAMMPS 29Sep2021 region \
         reproduces; leave angle-of-repose observations out of the design"
    )]
    Pile { conditions: String },
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Spec(#[from] crate::scenario::SpecError),
    #[error(transparent)]
    Export(#[from] ExportError),
    /// `lmp` could not be started.
    #[error("starting `{}` (install Debian's `lammps`, or pass --lammps-binary): {error}", .binary.display())]
    Start {
        binary: PathBuf,
        error: std::io::Error,
    },
    /// LAMMPS stopped with an error.
    #[error("LAMMPS failed in {} (exit {code:?}); its log: {}\n{tail}", .dir.display(), .dir.join("log.lammps").display())]
    Failed {
        dir: PathBuf,
        code: Option<i32>,
        tail: String,
    },
    #[error(transparent)]
    Snapshot(#[from] crate::snapshot::SnapshotError),
    #[error(transparent)]
    Measure(#[from] crate::analysis::MeasureError),
    #[error("{}: {error}", .path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

type Result<T, E = LammpsTruthError> = std::result::Result<T, E>;

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LammpsTruthError {
    let path = path.to_path_buf();
    move |error| LammpsTruthError::Io { path, error }
}

/// What the recordings of a LAMMPS-made run say about it (appended to each `source`).
pub const SOURCE_NOTE: &str = "made by LAMMPS 29Sep2021 (`pair_style granular`) from the \
    deck `replicate export-lammps` writes: rolling resistance as LAMMPS' `rolling sds` with \
    constant coefficients, DMT wall cohesion, a sharp rigid blade";

/// Runs every group's truth job with LAMMPS (`lmp`, one process each, `workers` at a time),
/// or takes it from the cache; returns the runs as discovery reads them.
pub fn simulate(
    ctx: &Context,
    groups: &[Group],
    runs: &[Run],
    numerics: &Numerics,
    results: &Path,
    lmp: &Path,
    workers: usize,
) -> Result<Vec<RunOutput>> {
    let root = results.join(&ctx.profile_name).join("conceal-lammps");
    let mut todo = Vec::new();
    for r in runs {
        let g = &groups[r.group];
        let conditions = super::residuals::conditions_in_words(&g.conditions);
        let JobSpec::Rake(rake) = ctx.spec(g, &r.model, numerics, r.seed)? else {
            return Err(LammpsTruthError::Pile { conditions });
        };
        todo.push((rake, conditions));
    }
    let out: std::sync::Mutex<Vec<Option<Result<RunOutput>>>> =
        std::sync::Mutex::new((0..todo.len()).map(|_| None).collect());
    let indexed: Vec<usize> = (0..todo.len()).collect();
    crate::parallel::for_each_queued(indexed, workers, |k| {
        let (rake, conditions) = &todo[k];
        let r = run_one(rake, conditions, &root, lmp);
        if let Ok(run) = &r {
            eprintln!("LAMMPS truth at {conditions}: {}", run.dir.display());
        }
        out.lock().unwrap()[k] = Some(r);
    });
    out.into_inner()
        .unwrap()
        .into_iter()
        .map(|r| r.expect("every queued run reports"))
        .collect()
}

/// One raking truth run: export, run (unless cached), measure.
fn run_one(
    rake: &crate::scenario::RakeSpec,
    conditions: &str,
    root: &Path,
    lmp: &Path,
) -> Result<RunOutput> {
    let spec = rake.simulation_spec()?;
    std::fs::create_dir_all(root).map_err(io(root))?;
    let scratch = root.join(format!(
        "tmp-{}-{}",
        std::process::id(),
        crate::digest::sha256_hex(conditions.as_bytes())[..8].to_owned()
    ));
    if scratch.exists() {
        std::fs::remove_dir_all(&scratch).map_err(io(&scratch))?;
    }
    let name = format!("conceal truth at {conditions}");
    let export = export_spec(
        &spec,
        rake.duration(),
        &scratch,
        &name,
        ExportOptions {
            sharp_blade: true,
            lammps_rolling: true,
        },
    )?;
    let mut bytes = std::fs::read(&export.deck).map_err(io(&export.deck))?;
    bytes.extend(std::fs::read(&export.data).map_err(io(&export.data))?);
    let key = crate::digest::sha256_hex(&bytes)[..16].to_owned();
    let dir = root.join(&key);
    let dump = dir.join("final.lammpstrj");
    if dump.exists() {
        std::fs::remove_dir_all(&scratch).map_err(io(&scratch))?;
    } else {
        let status = Command::new(lmp)
            .args(["-in", "in.rakedem", "-log", "log.lammps", "-screen", "none"])
            .current_dir(&scratch)
            .status()
            .map_err(|error| LammpsTruthError::Start {
                binary: lmp.to_path_buf(),
                error,
            })?;
        if !status.success() || !scratch.join("final.lammpstrj").exists() {
            let log = std::fs::read_to_string(scratch.join("log.lammps")).unwrap_or_default();
            let tail: Vec<&str> = log.lines().rev().take(12).collect();
            return Err(LammpsTruthError::Failed {
                dir: scratch,
                code: status.code(),
                tail: tail.into_iter().rev().collect::<Vec<_>>().join("\n"),
            });
        }
        if dir.join("final.lammpstrj").exists() {
            // Another process finished the same run meanwhile: the same deck gives the same
            // run, so its copy is kept and ours dropped.
            std::fs::remove_dir_all(&scratch).map_err(io(&scratch))?;
        } else {
            if dir.exists() {
                // A directory without the dump was left by no finished run.
                std::fs::remove_dir_all(&dir).map_err(io(&dir))?;
            }
            std::fs::rename(&scratch, &dir).map_err(io(&dir))?;
        }
    }
    let rows = crate::snapshot::read_particles(&dump)?;
    let spheres: Vec<Sphere> = rows.iter().map(Sphere::from).collect();
    let result = measure(rake, &spheres, spec.particles.len(), &export)?;
    // `final.csv` for the readers of stored runs (layer diameter, height profile).
    let csv = dir.join("final.csv");
    crate::atomic::write(&csv, |w| {
        use std::io::Write as _;
        writeln!(w, "{}", crate::snapshot::SNAPSHOT_HEADER)?;
        for p in &rows {
            let (x, v, om) = (p.position, p.velocity, p.angular_velocity);
            writeln!(
                w,
                "{:e},{},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
                p.time, p.id, x[0], x[1], x[2], v[0], v[1], v[2], om[0], om[1], om[2], p.radius
            )?;
        }
        Ok(())
    })
    .map_err(|e| LammpsTruthError::Io {
        path: csv.clone(),
        error: std::io::Error::other(e.to_string()),
    })?;
    let json = dir.join("result.json");
    std::fs::write(&json, serde_json::to_string_pretty(&result)?).map_err(io(&json))?;
    Ok(RunOutput {
        result: JobResult::Rake(result),
        // A truth run, never one of a discovery's simulations.
        seconds: 0.0,
        dir,
        bed: Some((rake.length, rake.width)),
        clumps: Vec::new(),
    })
}

/// The bed measures of a raking job's end (as `RakeSpec::run` computes them) on a state LAMMPS
/// made. The contact-angle histogram is not sampled (no intermediate states are read), and the
/// blade's final position is not known (NaN).
pub fn measure(
    rake: &crate::scenario::RakeSpec,
    spheres: &[Sphere],
    generated: usize,
    export: &crate::lammps::Export,
) -> Result<RakeResult> {
    let end = crate::scenario::rake::RunEnd {
        particles: generated,
        removed: generated.saturating_sub(spheres.len()),
        blade_rear_final: f64::NAN,
        angles: None,
        steps: export.steps,
        time_step: export.time_step,
        jams: Vec::new(),
    };
    Ok(RakeResult::measure(rake, spheres, end)?)
}
