//! What a simulation is made of ([`SimulationSpec`]), its errors, and its validation: every
//! impossible input is refused by [`Simulation::new`] with a message that says what to change.

use std::f64::consts::PI;

use super::super::contact;
use super::super::material::{Material, PairOverride, PairParams};
use super::super::neighbor::{CellGrid, Periodicity};
use super::super::restitution;
use super::super::walls::{MountState, Wall};
use super::super::{ContactModel, DampingModel, RollingModel, TangentialModel, V3};
use super::{Body, Contacts, NO_BODY, Simulation, StepStats};

/// The simulation box [m]. Non-periodic faces are open: a particle that leaves is removed and
/// counted as lost (walls, not the box, confine particles).
#[derive(Debug, Clone, PartialEq)]
pub struct Domain {
    /// Lower corner [m].
    pub min: V3,
    /// Upper corner [m].
    pub max: V3,
    /// Periodic axes.
    pub periodic: [bool; 3],
}

/// One particle's initial state. SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct ParticleInit {
    /// Index into the material table.
    pub material: usize,
    /// Radius [m].
    pub radius: f64,
    /// Centre [m].
    pub position: V3,
    /// Velocity [m/s].
    pub velocity: V3,
    /// Angular velocity [rad/s].
    pub angular_velocity: V3,
}

/// Time-step choice.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeStep {
    /// `fraction` × the Rayleigh time of the smallest particle.
    Auto { fraction: f64 },
    /// A fixed step [s]; more than [`MAX_RAYLEIGH_FRACTION`] × the Rayleigh time is an error.
    Fixed(f64),
}

/// Default fraction of the Rayleigh time used by `time_step: auto` (DEM practice: 10–30 %).
pub const AUTO_RAYLEIGH_FRACTION: f64 = 0.2;
/// Largest fixed step accepted, as a fraction of the smallest Rayleigh time. Beyond about half
/// the Rayleigh time a Hertz contact between the smallest spheres is resolved by too few steps
/// for velocity Verlet to stay stable at the contact speeds of a dense bed.
pub const MAX_RAYLEIGH_FRACTION: f64 = 0.5;

/// Everything needed to start a simulation.
#[derive(Debug, Clone)]
pub struct SimulationSpec {
    /// Material table; particles and walls refer to it by index.
    pub materials: Vec<Material>,
    /// Overrides of mixed coefficients for (material, material) pairs.
    pub overrides: Vec<((usize, usize), PairOverride)>,
    /// The contact law.
    pub contact: ContactModel,
    /// Gravitational acceleration [m/s²].
    pub gravity: V3,
    /// The box.
    pub domain: Domain,
    /// Initial particles, in id order.
    pub particles: Vec<ParticleInit>,
    /// Walls.
    pub walls: Vec<Wall>,
    /// Particles whose centre falls below this height [m] are removed and counted.
    pub remove_below: Option<f64>,
    /// Time step.
    pub time_step: TimeStep,
    /// Verlet skin [m]; default 0.1 × the smallest diameter.
    pub skin: Option<f64>,
    /// A step with an overlap above this fraction of the smaller radius is a blow-up (default 0.2).
    pub max_overlap_fraction: f64,
    /// Accept particles that overlap at the start (a restart from a settled state); otherwise
    /// an initial overlap is an input error.
    pub allow_initial_overlap: bool,
    /// Rigid clumps: groups of particle indices (at least two each, disjoint) that move as one
    /// rigid body ([`super::clump`]). Members may overlap; they never interact with each other.
    pub clumps: Vec<Vec<usize>>,
}

/// Errors of the engine. Messages say what to change.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// The specification is impossible.
    #[error("{0}")]
    Invalid(String),
    /// Two particles overlap at the start and the specification does not allow it.
    #[error(
        "particles {i} and {j} overlap at the start (centres {distance:.4e} m apart, radii \
         {r_i:.4e} + {r_j:.4e} m): move them apart, or allow the overlap (a restart from a \
         settled state: `initial_overlap: keep` in a scenario file)"
    )]
    InitialOverlap {
        i: usize,
        j: usize,
        distance: f64,
        r_i: f64,
        r_j: f64,
    },
    /// The fixed time step exceeds the stable limit.
    #[error(
        "time_step = {dt:.3e} s exceeds the stable limit {limit:.3e} s ({frac} × the Rayleigh time \
         {rayleigh:.3e} s of the smallest particle): use a smaller step or `time_step: auto`"
    )]
    TimeStepTooLarge {
        dt: f64,
        limit: f64,
        rayleigh: f64,
        frac: f64,
    },
    /// The integration blew up.
    #[error(
        "blow-up at step {step} (t = {time:.6e} s), particle {particle}: {what}; \
         reduce time_step (now {dt:.3e} s), e.g. to {suggest:.3e} s"
    )]
    BlowUp {
        step: u64,
        time: f64,
        particle: usize,
        what: String,
        dt: f64,
        suggest: f64,
    },
}

