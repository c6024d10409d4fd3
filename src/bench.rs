//! `replicate bench`: particle-steps per second and memory per particle on a dense cohesive bed
//! of 45–75 µm Ti-6Al-4V (JKR + Mindlin, γ = 0.1 mJ/m², E = 10 MPa) pushed by a blade, and the
//! same bed run by LAMMPS (`pair_style granular`) back to back.
//!
//! The bed is made once per N (lattice fill, settled under gravity onto a steel floor between two
//! steel end walls, y periodic) and cached as a snapshot; each measurement then starts a fresh
//! process from it, so peak memory belongs to that run alone. LAMMPS 29Sep2021 cannot run
//! cohesive (JKR) walls (docs/lammps.md, Q4), so in both engines the walls are Hertz (γ = 0 for
//! particle–wall contacts) and particle–particle contacts are JKR.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::dem::{
    self, ContactModel, DiameterDistribution, Domain, EngineError, GenerateError, Material,
    PairOverride, ParticleInit, Placement, Simulation, SimulationSpec, TimeStep, V3, Wall,
    WallShape,
};
use crate::output::{self, AtomicError, OutputError, SnapshotError};

/// Why a benchmark could not be made or measured. The transparent variants are the inner error
/// unchanged; the others say the command or file at fault.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The lattice of the bed cannot be generated.
    #[error(transparent)]
    Generate(#[from] GenerateError),
    /// The engine refuses the bed or fails while settling or measuring it.
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// A bed file with `found` particles where `expected` were asked for.
    #[error("{}: {found} particles, expected {expected}", .path.display())]
    BedSize {
        path: PathBuf,
        found: usize,
        expected: usize,
    },
    /// `lmp` (or `mpirun`) cannot be started.
    #[error("running lmp (install Debian's `lammps` package): {0}")]
    Lmp(std::io::Error),
    /// `lmp` ended with an error: its standard error and the end of its standard output
    /// (where LAMMPS writes its `ERROR:` lines).
    #[error("lmp failed: {stderr}\n{stdout_tail}")]
    LmpFailed { stderr: String, stdout_tail: String },
    /// A line the LAMMPS output lacks (`key`: how it starts).
    #[error("no `{key}` line in the LAMMPS output")]
    NoLine { key: String },
    /// A `bench-one` child process ended with an error (its standard error).
    #[error("bench-one failed: {stderr}")]
    BenchOneFailed { stderr: String },
    #[error(transparent)]
    Snapshot(#[from] SnapshotError),
    #[error(transparent)]
    Atomic(#[from] AtomicError),
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

type Result<T, E = BenchError> = std::result::Result<T, E>;

/// Width of the periodic y axis [m] (more than twice the interaction range).
const WIDTH: f64 = 6.0e-4;
/// Bed length per particle [m]: a settled bed about 0.6 mm deep.
const LENGTH_PER_PARTICLE: f64 = 5.2e-7;
/// Blade speed [m/s] and gap [m] during the measurement.
const BLADE_SPEED: f64 = 0.1;
const BLADE_GAP: f64 = 1.0e-4;
const BLADE_THICKNESS: f64 = 1.0e-4;

/// Ti-6Al-4V and steel as the benchmark uses them.
pub fn materials() -> Vec<Material> {
    let ti = Material::ti64(1.0e-4);
    // Steel with the particles' elastic constants, as LAMMPS mixes a wall (bench_bed.in).
    let steel = Material {
        density: 7900.0,
        surface_energy: 0.0,
        ..ti.clone()
    };
    vec![ti, steel]
}

/// The box for N particles.
pub fn domain(n: usize) -> Domain {
    let lx = (n as f64 * LENGTH_PER_PARTICLE).max(4.0e-4);
    Domain {
        min: V3::zeros(),
        max: V3::new(lx, WIDTH, 3.0e-3),
        periodic: [false, true, false],
    }
}

fn base_spec(n: usize, particles: Vec<ParticleInit>, walls: Vec<Wall>) -> SimulationSpec {
    SimulationSpec {
        materials: materials(),
        // Non-cohesive walls in both engines (LAMMPS JKR walls are broken).
        overrides: vec![(
            (0, 1),
            PairOverride {
                surface_energy: Some(0.0),
                ..Default::default()
            },
        )],
        contact: ContactModel::default(),
        gravity: V3::new(0.0, 0.0, -9.81),
        domain: domain(n),
        particles,
        walls,
        remove_below: None,
        time_step: TimeStep::Auto {
            fraction: dem::simulation::AUTO_RAYLEIGH_FRACTION,
        },
        skin: None,
        max_overlap_fraction: 0.2,
        allow_initial_overlap: true,
        clumps: vec![],
    }
}

fn box_walls(n: usize) -> Vec<Wall> {
    let lx = domain(n).max.x;
    vec![
        Wall::fixed(
            WallShape::Plane {
                point: V3::zeros(),
                normal: V3::z(),
            },
            1,
        ),
        Wall::fixed(
            WallShape::Plane {
                point: V3::zeros(),
                normal: V3::x(),
            },
            1,
        ),
        Wall::fixed(
            WallShape::Plane {
                point: V3::new(lx, 0.0, 0.0),
                normal: -V3::x(),
            },
            1,
        ),
    ]
}

/// The benchmark's powder before it settles: `n` particles of 45–75 µm on a lattice filling
/// the box, falling at 0.3 m/s.
pub fn poured_lattice(n: usize, seed: u64) -> Result<Vec<ParticleInit>> {
    let d = domain(n);
    let dist = DiameterDistribution::UniformNumber {
        min: 45e-6,
        max: 75e-6,
    };
    let block = dem::generate_block(
        n,
        &dist,
        V3::zeros(),
        V3::new(d.max.x, WIDTH, d.max.z),
        Placement::Lattice,
        seed,
    )?;
    Ok(block
        .into_iter()
        .map(|(p, r)| ParticleInit {
            material: 0,
            radius: r,
            position: p,
            velocity: V3::new(0.0, 0.0, -0.3),
            angular_velocity: V3::zeros(),
        })
        .collect())
}

/// Fills the box on a lattice and settles the bed; returns the settled particles.
pub fn settle_bed(n: usize, seed: u64) -> Result<Vec<ParticleInit>> {
    let particles = poured_lattice(n, seed)?;
    let mut spec = base_spec(n, particles, box_walls(n));
    spec.allow_initial_overlap = false;
    let mut sim = Simulation::new(spec)?;
    // Pour, then wait until the bed is nearly at rest (kinetic energy per particle below
    // 1e-15 J, i.e. speeds of ~1 mm/s) or 60 ms have passed.
    sim.run_until(0.02)?;
    while sim.energies().kinetic_translational > 1e-15 * n as f64 && sim.time() < 0.06 {
        let t = sim.time();
        sim.run_until(t + 0.005)?;
    }
    Ok((0..n)
        .map(|i| ParticleInit {
            material: 0,
            radius: sim.radii()[i],
            position: sim.positions()[i],
            velocity: sim.velocities()[i],
            angular_velocity: sim.angular_velocities()[i],
        })
        .collect())
}

/// The measured scene: the settled bed, the box walls and a blade just left of the bed.
pub fn pushed_bed_spec(n: usize, bed: Vec<ParticleInit>) -> SimulationSpec {
    let mut walls = box_walls(n);
    let front = blade_front(&bed);
    let mut blade = Wall::fixed(
        WallShape::Blade {
            front,
            base: 0.0,
            gap: BLADE_GAP,
            thickness: BLADE_THICKNESS,
            height: 2.0e-3,
            edge_radius: 0.0,
        },
        1,
    );
    blade.velocity = V3::new(BLADE_SPEED, 0.0, 0.0);
    walls.push(blade);
    base_spec(n, bed, walls)
}

/// The blade's front face at t = 0: 10 µm left of the leftmost particle [m].
fn blade_front(bed: &[ParticleInit]) -> f64 {
    bed.iter()
        .map(|p| p.position.x - p.radius)
        .fold(f64::INFINITY, f64::min)
        - 1.0e-5
}

/// Which engine settles the benchmark's bed. Either way both engines then start from the same
/// file, read through the scenario files' snapshot reader (`output::read_particles`),
/// with every overlapping pair starting as a contact (`initial_overlap: keep`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum SettledBy {
    /// rakedem's `settle_bed`, cached as a `final.csv`-style snapshot.
    #[default]
    Rakedem,
    /// LAMMPS (tests/lammps/bench_settle_bed.in) from the same poured lattice, cached as the
    /// last frame of a LAMMPS text dump.
    Lammps,
}

/// The cached bed of N particles (the file both engines start from).
pub fn bed_path(dir: &Path, n: usize, by: SettledBy) -> PathBuf {
    match by {
        SettledBy::Rakedem => dir.join(format!("bed-{n}.csv")),
        SettledBy::Lammps => dir.join(format!("bed-{n}-lammps.lammpstrj")),
    }
}

/// The same bed as a LAMMPS data file.
fn data_path(bed: &Path) -> PathBuf {
    bed.with_extension("data")
}

/// The LAMMPS deck that settles the benchmark's bed ([`SettledBy::Lammps`]).
pub const LAMMPS_SETTLE_DECK: &str = include_str!("../tests/lammps/bench_settle_bed.in");

/// `lmp` with `ranks` MPI ranks (`mpirun` above one).
fn lmp_command(ranks: usize) -> Command {
    if ranks > 1 {
        let mut c = Command::new("mpirun");
        c.args(["--allow-run-as-root", "-np", &ranks.to_string(), "lmp"]);
        c
    } else {
        Command::new("lmp")
    }
}

/// The error of a failed `lmp`: its standard error and its last 20 lines of output.
fn lmp_failed(out: &std::process::Output) -> BenchError {
    let stdout = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    BenchError::LmpFailed {
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        stdout_tail: lines[lines.len().saturating_sub(20)..].join("\n"),
    }
}

/// `e_in` of LAMMPS' `damping tsuji` that gives rakedem's restitution 0.5 (docs/lammps.md Q1).
fn lammps_tsuji_e() -> f64 {
    let alpha = crate::dem::restitution::alpha_for_restitution(0.5);
    crate::dem::restitution::tsuji_input_for_alpha(alpha)
}

/// Settles the poured lattice of N particles in LAMMPS with `ranks` ranks, at rakedem's time
/// step and skin for the same scene, and writes the last frame to `out` (a LAMMPS text dump).
/// The pour and the stopping rule are [`settle_bed`]'s: 20 ms, then 5 ms at a time while the
/// translational kinetic energy is above 1e-15 J per particle, at most 8 times (to 60 ms).
/// LAMMPS' result depends on its rank count (the order of its sums), so `run` uses one.
pub fn settle_bed_lammps(n: usize, seed: u64, out: &Path, ranks: usize) -> Result<()> {
    let dir = out.parent().unwrap_or(Path::new("."));
    let poured = poured_lattice(n, seed)?;
    let pour = dir.join(format!("pour-{n}.data"));
    write_lammps_data(n, &poured, &pour)?;
    let probe = Simulation::new(base_spec(n, poured, box_walls(n)))?;
    let (dt, skin) = (probe.dt(), probe.skin());
    drop(probe);
    let deck = dir.join("bench_settle_bed.in");
    std::fs::write(&deck, LAMMPS_SETTLE_DECK)?;
    let steps = |t: f64| ((t / dt).round() as u64).to_string();
    let tmp = out.with_extension("lammpstrj.partial");
    let mut cmd = lmp_command(ranks);
    cmd.arg("-in").arg(&deck).args(["-log", "none"]);
    let vars: Vec<(&str, String)> = vec![
        ("datafile", pour.display().to_string()),
        ("dumpfile", tmp.display().to_string()),
        ("dt", format!("{dt:e}")),
        ("e", format!("{:e}", lammps_tsuji_e())),
        ("skin", format!("{skin:e}")),
        ("n_pour", steps(0.02)),
        ("check_n", steps(0.005)),
        ("n_checks", "8".to_string()),
        ("ke_max", format!("{:e}", 1e-15 * n as f64)),
    ];
    for (k, v) in &vars {
        cmd.arg("-var").arg(k).arg(v);
    }
    let res = cmd.output().map_err(BenchError::Lmp)?;
    if !res.status.success() {
        return Err(lmp_failed(&res));
    }
    // The dump appears under its own name only when it is whole.
    std::fs::rename(&tmp, out)?;
    Ok(())
}

/// Writes the bed as a snapshot CSV.
fn write_bed(bed: &[ParticleInit], path: &Path) -> Result<()> {
    Ok(output::write_atomic(path, |w| {
        use std::io::Write;
        writeln!(w, "{}", output::SNAPSHOT_HEADER)?;
        for (i, p) in bed.iter().enumerate() {
            let (x, v, o) = (p.position, p.velocity, p.angular_velocity);
            writeln!(
                w,
                "0e0,{i},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
                x.x, x.y, x.z, v.x, v.y, v.z, o.x, o.y, o.z, p.radius
            )?;
        }
        Ok(())
    })?)
}

/// Reads a bed through the scenario files' snapshot reader: a `final.csv`-style CSV or the last
/// frame of a LAMMPS text dump.
pub fn read_bed(path: &Path) -> Result<Vec<ParticleInit>> {
    Ok(output::read_particles(path)?
        .into_iter()
        .map(|r| ParticleInit {
            material: 0,
            radius: r.radius,
            position: dem::v3(r.position),
            velocity: dem::v3(r.velocity),
            angular_velocity: dem::v3(r.angular_velocity),
        })
        .collect())
}

/// Writes the bed as a LAMMPS data file (atom_style sphere) with velocities.
pub fn write_lammps_data(n: usize, bed: &[ParticleInit], path: &Path) -> Result<()> {
    let d = domain(n);
    let m = &materials()[0];
    Ok(output::write_atomic(path, |w| {
        use std::io::Write;
        writeln!(
            w,
            "rakedem benchmark bed, {} particles\n\n{} atoms\n1 atom types\n",
            bed.len(),
            bed.len()
        )?;
        writeln!(
            w,
            "{:e} {:e} xlo xhi\n{:e} {:e} ylo yhi\n{:e} {:e} zlo zhi\n",
            d.min.x, d.max.x, d.min.y, d.max.y, d.min.z, d.max.z
        )?;
        writeln!(w, "Atoms # sphere\n")?;
        for (i, p) in bed.iter().enumerate() {
            writeln!(
                w,
                "{} 1 {:e} {:e} {:e} {:e} {:e}",
                i + 1,
                2.0 * p.radius,
                m.density,
                p.position.x,
                p.position.y,
                p.position.z
            )?;
        }
        writeln!(w, "\nVelocities\n")?;
        for (i, p) in bed.iter().enumerate() {
            let (v, o) = (p.velocity, p.angular_velocity);
            writeln!(
                w,
                "{} {:e} {:e} {:e} {:e} {:e} {:e}",
                i + 1,
                v.x,
                v.y,
                v.z,
                o.x,
                o.y,
                o.z
            )?;
        }
        Ok(())
    })?)
}

/// One measurement, as the child process reports it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Measurement {
    pub engine: String,
    pub particles: usize,
    pub threads: usize,
    pub steps: u64,
    pub time_step: f64,
    /// Verlet skin [m].
    pub skin: f64,
    pub seconds: f64,
    pub particle_steps_per_second: f64,
    /// Peak resident memory of the process [bytes] (rakedem only).
    pub peak_rss_bytes: Option<u64>,
    /// Heap bytes held by the engine's arrays at the end, per particle.
    pub engine_bytes_per_particle: Option<f64>,
    /// Established pair contacts per particle at the start of the measurement.
    pub contacts_per_particle: f64,
    /// Listed neighbour pairs per particle at the end (rakedem only).
    pub neighbor_pairs_per_particle: Option<f64>,
    /// Neighbour-list builds during the measurement (rakedem only).
    pub rebuilds: Option<u64>,
    /// Which round of `--repeat` it belongs to (0 for the first; set by `run`).
    #[serde(default)]
    pub round: usize,
    /// The bed's file name (which engine settled it; set by `run`).
    #[serde(default)]
    pub bed: String,
}

/// Peak resident set size of this process (VmHWM) [bytes], where /proc provides it.
pub fn peak_rss() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Runs `steps` steps of the pushed bed in this process (called in the child).
/// `skin` overrides the engine's default Verlet skin [m] (for tuning).
pub fn measure_rakedem(
    n: usize,
    bed_file: &Path,
    steps: u64,
    skin: Option<f64>,
) -> Result<Measurement> {
    let bed = read_bed(bed_file)?;
    if bed.len() != n {
        return Err(BenchError::BedSize {
            path: bed_file.to_path_buf(),
            found: bed.len(),
            expected: n,
        });
    }
    let mut spec = pushed_bed_spec(n, bed);
    spec.skin = skin.or(spec.skin);
    let mut sim = Simulation::new(spec)?;
    // A short warm-up establishes the contact history the snapshot does not carry.
    sim.run_while(|s| s.steps() < 50)?;
    let contacts = sim.contact_counts().0 as f64 / n as f64;
    let t0 = Instant::now();
    let s0 = sim.steps();
    let r0 = sim.rebuilds();
    sim.run_while(|s| s.steps() < s0 + steps)?;
    let secs = t0.elapsed().as_secs_f64();
    Ok(Measurement {
        engine: "rakedem".into(),
        particles: n,
        threads: rayon::current_num_threads(),
        steps,
        time_step: sim.dt(),
        skin: sim.skin(),
        seconds: secs,
        particle_steps_per_second: n as f64 * steps as f64 / secs,
        peak_rss_bytes: peak_rss(),
        engine_bytes_per_particle: Some(sim.memory_bytes() as f64 / n as f64),
        contacts_per_particle: contacts,
        neighbor_pairs_per_particle: Some(sim.neighbor_pairs() as f64 / n as f64),
        rebuilds: Some(sim.rebuilds() - r0),
        round: 0,
        bed: String::new(),
    })
}

/// Runs the same bed in LAMMPS with `ranks` MPI ranks; parses `Loop time of T ... N steps`.
pub fn measure_lammps(
    n: usize,
    bed: &Path,
    deck: &Path,
    steps: u64,
    dt: f64,
    skin: f64,
    ranks: usize,
) -> Result<Measurement> {
    let e_in = lammps_tsuji_e();
    let mut cmd = lmp_command(ranks);
    cmd.arg("-in").arg(deck).args(["-log", "none"]);
    let vars: Vec<(String, String)> = vec![
        ("datafile".into(), data_path(bed).display().to_string()),
        ("nsteps".into(), steps.to_string()),
        ("dt".into(), format!("{dt:e}")),
        ("tsuji_fix".into(), "0".into()),
        ("e".into(), format!("{e_in:e}")),
        ("vblade".into(), format!("{BLADE_SPEED:e}")),
        ("blade_t".into(), format!("{BLADE_THICKNESS:e}")),
        ("blade_gap".into(), format!("{BLADE_GAP:e}")),
        ("thermo_n".into(), steps.to_string()),
        (
            "blade_front".into(),
            format!("{:e}", blade_front(&read_bed(bed)?)),
        ),
        ("skin".into(), format!("{skin:e}")),
    ];
    for (k, v) in &vars {
        cmd.arg("-var").arg(k).arg(v);
    }
    let out = cmd.output().map_err(BenchError::Lmp)?;
    if !out.status.success() {
        return Err(lmp_failed(&out));
    }
    let result = String::from_utf8_lossy(&out.stdout);
    let field = |key: &str, skip: usize| -> Result<f64> {
        result
            .lines()
            .rfind(|l| l.starts_with(key))
            .and_then(|l| l[key.len()..].split_whitespace().nth(skip))
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| BenchError::NoLine { key: key.into() })
    };
    let secs = field("Loop time of", 0)?;
    Ok(Measurement {
        engine: "lammps".into(),
        particles: n,
        threads: ranks,
        steps,
        time_step: dt,
        skin,
        seconds: secs,
        particle_steps_per_second: n as f64 * steps as f64 / secs,
        peak_rss_bytes: None,
        engine_bytes_per_particle: None,
        contacts_per_particle: field("RESULT contacts_start", 0)? / n as f64,
        neighbor_pairs_per_particle: None,
        rebuilds: None,
        round: 0,
        bed: String::new(),
    })
}

