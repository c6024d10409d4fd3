//! `replicate export-lammps`: a scenario as a LAMMPS input deck and data file, so that a single
//! simulation too large for one machine runs on LAMMPS with MPI across nodes.
//!
//! The deck targets LAMMPS 29Sep2021 (Debian's `lammps`, the build documented in
//! `docs/lammps.md`) with `pair_style granular`, and reproduces rakedem's contact law term by
//! term for particle pairs (`jkr` + `damping tsuji` + `tangential mindlin`; the pair
//! cross-check in tests/lammps_crosscheck.rs agrees to 7e-14). The engine's initial state
//! (particle sizes, positions, velocities after the seeded generation) goes into the data file;
//! materials, walls, blade motion, gravity and time step into the deck.
//!
//! Workarounds for 29Sep2021, each stated in the deck where it is applied:
//! - Q1: `damping tsuji` evaluates Tsuji's polynomial; the deck passes the restitution for which
//!   the polynomial returns rakedem's exact α(e).
//! - Q5: pair coefficients are given for every type pair (`pair_coeff I J`), with E and an
//!   explicit Mindlin `kt` that give rakedem's mixed E* and 8G* (LAMMPS mixing is broken).
//! - Q2, Q3: wall fixes get `E_in = 2(1−ν)E*` and an explicit `kt = 8G*`.
//! - Q4: JKR walls give NaN, so particle–wall cohesion uses `dmt` with γ' = (3/4)γ, which has
//!   the same pull-off force 3πγR as JKR (DMT: 4πγ'R); the force–overlap curve differs (DMT
//!   adds a constant −4πγ'R to Hertz where JKR is hysteretic), and the wall contact ends at zero
//!   overlap. This is the one physical difference of an exported run.
//! - Q6: the wall fixes are defined once, before the single `run`.
//! - Q10: LAMMPS' `fix wall/gran` disagreed with its own pair style for an oblique spinning
//!   impact (cause not found); rakedem's walls agree with the pair style.
//!
//! Refused, with a message naming the feature: surfaces of revolution (funnel, lifted
//! cylinder, dish — no LAMMPS region is a thin two-sided shell), a blade with a rounded edge
//! (regions made of a block and a cylinder cannot move: `region union` is static in
//! 29Sep2021, and two separate wall fixes would count a contact twice where they meet), walls
//! active only in a time window, removal below a floor, rigid clumps, rolling resistance
//! (rakedem's rolling stiffness follows k_t = 8G*a; `rolling sds` in 29Sep2021 has a constant
//! k_roll) unless `--lammps-rolling` asks for LAMMPS' own constant-coefficient model
//! ([`rolling_in_lammps_terms`]), and more than one particle material touching a wall fix (one
//! coefficient set per fix).

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use crate::atomic::AtomicError;
use crate::dem::{
    self, ContactModel, DampingModel, EngineError, PairParams, Simulation, SimulationSpec,
    TangentialModel, V3, WallShape,
};
use crate::scenario::{self, AnyScenario, FileError, SpecError};