/// Energies of the particles [J].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Energies {
    /// Σ ½ m v².
    pub kinetic_translational: f64,
    /// Σ ½ I ω².
    pub kinetic_rotational: f64,
    /// −Σ m g·x (zero at the origin).
    pub potential_gravity: f64,
}

/// Rayleigh time [s] of a sphere: `t_R = πR·sqrt(ρ/G)/(0.1631ν + 0.8766)` (Li, Xu & Thornton 2005).
pub fn rayleigh_time(radius: f64, m: &Material) -> f64 {
    PI * radius * (m.density / m.shear_modulus()).sqrt() / (0.1631 * m.poisson_ratio + 0.8766)
}

impl Simulation {
    /// Validates the specification and prepares the first step (forces at t = 0).
    pub fn new(spec: SimulationSpec) -> Result<Self, EngineError> {
        let inv = |s: String| EngineError::Invalid(s);
        if spec.materials.is_empty() {
            return Err(inv("no materials defined".into()));
        }
        for (k, m) in spec.materials.iter().enumerate() {
            m.validate()
                .map_err(|e| inv(format!("material {k}: {e}")))?;
        }
        for (w, wall) in spec.walls.iter().enumerate() {
            if let Some(m) = &wall.mount {
                m.validate().map_err(|e| inv(format!("wall {w}: {e}")))?;
            }
        }
        let nm = spec.materials.len();
        let d = &spec.domain;
        for k in 0..3 {
            if !(d.max[k] > d.min[k]) {
                return Err(inv(format!("domain: max[{k}] must exceed min[{k}]")));
            }
        }
        let alpha_of = |e: f64| match spec.contact.damping {
            DampingModel::Restitution => restitution::alpha_for_restitution(e),
            DampingModel::TsujiPolynomial => restitution::alpha_tsuji_polynomial(e),
        };
        let find_over = |a: usize, b: usize| {
            spec.overrides
                .iter()
                .find(|((x, y), _)| (*x == a && *y == b) || (*x == b && *y == a))
                .map(|(_, o)| o)
        };
        let mut alpha_cache: Vec<(f64, f64)> = Vec::new();
        let mut alpha = |e: f64| {
            if let Some((_, a)) = alpha_cache.iter().find(|(x, _)| *x == e) {
                *a
            } else {
                let a = alpha_of(e);
                alpha_cache.push((e, a));
                a
            }
        };
        let mut pair_table = Vec::with_capacity(nm * nm);
        for a in 0..nm {
            for b in 0..nm {
                pair_table.push(PairParams::mix(
                    &spec.materials[a],
                    &spec.materials[b],
                    find_over(a, b),
                    &mut alpha,
                ));
            }
        }
        let mut wall_table = Vec::with_capacity(nm * spec.walls.len());
        for a in 0..nm {
            for (w, wall) in spec.walls.iter().enumerate() {
                if wall.material >= nm {
                    return Err(inv(format!(
                        "wall {w}: material index {} undefined",
                        wall.material
                    )));
                }
                wall_table.push(PairParams::mix(
                    &spec.materials[a],
                    &spec.materials[wall.material],
                    find_over(a, wall.material),
                    &mut alpha,
                ));
            }
        }

        if matches!(spec.contact.tangential, TangentialModel::None)
            && !matches!(spec.contact.rolling, RollingModel::None)
            && pair_table.iter().chain(&wall_table).any(|p| p.mu_r > 0.0)
        {
            return Err(inv(
                "contact: rolling friction > 0 with `tangential: none`: the rolling slider is \
                 capped by the tangential model's critical force and damped relative to its \
                 dashpot, so it cannot act alone; set `tangential: {model: mindlin}`, or \
                 `rolling: {model: none}`, or rolling_friction 0"
                    .into(),
            ));
        }
        let n = spec.particles.len();
        let mut radius = Vec::with_capacity(n);
        let mut mass = Vec::with_capacity(n);
        let mut material = Vec::with_capacity(n);
        let mut rayleigh_min = f64::INFINITY;
        let mut r_min = f64::INFINITY;
        for (i, p) in spec.particles.iter().enumerate() {
            if p.material >= nm {
                return Err(inv(format!(
                    "particle {i}: material index {} undefined",
                    p.material
                )));
            }
            if !(p.radius > 0.0 && p.radius.is_finite()) {
                return Err(inv(format!(
                    "particle {i}: radius {} m must be positive",
                    p.radius
                )));
            }
            let m = &spec.materials[p.material];
            radius.push(p.radius);
            mass.push(m.density * 4.0 / 3.0 * PI * p.radius.powi(3));
            material.push(p.material as u16);
            rayleigh_min = rayleigh_min.min(rayleigh_time(p.radius, m));
            r_min = r_min.min(p.radius);
        }
        if n == 0 {
            rayleigh_min = f64::INFINITY;
        }
        let max_radius = radius.iter().cloned().fold(0.0, f64::max);
        let dt = match spec.time_step {
            TimeStep::Auto { fraction } => {
                if !(fraction > 0.0 && fraction <= MAX_RAYLEIGH_FRACTION) {
                    return Err(inv(format!(
                        "time_step auto fraction {fraction} must lie in (0, {MAX_RAYLEIGH_FRACTION}]"
                    )));
                }
                if n == 0 {
                    1e-6
                } else {
                    fraction * rayleigh_min
                }
            }
            TimeStep::Fixed(dt) => {
                if !(dt > 0.0 && dt.is_finite()) {
                    return Err(inv(format!("time_step {dt} s must be positive")));
                }
                let limit = MAX_RAYLEIGH_FRACTION * rayleigh_min;
                if dt > limit {
                    return Err(EngineError::TimeStepTooLarge {
                        dt,
                        limit,
                        rayleigh: rayleigh_min,
                        frac: MAX_RAYLEIGH_FRACTION,
                    });
                }
                dt
            }
        };
        // The skin must exceed the range over which JKR contacts survive in tension.
        let max_pulloff = pair_table
            .iter()
            .chain(&wall_table)
            .map(|p| -contact::pulloff_overlap(p, max_radius.max(1e-30)))
            .fold(0.0, f64::max);
        let skin = spec
            .skin
            .unwrap_or(0.2 * r_min.min(1.0))
            .max(4.0 * max_pulloff);
        if !(skin > 0.0 && skin.is_finite()) {
            return Err(inv(format!("neighbour skin {skin} m must be positive")));
        }
        let length = [0, 1, 2].map(|k| d.max[k] - d.min[k]);
        for (k, &len) in length.iter().enumerate() {
            if d.periodic[k] && len < 2.0 * (2.0 * max_radius + skin) {
                return Err(inv(format!(
                    "domain: periodic axis {k} is {:.3e} m wide, less than twice the interaction \
                     range {:.3e} m (largest diameter + skin): widen the box",
                    len,
                    2.0 * max_radius + skin
                )));
            }
        }
        // Particles overlapping at the start are an input error, not physics to resolve.
        let per = Periodicity {
            length,
            periodic: d.periodic,
        };
        let pos: Vec<V3> = spec.particles.iter().map(|p| p.position).collect();
        let alive = vec![true; n];
        let mut body_of = vec![NO_BODY; n];
        for (b, members) in spec.clumps.iter().enumerate() {
            if members.len() < 2 {
                return Err(inv(format!(
                    "clump {b}: has {} member(s); a clump needs at least two (leave a single sphere \
                     out of `clumps`)",
                    members.len()
                )));
            }
            for &i in members {
                if i >= n {
                    return Err(inv(format!(
                        "clump {b}: particle index {i} undefined ({n} particles)"
                    )));
                }
                if body_of[i] != NO_BODY {
                    return Err(inv(format!(
                        "clump {b}: particle {i} already belongs to clump {}",
                        body_of[i]
                    )));
                }
                body_of[i] = b as u32;
            }
        }
        if n > 0 && !spec.allow_initial_overlap {
            let grid = CellGrid::build(d.min, length, d.periodic, 2.0 * max_radius, &pos, &alive);
            for i in 0..n {
                let mut bad = None;
                grid.for_each_near(&pos[i], |j| {
                    if j > i && bad.is_none() && (body_of[i] == NO_BODY || body_of[i] != body_of[j])
                    {
                        let r = per.delta(&pos[i], &pos[j]).norm();
                        if r < radius[i] + radius[j] {
                            bad = Some(j);
                        }
                    }
                });
                if let Some(j) = bad {
                    return Err(EngineError::InitialOverlap {
                        i,
                        j,
                        distance: per.delta(&pos[i], &pos[j]).norm(),
                        r_i: radius[i],
                        r_j: radius[j],
                    });
                }
            }
        }
        for (i, p) in spec.particles.iter().enumerate() {
            for k in 0..3 {
                if !d.periodic[k] && (p.position[k] < d.min[k] || p.position[k] > d.max[k]) {
                    return Err(inv(format!(
                        "particle {i}: position[{k}] lies outside the domain"
                    )));
                }
            }
        }
        if !(spec.max_overlap_fraction > 0.0) {
            return Err(inv("max_overlap_fraction must be positive".into()));
        }
        let mut inv_mass: Vec<f64> = mass.iter().map(|m| 1.0 / m).collect();
        let mut inv_inertia: Vec<f64> = mass
            .iter()
            .zip(&radius)
            .map(|(m, r)| 1.0 / (0.4 * m * r * r))
            .collect();
        let mut vel: Vec<V3> = spec.particles.iter().map(|p| p.velocity).collect();
        let mut omega: Vec<V3> = spec.particles.iter().map(|p| p.angular_velocity).collect();
        let mut contact_mass = mass.clone();
        let mut bodies = Vec::with_capacity(spec.clumps.len());
        for members in &spec.clumps {
            // Members unwrapped around the first one, so a clump may straddle a periodic face.
            let first = pos[members[0]];
            let at: Vec<V3> = members
                .iter()
                .map(|&i| first + per.delta(&pos[i], &first))
                .collect();
            let pick = |v: &[f64]| members.iter().map(|&i| v[i]).collect::<Vec<f64>>();
            let pick3 = |v: &[V3]| members.iter().map(|&i| v[i]).collect::<Vec<V3>>();
            let body = Body::new(
                members.iter().map(|&i| i as u32).collect(),
                &pick(&mass),
                &pick(&radius),
                &at,
                &pick3(&vel),
                &pick3(&omega),
            );
            let w = body.omega();
            for (k, &i) in members.iter().enumerate() {
                vel[i] = body.v + w.cross(&body.arm(k));
                omega[i] = w;
                contact_mass[i] = body.mass;
                inv_mass[i] = 0.0;
                inv_inertia[i] = 0.0;
            }
            bodies.push(body);
        }

        let rolling = spec.contact.has_rolling()
            && pair_table.iter().chain(&wall_table).any(|p| p.mu_r > 0.0);
        let mut sim = Simulation {
            materials: spec.materials,
            pair_table,
            wall_table,
            n_materials: nm,
            rolling,
            model: spec.contact,
            gravity: spec.gravity,
            domain: spec.domain,
            per,
            remove_below: spec.remove_below,
            dt,
            skin,
            max_overlap_fraction: spec.max_overlap_fraction,
            rayleigh_min,
            time: 0.0,
            step: 0,
            radius,
            mass,
            contact_mass: (!bodies.is_empty()).then_some(contact_mass),
            inv_mass,
            inv_inertia,
            material,
            vel,
            omega,
            bodies,
            body_of,
            force: vec![V3::zeros(); n],
            torque: vec![V3::zeros(); n],
            pos,
            alive,
            contacts: Contacts::default(),
            ref_pos: Vec::new(),
            ref_wall_shift: Vec::new(),
            max_radius,
            rebuilds: 0,
            removed: 0,
            lost: 0,
            last_stats: StepStats::default(),
            mounts: vec![MountState::default(); spec.walls.len()],
            mounted: spec.walls.iter().any(|w| w.mount.is_some()),
            jams: Vec::new(),
            walls: spec.walls,
            id_of: (0..n as u32).collect(),
            in_id_order: true,
            sorted_at: 0,
            by_id: Default::default(),
        };
        sim.rebuild();
        sim.compute_forces(false)?;
        Ok(sim)
    }
}