/// Options of `replicate bench`.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub sizes: Vec<usize>,
    pub threads: Vec<usize>,
    pub steps: u64,
    pub dir: PathBuf,
    pub lammps: bool,
    pub seed: u64,
    /// Rounds of every measurement, interleaved (rakedem and LAMMPS alternate within a round),
    /// so that a drift of the machine's speed falls on both engines alike.
    pub repeat: usize,
    /// Which engine settles the beds.
    pub settled_by: SettledBy,
}

/// Prepares the beds, measures every (N, threads) in a child process, optionally LAMMPS too, and
/// returns all measurements (also written to `DIR/results.json`).
pub fn run(opts: &BenchOptions) -> Result<Vec<Measurement>> {
    std::fs::create_dir_all(&opts.dir)?;
    let exe = std::env::current_exe()?;
    for &n in &opts.sizes {
        let bed = bed_path(&opts.dir, n, opts.settled_by);
        if !bed.exists() {
            eprintln!(
                "settling a bed of {n} particles with {:?} (cached in {})",
                opts.settled_by,
                bed.display()
            );
            match opts.settled_by {
                SettledBy::Rakedem => write_bed(&settle_bed(n, opts.seed)?, &bed)?,
                // One rank, so that the bed does not depend on `--threads`.
                SettledBy::Lammps => settle_bed_lammps(n, opts.seed, &bed, 1)?,
            }
            // LAMMPS reads the bed as a data file: written from what rakedem reads, so that
            // both start from the same numbers, and anew with every new bed.
            write_lammps_data(n, &read_bed(&bed)?, &data_path(&bed))?;
        } else if !data_path(&bed).exists() {
            write_lammps_data(n, &read_bed(&bed)?, &data_path(&bed))?;
        }
    }
    let mut all = Vec::new();
    for round in 0..opts.repeat.max(1) {
        for &n in &opts.sizes {
            let bed = bed_path(&opts.dir, n, opts.settled_by);
            let name = bed
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default();
            let (mut dt, mut skin) = (0.0, 0.0);
            for &t in &opts.threads {
                let out = Command::new(&exe)
                    .args([
                        "bench-one",
                        "--particles",
                        &n.to_string(),
                        "--steps",
                        &opts.steps.to_string(),
                        "--bed",
                    ])
                    .arg(&bed)
                    .env("RAYON_NUM_THREADS", t.to_string())
                    .output()?;
                if !out.status.success() {
                    return Err(BenchError::BenchOneFailed {
                        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
                    });
                }
                let m: Measurement = serde_json::from_slice(&out.stdout)?;
                eprintln!(
                    "round {round}: rakedem N={n} threads={t}: {:.3e} particle-steps/s",
                    m.particle_steps_per_second
                );
                dt = m.time_step;
                skin = m.skin;
                all.push(Measurement {
                    round,
                    bed: name.clone(),
                    ..m
                });
            }
            if opts.lammps {
                let deck = opts.dir.join("bench_bed.in");
                std::fs::write(&deck, LAMMPS_DECK)?;
                for &t in &opts.threads {
                    let m = measure_lammps(n, &bed, &deck, opts.steps, dt, skin, t)?;
                    eprintln!(
                        "round {round}: LAMMPS  N={n} ranks={t}: {:.3e} particle-steps/s",
                        m.particle_steps_per_second
                    );
                    all.push(Measurement {
                        round,
                        bed: name.clone(),
                        ..m
                    });
                }
            }
        }
    }
    output::write_json(&opts.dir.join("results.json"), &all)?;
    Ok(all)
}