/// Why a scenario cannot be exported. `name` is the scenario as the messages name it (its
/// path); a refusal says what LAMMPS 29Sep2021 lacks and what to change. A variant that wraps
/// another error says its text in its own message and does not also give it as its `source`.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The scenario file cannot be read, or does not parse or validate.
    #[error(transparent)]
    File(#[from] FileError),
    /// A `kind: rake` file whose specification cannot be simulated.
    #[error("{name}: {error}")]
    Spec { name: String, error: SpecError },
    /// A `kind: drop` file: its walls are shells of revolution.
    #[error(
        "{name}: `kind: drop` cannot be exported: its funnel, lifted cylinder and dish are \
         thin shells of revolution (both faces and rims are contact surfaces), which no \
         LAMMPS 29Sep2021 region reproduces, and the dish removes particles below its rim; \
         run angle-of-repose drops with rakedem (they fit one machine) or the pipeline's \
         Slurm executor"
    )]
    Drop { name: String },
    /// Removal below a floor.
    #[error(
        "{name}: `remove_below` (particles removed below a floor) has no equivalent in the \
         exported deck; remove it from the scenario"
    )]
    RemoveBelow { name: String },
    /// Rigid clumps (`clumps` of them).
    #[error(
        "{name}: {clumps} rigid clumps; the exported deck would run their spheres loose (a LAMMPS \
         `fix rigid` of overlapping granular spheres is not a rakedem clump: members interact \
         there), so clumped scenarios are not exported"
    )]
    Clumps { name: String, clumps: usize },
    /// Wall `wall` is active only from `from` to `until` [s].
    #[error(
        "{name}: wall {wall} acts only from {from} s to {until} s; LAMMPS wall fixes cannot be \
         switched within one run without re-applying the restitution conversion \
         (docs/lammps.md Q6); export a scenario whose walls are always active"
    )]
    WallWindow {
        name: String,
        wall: usize,
        from: f64,
        until: f64,
    },
    /// Wall `wall` is a surface of revolution.
    #[error(
        "{name}: wall {wall} is a surface of revolution (funnel, cylinder or dish): a thin \
         shell with two faces and rims, which no LAMMPS 29Sep2021 region reproduces"
    )]
    Revolved { name: String, wall: usize },
    /// Wall `wall` is a blade with a rounded edge of `edge_radius` [m] (without `--sharp-blade`).
    #[error(
        "{name}: wall {wall} is a blade with a rounded edge (radius {edge_radius:e} m); in \
         LAMMPS 29Sep2021 a block-plus-cylinder region cannot move (`region union` is \
         static) and two separate wall fixes would count contacts twice where they meet. \
         Set `blade_edge_radius: 0` (a sharp blade) in the scenario, or pass \
         --sharp-blade to export this one with a sharp edge (a different blade shape)"
    )]
    RoundedBlade {
        name: String,
        wall: usize,
        edge_radius: f64,
    },
    /// Particles of `materials` materials touch wall `wall`.
    #[error(
        "{name}: particles of {materials} materials touch wall {wall}; a LAMMPS wall fix has one \
         coefficient set, so only single-material powders are exported"
    )]
    Materials {
        name: String,
        materials: usize,
        wall: usize,
    },
    /// Rolling resistance `mu_r` between materials `i` and `j`.
    #[error(
        "{name}: rolling resistance is on for materials {i}–{j} (μ_r = {mu_r}); rakedem's \
         rolling stiffness follows k_t = 8G*a while LAMMPS 29Sep2021 `rolling sds` has \
         a constant k_roll, so the exported run would not be the same model; pass \
         --lammps-rolling to export it in LAMMPS' own terms (a different rolling model)"
    )]
    Rolling {
        name: String,
        i: usize,
        j: usize,
        mu_r: f64,
    },
    /// The engine refuses the specification.
    #[error("{name}: {error}")]
    Engine { name: String, error: EngineError },
    /// The output directory cannot be created.
    #[error("creating {}: {error}", .path.display())]
    Create {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error(transparent)]
    Format(#[from] std::fmt::Error),
    #[error(transparent)]
    Atomic(#[from] AtomicError),
}

type Result<T, E = ExportError> = std::result::Result<T, E>;

/// What was written.
#[derive(Debug, Clone)]
pub struct Export {
    pub deck: PathBuf,
    pub data: PathBuf,
    /// Steps and time step of the run [s].
    pub steps: u64,
    pub time_step: f64,
    pub particles: usize,
}

/// How a feature the deck cannot reproduce term by term is handled.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ExportOptions {
    /// Export a blade with a rounded edge as a sharp one (`--sharp-blade`).
    pub sharp_blade: bool,
    /// Export rolling resistance as LAMMPS' own `rolling sds` with constant coefficients
    /// ([`rolling_in_lammps_terms`]) instead of refusing it (`--lammps-rolling`). The exported
    /// run is then a different rolling model from rakedem's: what a recording made by another
    /// code is (issue #15, item 7).
    pub lammps_rolling: bool,
}