/// rakedem against LAMMPS at one (N, threads/ranks) over the rounds of `--repeat`.
#[derive(Debug, Clone, PartialEq)]
pub struct Ratio {
    pub particles: usize,
    pub threads: usize,
    pub rounds: usize,
    /// Median, least and largest particle-steps/s of each engine.
    pub rakedem: [f64; 3],
    pub lammps: [f64; 3],
    /// rakedem's median over LAMMPS' median.
    pub of_medians: f64,
    /// The least and largest ratio within one round (the two engines measured back to back).
    pub per_round: [f64; 2],
}

/// The median of `v` (the mean of the middle two for an even count), least and largest.
fn spread(mut v: Vec<f64>) -> [f64; 3] {
    v.sort_by(f64::total_cmp);
    let k = v.len();
    let median = if k % 2 == 1 {
        v[k / 2]
    } else {
        0.5 * (v[k / 2 - 1] + v[k / 2])
    };
    [median, v[0], v[k - 1]]
}

/// The ratios of every (N, threads) that both engines ran, in the order first measured.
pub fn ratios(ms: &[Measurement]) -> Vec<Ratio> {
    let mut keys: Vec<(usize, usize)> = Vec::new();
    for m in ms {
        if !keys.contains(&(m.particles, m.threads)) {
            keys.push((m.particles, m.threads));
        }
    }
    keys.into_iter()
        .filter_map(|(n, t)| {
            let of = |engine: &str| -> Vec<&Measurement> {
                ms.iter()
                    .filter(|m| m.engine == engine && m.particles == n && m.threads == t)
                    .collect()
            };
            let (r, l) = (of("rakedem"), of("lammps"));
            if r.is_empty() || l.is_empty() {
                return None;
            }
            let rate = |v: &[&Measurement]| v.iter().map(|m| m.particle_steps_per_second).collect();
            let (rs, ls) = (spread(rate(&r)), spread(rate(&l)));
            let paired: Vec<f64> = r
                .iter()
                .filter_map(|a| {
                    let b = l.iter().find(|b| b.round == a.round)?;
                    Some(a.particle_steps_per_second / b.particle_steps_per_second)
                })
                .collect();
            let p = spread(paired);
            Some(Ratio {
                particles: n,
                threads: t,
                rounds: r.len().min(l.len()),
                rakedem: rs,
                lammps: ls,
                of_medians: rs[0] / ls[0],
                per_round: [p[1], p[2]],
            })
        })
        .collect()
}

/// A markdown table of the ratios.
pub fn ratio_table(rs: &[Ratio]) -> String {
    let mut s = String::from(
        "| N | threads/ranks | rounds | rakedem median [least, largest] | LAMMPS median [least, largest] | ratio of medians | ratio within a round |\n|---|---|---|---|---|---|---|\n",
    );
    let e = |v: &[f64; 3]| format!("{:.3e} [{:.3e}, {:.3e}]", v[0], v[1], v[2]);
    for r in rs {
        s += &format!(
            "| {} | {} | {} | {} | {} | {:.2}× | {:.2}–{:.2}× |\n",
            r.particles,
            r.threads,
            r.rounds,
            e(&r.rakedem),
            e(&r.lammps),
            r.of_medians,
            r.per_round[0],
            r.per_round[1]
        );
    }
    s
}

/// A markdown table of the measurements.
pub fn table(ms: &[Measurement]) -> String {
    let mut s = String::from(
        "| engine | bed | N | threads/ranks | steps | dt [s] | contacts/particle | particle-steps/s | peak RSS/particle [B] | engine heap/particle [B] |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for m in ms {
        s += &format!(
            "| {} | {} | {} | {} | {} | {:.3e} | {:.2} | {:.3e} | {} | {} |\n",
            m.engine,
            m.bed,
            m.particles,
            m.threads,
            m.steps,
            m.time_step,
            m.contacts_per_particle,
            m.particle_steps_per_second,
            m.peak_rss_bytes
                .map(|b| format!("{:.0}", b as f64 / m.particles as f64))
                .unwrap_or("–".into()),
            m.engine_bytes_per_particle
                .map(|b| format!("{b:.0}"))
                .unwrap_or("–".into()),
        );
    }
    s
}