/// Exports a scenario file (`kind: rake` or an explicit simulation file).
pub fn export_file(scenario_path: &Path, out: &Path, opts: ExportOptions) -> Result<Export> {
    let (text, parsed) = scenario::read_any(scenario_path)?;
    let name = scenario_path.display().to_string();
    let (spec, duration) = match parsed {
        AnyScenario::Rake(r) => (
            r.simulation_spec().map_err(|error| ExportError::Spec {
                name: name.clone(),
                error,
            })?,
            r.duration(),
        ),
        AnyScenario::Explicit(f) => {
            let s = f
                .to_spec_for(scenario_path)
                .map_err(FileError::in_file(scenario_path, &text))?;
            (s.spec, s.duration)
        }
        AnyScenario::Drop(_) => return Err(ExportError::Drop { name }),
    };
    export_spec(&spec, duration, out, &name, opts)
}

fn alpha_of(model: &ContactModel) -> impl Fn(f64) -> f64 {
    let m = model.damping;
    move |e| match m {
        DampingModel::Restitution => dem::restitution::alpha_for_restitution(e),
        DampingModel::TsujiPolynomial => dem::restitution::alpha_tsuji_polynomial(e),
    }
}

fn pair_params(spec: &SimulationSpec, i: usize, j: usize) -> PairParams {
    let over = spec
        .overrides
        .iter()
        .find(|((a, b), _)| (*a == i && *b == j) || (*a == j && *b == i))
        .map(|(_, o)| o);
    PairParams::mix(
        &spec.materials[i],
        &spec.materials[j],
        over,
        alpha_of(&spec.contact),
    )
}

/// LAMMPS' own rolling model for a contact of effective radius `r_eff` and mass `m_eff`:
/// `rolling sds k_roll gamma_roll mu_roll` with constant coefficients, taken at the contact a
/// particle resting under its own weight makes. rakedem's SDS rolling spring follows the
/// contact (`k_r = s_r·8G*a`, `η_r = d_r·x_t·α·sqrt(m*·(4/3)E*a)`); LAMMPS 29Sep2021 has no
/// such scaling, so the deck fixes a at `a_ref`, the JKR contact radius under the load
/// `F = m* g` (a reference load of the order of a bed contact's: a particle's weight on a wall,
/// where m* = m, and half of it between two equal particles; JKR:
/// `a³ = 3R*/(4E*)·(F + 6πγR* + sqrt(12πγR*F + (6πγR*)²))`, Hertz for γ = 0). In a cohesive
/// bed the cohesion (pull-off 3πγR*, 3× the weight of a 60 µm particle at γ = 0.1 mJ/m²)
/// dominates a_ref. Contacts loaded above F have a stiffer rolling spring in rakedem than in
/// the deck, contacts loaded below it a softer one. Returns (k_roll [N/m], gamma_roll [N·s/m],
/// a_ref [m]).
pub fn rolling_in_lammps_terms(
    model: &ContactModel,
    p: &PairParams,
    r_eff: f64,
    m_eff: f64,
    gravity: f64,
) -> (f64, f64, f64) {
    let (s_r, d_r) = match model.rolling {
        dem::RollingModel::Sds {
            stiffness_ratio,
            damping_ratio,
        } => (stiffness_ratio, damping_ratio),
        dem::RollingModel::None => (0.0, 0.0),
    };
    let x_t = match model.tangential {
        TangentialModel::Mindlin { damping_ratio } => damping_ratio,
        TangentialModel::None => 0.0,
    };
    let pi = std::f64::consts::PI;
    let load = m_eff * gravity;
    let c = 6.0 * pi * p.gamma * r_eff;
    let a_ref =
        (3.0 * r_eff / (4.0 * p.e_eff) * (load + c + (2.0 * c * load + c * c).sqrt())).cbrt();
    let k_roll = s_r * p.kt8 * a_ref;
    let kn = 4.0 / 3.0 * p.e_eff * a_ref;
    let gamma_roll = d_r * x_t * p.alpha * (m_eff * kn).sqrt();
    (k_roll, gamma_roll, a_ref)
}