/// The LAMMPS deck of the benchmark (the same scene as [`pushed_bed_spec`]); see docs/lammps.md.
pub const LAMMPS_DECK: &str = include_str!("../tests/lammps/bench_pushed_bed.in");

#[cfg(test)]
mod tests {
    use super::*;

    fn m(engine: &str, n: usize, t: usize, round: usize, rate: f64) -> Measurement {
        Measurement {
            engine: engine.into(),
            particles: n,
            threads: t,
            steps: 1,
            time_step: 1e-7,
            skin: 1e-6,
            seconds: 1.0,
            particle_steps_per_second: rate,
            peak_rss_bytes: None,
            engine_bytes_per_particle: None,
            contacts_per_particle: 2.0,
            neighbor_pairs_per_particle: None,
            rebuilds: None,
            round,
            bed: String::new(),
        }
    }

    #[test]
    fn ratios_pair_the_engines_round_by_round() {
        let ms = vec![
            m("rakedem", 10, 1, 0, 4.0),
            m("lammps", 10, 1, 0, 2.0),
            m("rakedem", 10, 1, 1, 3.0),
            m("lammps", 10, 1, 1, 1.0),
            m("rakedem", 10, 1, 2, 5.0),
            m("lammps", 10, 1, 2, 4.0),
            // A thread count LAMMPS did not run has no ratio.
            m("rakedem", 10, 2, 0, 6.0),
        ];
        let r = ratios(&ms);
        assert_eq!(r.len(), 1);
        let r = &r[0];
        assert_eq!((r.particles, r.threads, r.rounds), (10, 1, 3));
        assert_eq!(r.rakedem, [4.0, 3.0, 5.0]);
        assert_eq!(r.lammps, [2.0, 1.0, 4.0]);
        assert_eq!(r.of_medians, 2.0);
        // Rounds: 4/2, 3/1, 5/4.
        assert_eq!(r.per_round, [1.25, 3.0]);
        // An even count's median is the mean of the middle two.
        assert_eq!(spread(vec![4.0, 1.0, 2.0, 3.0]), [2.5, 1.0, 4.0]);
        let t = ratio_table(&ratios(&ms));
        assert!(t.contains("| 10 | 1 | 3 | 4.000e0 [3.000e0, 5.000e0] | 2.000e0 [1.000e0, 4.000e0] | 2.00× | 1.25–3.00× |"), "{t}");
    }
}