/// The mean radius and mass of the particles of material `m` (the all-particle means when
/// none is of that material).
fn mean_particle(spec: &SimulationSpec, m: usize) -> (f64, f64) {
    let of: Vec<&dem::ParticleInit> = spec.particles.iter().filter(|p| p.material == m).collect();
    let all: Vec<&dem::ParticleInit> = if of.is_empty() {
        spec.particles.iter().collect()
    } else {
        of
    };
    let n = all.len().max(1) as f64;
    let r = all.iter().map(|p| p.radius).sum::<f64>() / n;
    let rho = spec.materials[all.first().map_or(m, |p| p.material)].density;
    (r, rho * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3))
}

/// The ` rolling sds …` clause for a contact of materials `i` and `j` (j = `None`: a wall of
/// infinite radius and mass) and a note saying where its constants were taken; `None` when the
/// contact has no rolling friction.
fn rolling_clause(
    spec: &SimulationSpec,
    p: &PairParams,
    i: usize,
    j: Option<usize>,
) -> Option<(String, String)> {
    if p.mu_r <= 0.0 || !spec.contact.has_rolling() {
        return None;
    }
    let (ri, mi) = mean_particle(spec, i);
    let (r_eff, m_eff) = match j {
        Some(j) => {
            let (rj, mj) = mean_particle(spec, j);
            (ri * rj / (ri + rj), mi * mj / (mi + mj))
        }
        None => (ri, mi),
    };
    let (k, g, a) = rolling_in_lammps_terms(&spec.contact, p, r_eff, m_eff, spec.gravity.norm());
    Some((
        format!(" rolling sds {k:.17e} {g:.17e} {:.17e}", p.mu_r),
        format!("constant k_roll, gamma_roll at a_ref = {a:.4e} m (R* = {r_eff:.4e} m)"),
    ))
}

/// `tangential …` of a pair or wall: Mindlin with an explicit kt = 8G*, or none.
fn tangential(model: &TangentialModel, p: &PairParams) -> String {
    match model {
        TangentialModel::Mindlin { damping_ratio } => format!(
            "tangential mindlin {:.17e} {:.17e} {:.17e}",
            p.kt8, damping_ratio, p.mu_s
        ),
        TangentialModel::None => "tangential linear_nohistory 0.0 0.0".into(),
    }
}

/// Writes `DIR/in.rakedem` and `DIR/rakedem.data` for an engine specification.
pub fn export_spec(
    spec: &SimulationSpec,
    duration: f64,
    out: &Path,
    name: &str,
    opts: ExportOptions,
) -> Result<Export> {
    let sharp_blade = opts.sharp_blade;
    // Refusals first: nothing is written for a scenario LAMMPS cannot run.
    let name_s = || name.to_string();
    if spec.remove_below.is_some() {
        return Err(ExportError::RemoveBelow { name: name_s() });
    }
    if !spec.clumps.is_empty() {
        return Err(ExportError::Clumps {
            name: name_s(),
            clumps: spec.clumps.len(),
        });
    }
    let used: Vec<usize> = {
        let mut m: Vec<usize> = spec.particles.iter().map(|p| p.material).collect();
        m.sort();
        m.dedup();
        m
    };
    for (i, w) in spec.walls.iter().enumerate() {
        if w.active_from > 0.0 || w.active_until.is_finite() {
            return Err(ExportError::WallWindow {
                name: name_s(),
                wall: i,
                from: w.active_from,
                until: w.active_until,
            });
        }
        match w.shape {
            WallShape::Revolved { .. } => {
                return Err(ExportError::Revolved {
                    name: name_s(),
                    wall: i,
                });
            }
            WallShape::Blade { edge_radius, .. } if edge_radius > 0.0 && !sharp_blade => {
                return Err(ExportError::RoundedBlade {
                    name: name_s(),
                    wall: i,
                    edge_radius,
                });
            }
            _ => {}
        }
        if used.len() > 1 {
            return Err(ExportError::Materials {
                name: name_s(),
                materials: used.len(),
                wall: i,
            });
        }
    }
    let nmat = spec.materials.len();
    for i in 0..nmat {
        for j in i..nmat {
            let p = pair_params(spec, i, j);
            if p.mu_r > 0.0 && spec.contact.has_rolling() && !opts.lammps_rolling {
                return Err(ExportError::Rolling {
                    name: name_s(),
                    i,
                    j,
                    mu_r: p.mu_r,
                });
            }
        }
    }
    let sim = Simulation::new(spec.clone()).map_err(|error| ExportError::Engine {
        name: name_s(),
        error,
    })?;
    let dt = sim.dt();
    let steps = (duration / dt).round() as u64;
    std::fs::create_dir_all(out).map_err(|error| ExportError::Create {
        path: out.to_path_buf(),
        error,
    })?;

    // ---------------------------------------------------------------- data file
    let d = &spec.domain;
    let mut data = String::new();
    writeln!(
        data,
        "LAMMPS data file written by rakedem {} (replicate export-lammps {name})\n",
        env!("CARGO_PKG_VERSION")
    )?;
    writeln!(data, "{} atoms", spec.particles.len())?;
    writeln!(data, "{} atom types\n", nmat)?;
    for (k, ax) in ["x", "y", "z"].iter().enumerate() {
        writeln!(data, "{:.17e} {:.17e} {ax}lo {ax}hi", d.min[k], d.max[k])?;
    }
    writeln!(data, "\nAtoms # sphere: id type diameter density x y z\n")?;
    for (i, p) in spec.particles.iter().enumerate() {
        writeln!(
            data,
            "{} {} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e}",
            i + 1,
            p.material + 1,
            2.0 * p.radius,
            spec.materials[p.material].density,
            p.position.x,
            p.position.y,
            p.position.z
        )?;
    }
    writeln!(data, "\nVelocities # id vx vy vz wx wy wz\n")?;
    for (i, p) in spec.particles.iter().enumerate() {
        let (v, w) = (p.velocity, p.angular_velocity);
        writeln!(
            data,
            "{} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e}",
            i + 1,
            v.x,
            v.y,
            v.z,
            w.x,
            w.y,
            w.z
        )?;
    }
    let data_path = out.join("rakedem.data");
    crate::atomic::write(&data_path, |w| w.write_all(data.as_bytes()))?;

    // ---------------------------------------------------------------- deck
    let dmax = spec
        .particles
        .iter()
        .map(|p| 2.0 * p.radius)
        .fold(0.0, f64::max);
    let bnd = |k: usize| if d.periodic[k] { "p" } else { "f" };
    let mut deck = String::new();
    writeln!(
        deck,
        "# LAMMPS 29Sep2021 deck written by `replicate export-lammps {name}` (rakedem {}).\n\
         # The same scenario as rakedem runs it: particles, materials, contact law, walls, blade\n\
         # motion and time step; the workarounds for this LAMMPS version are explained where used\n\
         # (numbers Qn refer to docs/lammps.md in the rakedem repository).\n\
         # Run:  lmp -in in.rakedem -log log.lammps\n\
         #       mpirun -np N lmp -in in.rakedem -log log.lammps     (as root: --allow-run-as-root)\n\
         # Output: final.lammpstrj (last state), which `replicate measure` reads like final.csv;\n\
         #         -var dump_every S also writes every S steps to dump.lammpstrj.\n",
        env!("CARGO_PKG_VERSION")
    )?;
    writeln!(
        deck,
        "variable dump_every index 0\n\
         variable thermo_every index {}\n",
        (steps / 100).max(1)
    )?;
    writeln!(
        deck,
        "units           si\n\
         atom_style      sphere\n\
         boundary        {} {} {}\n\
         newton          on\n\
         comm_modify     vel yes                # pair granular needs ghost velocities\n\
         read_data       rakedem.data\n",
        bnd(0),
        bnd(1),
        bnd(2)
    )?;
    writeln!(
        deck,
        "# Pair coefficients for every type pair (Q5: LAMMPS' own mixing drops the model\n\
         # selectors). E_in = 2(1-nu^2) E* with the nu given, so that LAMMPS' E* is rakedem's mixed\n\
         # E*, and an explicit Mindlin kt = 8 G* (rakedem's mixing). The restitution given is\n\
         # the input for which Tsuji's polynomial returns rakedem's exact alpha(e) (Q1).\n\
         pair_style      granular"
    )?;
    for i in 0..nmat {
        for j in i..nmat {
            let p = pair_params(spec, i, j);
            let nu = 0.3;
            let e_in = 2.0 * (1.0 - nu * nu) * p.e_eff;
            writeln!(
                deck,
                "# types {}-{}: E* = {:.6e} Pa, G* = {:.6e} Pa, e = {}, alpha = {:.6e}, mu_s = {}, gamma = {:e} J/m^2\n\
                 pair_coeff      {} {} jkr {:.17e} {:.17e} {nu} {:.17e} damping tsuji {}{}",
                i + 1,
                j + 1,
                p.e_eff,
                p.g_eff,
                p.restitution,
                p.alpha,
                p.mu_s,
                p.gamma,
                i + 1,
                j + 1,
                e_in,
                dem::restitution::tsuji_input_for_alpha(p.alpha),
                p.gamma,
                tangential(&spec.contact.tangential, &p),
                rolling_clause(spec, &p, i, Some(j))
                    .map(|(clause, note)| format!("{clause}   # {note}"))
                    .unwrap_or_default()
            )?;
        }
    }
    writeln!(
        deck,
        "\nneighbor        {:.6e} bin\n\
         neigh_modify    every 1 delay 0 check yes\n\
         timestep        {:.17e}           # rakedem's step (fraction of the Rayleigh time)\n\
         fix             integ all nve/sphere",
        0.3 * dmax,
        dt
    )?;
    let g = spec.gravity;
    if g.norm() > 0.0 {
        let u = g / g.norm();
        writeln!(
            deck,
            "fix             grav all gravity {:.17e} vector {:.17e} {:.17e} {:.17e}",
            g.norm(),
            u.x,
            u.y,
            u.z
        )?;
    }
    writeln!(
        deck,
        "\n# Walls. Each fix has one coefficient set (the powder-wall pair). Q2/Q3: the wall fix\n\
         # takes E_in = 2(1-nu) E* and an explicit kt = 8 G*. Q4: JKR walls give NaN in 29Sep2021,\n\
         # so wall cohesion is DMT with gamma' = 3/4 gamma: the same pull-off force 3 pi gamma R.\n\
         # Q6: wall fixes are defined once, before the single run. Q10: LAMMPS' wall fix was seen\n\
         # to differ from its pair style for oblique spinning impacts (cause unknown)."
    )?;
    let pm = used.first().copied().unwrap_or(0);
    for (i, w) in spec.walls.iter().enumerate() {
        let p = pair_params(spec, pm, w.material);
        let nu = 0.3;
        // The rolling note goes on the line before: a comment must not end the fix line early.
        let roll = match rolling_clause(spec, &p, pm, None) {
            Some((clause, note)) => {
                writeln!(deck, "# wall {i} rolling: {note}")?;
                clause
            }
            None => String::new(),
        };
        let model = format!(
            "dmt {:.17e} {:.17e} {nu} {:.17e} damping tsuji {}{roll}",
            2.0 * (1.0 - nu) * p.e_eff,
            dem::restitution::tsuji_input_for_alpha(p.alpha),
            0.75 * p.gamma,
            tangential(&spec.contact.tangential, &p)
        );
        let moving = w.velocity.norm() > 0.0;
        let motion = |deck: &mut String| -> Result<String> {
            let mut comp = |c: f64, ax: &str| -> Result<String> {
                Ok(if c == 0.0 {
                    "NULL".into()
                } else {
                    // Q8: `time` is not reset by reset_timestep; step*dt is.
                    writeln!(
                        deck,
                        "variable        w{i}d{ax} equal \"{c:.17e}*(step*dt-{:.17e})*(step*dt>{:.17e})\"",
                        w.move_from, w.move_from
                    )?;
                    format!("v_w{i}d{ax}")
                })
            };
            let (x, y, z) = (
                comp(w.velocity.x, "x")?,
                comp(w.velocity.y, "y")?,
                comp(w.velocity.z, "z")?,
            );
            Ok(format!(" move {x} {y} {z}"))
        };
        match w.shape {
            WallShape::Plane { point, normal } => {
                let axis = [V3::x(), V3::y(), V3::z()]
                    .iter()
                    .position(|a| (normal - a).norm() < 1e-12 || (normal + a).norm() < 1e-12);
                match axis {
                    Some(k) if !moving => {
                        let ax = ["xplane", "yplane", "zplane"][k];
                        let (lo, hi) = if normal[k] > 0.0 {
                            (format!("{:.17e}", point[k]), "NULL".to_string())
                        } else {
                            ("NULL".to_string(), format!("{:.17e}", point[k]))
                        };
                        writeln!(
                            deck,
                            "# wall {i}: plane through {point:?} with normal {normal:?}\n\
                             fix             wall{i} all wall/gran granular {model} {ax} {lo} {hi}"
                        )?;
                    }
                    _ => {
                        let mv = if moving {
                            motion(&mut deck)?
                        } else {
                            String::new()
                        };
                        writeln!(
                            deck,
                            "# wall {i}: plane through {point:?} with normal {normal:?}\n\
                             region          r{i} plane {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} side in{mv} units box\n\
                             fix             wall{i} all wall/gran/region granular {model} region r{i}",
                            point.x, point.y, point.z, normal.x, normal.y, normal.z
                        )?;
                    }
                }
            }
            WallShape::Blade {
                front,
                base,
                gap,
                thickness,
                height,
                edge_radius,
            } => {
                let mv = if moving {
                    motion(&mut deck)?
                } else {
                    String::new()
                };
                if let Some(m) = w.mount {
                    writeln!(
                        deck,
                        "# RIGID BLADE: rakedem's blade sits on a compliant mount (preload {:e} N, \
                         stiffness {:e} N/m) that lifts when powder jams under it; a LAMMPS wall \
                         region follows its prescribed path. The two agree while rakedem reports no \
                         jam (its result's `jams` is empty); `blade_mount: null` makes rakedem's \
                         blade rigid too.",
                        m.preload, m.stiffness
                    )?;
                }
                if edge_radius > 0.0 {
                    writeln!(
                        deck,
                        "# APPROXIMATION (--sharp-blade): rakedem's blade has a rounded lower edge of radius \
                         {edge_radius:e} m; this one is sharp (same faces and gap). A rounded edge cannot be \
                         a moving region in 29Sep2021 (`region union` is static)."
                    )?;
                }
                writeln!(
                    deck,
                    "# wall {i}: blade x in [{:e}, {front:e}], lower edge {gap:e} m above z = {base:e}, \
                     sharp edge, moving at {:?} m/s from t = {} s\n\
                     region          r{i} block {:.17e} {:.17e} INF INF {:.17e} {:.17e} side out{mv} units box\n\
                     fix             wall{i} all wall/gran/region granular {model} region r{i}",
                    front - thickness,
                    w.velocity,
                    w.move_from,
                    front - thickness,
                    front,
                    base + gap,
                    base + gap + height
                )?;
            }
            WallShape::Revolved { .. } => unreachable!("refused above"),
        }
    }
    writeln!(
        deck,
        "\ncompute         ke all ke\n\
         thermo_style    custom step time atoms c_ke\n\
         thermo_modify   lost ignore norm no      # particles leaving the box are lost, as in rakedem\n\
         thermo          ${{thermo_every}}\n\
         if \"${{dump_every}} > 0\" then \"dump traj all custom ${{dump_every}} dump.lammpstrj id type radius x y z vx vy vz omegax omegay omegaz\"\n\
         run             {steps}\n\
         write_dump      all custom final.lammpstrj id type radius x y z vx vy vz omegax omegay omegaz modify format float %.17g"
    )?;
    let deck_path = out.join("in.rakedem");
    crate::atomic::write(&deck_path, |w| w.write_all(deck.as_bytes()))?;
    Ok(Export {
        deck: deck_path,
        data: data_path,
        steps,
        time_step: dt,
        particles: spec.particles.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn powder(gamma: f64) -> dem::Material {
        dem::Material {
            rolling_friction: 0.2,
            ..dem::Material::ti64(gamma)
        }
    }

    fn params(gamma: f64) -> PairParams {
        let m = powder(gamma);
        PairParams::mix(&m, &m, None, dem::restitution::alpha_for_restitution)
    }

    /// JKR's normal force at contact radius a (the module doc of `dem::contact`).
    fn jkr_force(p: &PairParams, r: f64, a: f64) -> f64 {
        4.0 * p.e_eff * a.powi(3) / (3.0 * r) - 4.0 * (PI * p.gamma * p.e_eff).sqrt() * a.powf(1.5)
    }

    #[test]
    fn the_constant_rolling_stiffness_is_taken_at_the_jkr_contact_under_the_load() {
        let model = ContactModel::default();
        let (r, m, g) = (15e-6, 2.5e-10, 9.81);
        for gamma in [1e-4, 1e-3] {
            let p = params(gamma);
            let (k, eta, a) = rolling_in_lammps_terms(&model, &p, r, m, g);
            // The contact radius is JKR's equilibrium under the weight m g ...
            let f = jkr_force(&p, r, a);
            assert!(
                (f - m * g).abs() <= 1e-9 * 3.0 * PI * gamma * r,
                "γ = {gamma}: F(a_ref) = {f:e} N, load {:e} N",
                m * g
            );
            // ... and the coefficients are rakedem's at that radius (ratios 1, x_t = 1).
            assert!((k / (p.kt8 * a) - 1.0).abs() < 1e-14);
            let kn = 4.0 / 3.0 * p.e_eff * a;
            assert!((eta / (p.alpha * (m * kn).sqrt()) - 1.0).abs() < 1e-14);
        }
        // Zero load: the JKR zero-load radius a0³ = 9πγR²/E* (γ per surface, pull-off 3πγR).
        let p = params(1e-4);
        let (_, _, a0) = rolling_in_lammps_terms(&model, &p, r, 0.0, g);
        let exact = (9.0 * PI * 1e-4 * r * r / p.e_eff).cbrt();
        assert!((a0 / exact - 1.0).abs() < 1e-12, "{a0:e} vs {exact:e}");
        // No cohesion: Hertz, a³ = 3FR/(4E*).
        let p = params(0.0);
        let (_, _, a) = rolling_in_lammps_terms(&model, &p, r, m, g);
        let hertz = (3.0 * m * g * r / (4.0 * p.e_eff)).cbrt();
        assert!((a / hertz - 1.0).abs() < 1e-12, "{a:e} vs {hertz:e}");
        // Without a rolling sub-model there is no spring.
        let none = ContactModel {
            rolling: dem::RollingModel::None,
            ..ContactModel::default()
        };
        assert_eq!(rolling_in_lammps_terms(&none, &p, r, m, g).0, 0.0);
    }
}
