//! The simulation: state, time stepping, the parallel force loop and diagnostics.
//!
//! **Determinism.** Every floating-point sum has a fixed order that depends on the particle and
//! pair indices only, never on the thread count: the force loop runs over blocks of particles in
//! parallel, each particle sums its own row of the half neighbour list (and its walls) in row
//! order and writes the reaction on its partner into that pair's slot; a second parallel pass
//! adds, for each particle, the reactions stored for it, in increasing pair order (the transposed
//! index). The only cross-thread reductions are maxima, which are order-independent.

use rayon::prelude::*;
use std::f64::consts::PI;

use super::checkpoint::{BodyState, EngineState};
use super::clump::Body;
use super::contact::{self, ContactGeometry, ContactKinematics, ContactModel, History};
use super::material::{Material, PairOverride, PairParams};
use super::neighbor::{CellGrid, Csr, Periodicity, split_by};
use super::restitution;
use super::walls::{JamEvent, MountState, Wall};
use super::{DampingModel, RollingModel, TangentialModel, V3};

/// Particles per parallel work item. Results do not depend on it.
const BLOCK: usize = 256;
/// `body_of` value of a particle that belongs to no clump.
const NO_BODY: u32 = u32::MAX;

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

/// The reaction stored for the partner j of a pair: force and torque on j.
#[derive(Debug, Clone, Copy, Default)]
struct Reaction {
    force: V3,
    torque: V3,
}

/// Contact storage: half pair list and particle–wall list, each with history.
#[derive(Debug, Default)]
struct Contacts {
    pairs: Csr,
    pair_hist: Vec<History>,
    pair_roll: Vec<[f64; 3]>,
    reaction: Vec<Reaction>,
    /// For each particle, the pair entries where it is the partner j.
    reverse: Csr,
    /// `walls.partner` holds wall indices.
    walls: Csr,
    wall_hist: Vec<History>,
    wall_roll: Vec<[f64; 3]>,
}

/// Diagnostics of one force evaluation.
#[derive(Debug, Clone, Copy, Default)]
struct StepStats {
    /// Largest overlap over the smaller radius, and the particle it belongs to.
    max_overlap_ratio: f64,
    worst: usize,
}

impl StepStats {
    fn merge(a: StepStats, b: StepStats) -> StepStats {
        // Ties broken by particle index so the result is order-independent.
        if b.max_overlap_ratio > a.max_overlap_ratio
            || (b.max_overlap_ratio == a.max_overlap_ratio && b.worst < a.worst)
        {
            b
        } else {
            a
        }
    }
}

/// A wall's share of one force evaluation: the upward load of the powder on it [N], the
/// particles touching it and their largest overlap over radius [-].
#[derive(Debug, Clone, Copy, Default)]
struct WallLoad {
    load: f64,
    touching: usize,
    max_overlap_ratio: f64,
}

/// What one block of particles reports from the force pass.
struct BlockOut {
    stats: StepStats,
    /// Per wall, only when a wall has a mount.
    loads: Vec<WallLoad>,
}

/// One contact of particle i with a partner (a particle or a wall), the same routine for both:
/// the JKR hysteresis decides whether it exists (a broken contact loses its history), the
/// overlap diagnostics are updated, and the contact law runs. `r_min` is the smaller radius.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn touch(
    model: &ContactModel,
    p: &PairParams,
    g: &ContactGeometry,
    kin: &ContactKinematics,
    h: &mut History,
    roll: Option<&mut [f64; 3]>,
    dt: f64,
    r_min: f64,
    i: usize,
    st: &mut StepStats,
) -> Option<contact::ContactForce> {
    if !contact::in_contact(g.delta, h.touching(), p, g.r_eff) {
        *h = History::default();
        if let Some(x) = roll {
            *x = [0.0; 3];
        }
        return None;
    }
    if g.delta > st.max_overlap_ratio * r_min {
        st.max_overlap_ratio = g.delta / r_min;
        st.worst = i;
    }
    Some(contact::evaluate(model, p, g, kin, h, roll, dt))
}

/// A running DEM simulation.
pub struct Simulation {
    materials: Vec<Material>,
    pair_table: Vec<PairParams>,
    wall_table: Vec<PairParams>,
    n_materials: usize,
    model: ContactModel,
    /// Whether rolling history is stored: a rolling model and some pair with μ_r > 0.
    rolling: bool,
    gravity: V3,
    domain: Domain,
    per: Periodicity,
    walls: Vec<Wall>,
    remove_below: Option<f64>,
    dt: f64,
    skin: f64,
    max_overlap_fraction: f64,
    rayleigh_min: f64,

    time: f64,
    step: u64,
    /// Radius [m].
    radius: Vec<f64>,
    mass: Vec<f64>,
    /// The mass a contact sees, where it is not the particle's own (clump members see their
    /// clump's); `None` without clumps, so the force loop reads `mass` as it always did.
    contact_mass: Option<Vec<f64>>,
    /// Zero for clump members (the body integrates them).
    inv_mass: Vec<f64>,
    inv_inertia: Vec<f64>,
    material: Vec<u16>,
    pos: Vec<V3>,
    vel: Vec<V3>,
    omega: Vec<V3>,
    force: Vec<V3>,
    torque: Vec<V3>,
    alive: Vec<bool>,
    bodies: Vec<Body>,
    /// Clump index per particle, or [`NO_BODY`].
    body_of: Vec<u32>,

    contacts: Contacts,
    ref_pos: Vec<V3>,
    ref_wall_shift: Vec<V3>,
    max_radius: f64,
    rebuilds: u64,
    removed: usize,
    lost: usize,
    last_stats: StepStats,
    /// State of each wall's mount (unused for rigid walls).
    mounts: Vec<MountState>,
    /// Whether any wall has a mount (the force loop then sums the walls' loads).
    mounted: bool,
    /// Jam events so far, in order of their start.
    jams: Vec<JamEvent>,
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
        };
        sim.rebuild();
        sim.compute_forces(false)?;
        Ok(sim)
    }

    /// Advances one time step (velocity Verlet, as LAMMPS `fix nve/sphere`): half kick, drift,
    /// neighbour rebuild if needed, forces at the new positions, half kick.
    pub fn step(&mut self) -> Result<(), EngineError> {
        let needs_rebuild = self.kick_and_drift()?;
        self.time = (self.step + 1) as f64 * self.dt;
        self.step += 1;
        if needs_rebuild || self.walls_moved_past_skin() {
            self.rebuild();
        }
        self.compute_forces(true)?;
        Ok(())
    }

    /// Steps until `time() >= t_end` (to within half a step).
    pub fn run_until(&mut self, t_end: f64) -> Result<(), EngineError> {
        self.run_while(|s| s.time + 0.5 * s.dt < t_end)
    }

    /// Steps while `keep_going(self)` holds. The loop runs inside the rayon pool, so the parallel
    /// loops of each step are dispatched from a worker thread (much cheaper than from outside).
    pub fn run_while(
        &mut self,
        mut keep_going: impl FnMut(&Simulation) -> bool + Send,
    ) -> Result<(), EngineError> {
        rayon::scope(|_| {
            while keep_going(self) {
                self.step()?;
            }
            Ok(())
        })
    }

    fn kick_and_drift(&mut self) -> Result<bool, EngineError> {
        let dt = self.dt;
        let half = 0.5 * dt;
        let (dom, per, floor) = (&self.domain, &self.per, self.remove_below);
        let skin_half2 = 0.25 * self.skin * self.skin;
        let clumped = !self.bodies.is_empty();
        let out: Vec<(bool, usize, usize, Option<usize>)> = self
            .pos
            .par_chunks_mut(BLOCK)
            .zip(self.vel.par_chunks_mut(BLOCK))
            .zip(self.omega.par_chunks_mut(BLOCK))
            .zip(self.alive.par_chunks_mut(BLOCK))
            .enumerate()
            .map(|(b, (((pos, vel), omega), alive))| {
                let mut rebuild = false;
                let (mut removed, mut lost, mut bad) = (0, 0, None);
                for k in 0..pos.len() {
                    let i = b * BLOCK + k;
                    if !alive[k] || (clumped && self.body_of[i] != NO_BODY) {
                        continue;
                    }
                    vel[k] += self.force[i] * (half * self.inv_mass[i]);
                    omega[k] += self.torque[i] * (half * self.inv_inertia[i]);
                    let step = vel[k] * dt;
                    pos[k] += step;
                    let p = &mut pos[k];
                    // Non-finite, or a step longer than half a radius (contacts would be missed).
                    let r_half = 0.5 * self.radius[i];
                    if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
                        || step.norm_squared() > r_half * r_half
                    {
                        bad = bad.or(Some(i));
                        continue;
                    }
                    for a in 0..3 {
                        if per.periodic[a] {
                            if p[a] >= dom.max[a] {
                                p[a] -= per.length[a];
                            } else if p[a] < dom.min[a] {
                                p[a] += per.length[a];
                            }
                        } else if p[a] < dom.min[a] || p[a] > dom.max[a] {
                            alive[k] = false;
                        }
                    }
                    if !alive[k] {
                        lost += 1;
                        rebuild = true;
                    } else if floor.is_some_and(|f| p.z < f) {
                        alive[k] = false;
                        removed += 1;
                        rebuild = true;
                    }
                    if !alive[k] {
                        vel[k] = V3::zeros();
                        omega[k] = V3::zeros();
                    } else if per.delta(p, &self.ref_pos[i]).norm_squared() > skin_half2 {
                        rebuild = true;
                    }
                }
                (rebuild, removed, lost, bad)
            })
            .collect();
        let mut rebuild = false;
        for (r, removed, lost, bad) in out {
            if let Some(i) = bad {
                let what = if self.pos[i].iter().all(|x| x.is_finite()) {
                    format!(
                        "moved {:.3} radii in one step (contacts would be missed)",
                        self.vel[i].norm() * self.dt / self.radius[i]
                    )
                } else {
                    "position is not finite".to_string()
                };
                return Err(self.blow_up(i, what));
            }
            rebuild |= r;
            self.removed += removed;
            self.lost += lost;
        }
        if !self.bodies.is_empty() {
            rebuild |= self.drift_bodies()?;
        }
        if self.mounted {
            self.drift_mounts();
        }
        Ok(rebuild)
    }

    /// Half kick and drift of the rigid clumps; places their members. Returns whether a
    /// member used up half the skin or a clump left.
    fn drift_bodies(&mut self) -> Result<bool, EngineError> {
        let (dt, half) = (self.dt, 0.5 * self.dt);
        let (dom, per, floor) = (&self.domain, self.per, self.remove_below);
        let skin_half2 = 0.25 * self.skin * self.skin;
        let mut rebuild = false;
        let mut bad = None;
        for body in self.bodies.iter_mut().filter(|b| b.alive) {
            body.v += body.force * (half / body.mass);
            body.l += body.torque * half;
            body.x += body.v * dt;
            body.rotate(dt);
            let wrap = |p: &mut V3| {
                for a in 0..3 {
                    if per.periodic[a] {
                        if p[a] >= dom.max[a] {
                            p[a] -= per.length[a];
                        } else if p[a] < dom.min[a] {
                            p[a] += per.length[a];
                        }
                    }
                }
            };
            wrap(&mut body.x);
            let w = body.omega();
            let mut lost = false;
            for (k, &m) in body.members.iter().enumerate() {
                let i = m as usize;
                let arm = body.arm(k);
                let mut p = body.x + arm;
                wrap(&mut p);
                let r_half = 0.5 * self.radius[i];
                let moved = per.delta(&p, &self.pos[i]).norm();
                if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) || moved > r_half {
                    bad = Some((i, moved));
                    break;
                }
                lost |=
                    (0..3).any(|a| !per.periodic[a] && (p[a] < dom.min[a] || p[a] > dom.max[a]));
                self.pos[i] = p;
                self.vel[i] = body.v + w.cross(&arm);
                self.omega[i] = w;
                rebuild |= per.delta(&p, &self.ref_pos[i]).norm_squared() > skin_half2;
            }
            if bad.is_some() {
                break;
            }
            let removed = !lost && floor.is_some_and(|f| body.x.z < f);
            if lost || removed {
                body.alive = false;
                for &m in &body.members {
                    let i = m as usize;
                    self.alive[i] = false;
                    self.vel[i] = V3::zeros();
                    self.omega[i] = V3::zeros();
                }
                if lost {
                    self.lost += body.members.len();
                } else {
                    self.removed += body.members.len();
                }
                rebuild = true;
            }
        }
        if let Some((i, moved)) = bad {
            let what = if moved.is_finite() {
                format!(
                    "clump member moved {:.3} radii in one step (contacts would be missed)",
                    moved / self.radius[i]
                )
            } else {
                "clump member position is not finite".to_string()
            };
            return Err(self.blow_up(i, what));
        }
        Ok(rebuild)
    }

    /// Sums the members' forces and torques onto their clumps, applies the closing half kick
    /// (with `kick`) and gives the members the rigid motion.
    fn kick_bodies(&mut self, kick: bool) {
        let half = 0.5 * self.dt;
        for body in self.bodies.iter_mut().filter(|b| b.alive) {
            let (mut f, mut t) = (V3::zeros(), V3::zeros());
            for (k, &m) in body.members.iter().enumerate() {
                let i = m as usize;
                f += self.force[i];
                t += self.torque[i] + body.arm(k).cross(&self.force[i]);
            }
            body.force = f;
            body.torque = t;
            if kick {
                body.v += f * (half / body.mass);
                body.l += t * half;
            }
            let w = body.omega();
            for (k, &m) in body.members.iter().enumerate() {
                let i = m as usize;
                self.vel[i] = body.v + w.cross(&body.arm(k));
                self.omega[i] = w;
            }
        }
    }

    fn walls_moved_past_skin(&self) -> bool {
        let lim2 = 0.25 * self.skin * self.skin;
        (0..self.walls.len())
            .any(|w| (self.wall_shift(w) - self.ref_wall_shift[w]).norm_squared() > lim2)
    }

    /// Half kick and drift of the walls' mounts; a mount that comes down onto its stop stops
    /// there (an inelastic stop).
    fn drift_mounts(&mut self) {
        let (dt, half) = (self.dt, 0.5 * self.dt);
        for (w, m) in self.mounts.iter_mut().enumerate() {
            if self.walls[w].mount.is_none() {
                continue;
            }
            m.lift_velocity += m.acceleration * half;
            m.lift += m.lift_velocity * dt;
            if m.lift <= 0.0 {
                m.lift = 0.0;
                m.lift_velocity = 0.0;
            }
        }
    }

    /// Displacement [m] of wall w from its position at t = 0: its prescribed motion plus the
    /// lift of its mount.
    pub fn wall_shift(&self, w: usize) -> V3 {
        self.walls[w].shift(self.time) + V3::z() * self.mounts[w].lift
    }

    /// Velocity [m/s] of wall w's surface: its prescribed motion plus its mount's lift speed.
    pub fn wall_surface_velocity(&self, w: usize) -> V3 {
        self.walls[w].surface_velocity(self.time) + V3::z() * self.mounts[w].lift_velocity
    }

    /// The jam events so far: intervals in which the powder lifted a mounted wall off its stop.
    pub fn jams(&self) -> &[JamEvent] {
        &self.jams
    }

    /// The state of wall w's mount (all zero for a rigid wall).
    pub fn mount_state(&self, w: usize) -> MountState {
        self.mounts[w]
    }

    fn blow_up(&self, particle: usize, what: String) -> EngineError {
        EngineError::BlowUp {
            step: self.step,
            time: self.time,
            particle,
            what,
            dt: self.dt,
            suggest: 0.5 * self.dt.min(AUTO_RAYLEIGH_FRACTION * self.rayleigh_min),
        }
    }

    /// Rebuilds the cell grid, the pair and wall lists, and moves the contact history over.
    fn rebuild(&mut self) {
        let n = self.pos.len();
        let d = &self.domain;
        let grid = CellGrid::build(
            d.min,
            self.per.length,
            d.periodic,
            2.0 * self.max_radius + self.skin,
            &self.pos,
            &self.alive,
        );
        let old = std::mem::take(&mut self.contacts);
        let rolling = self.rolling;
        let (pos, radius, alive, per, skin, body_of) = (
            &self.pos,
            &self.radius,
            &self.alive,
            self.per,
            self.skin,
            &self.body_of,
        );
        let shifts: Vec<V3> = (0..self.walls.len()).map(|w| self.wall_shift(w)).collect();
        let walls = &self.walls;

        /// One block's share of the new lists: flat partners and per-row lengths.
        #[derive(Default)]
        struct Block {
            partner: Vec<u32>,
            len: Vec<u32>,
            hist: Vec<History>,
            roll: Vec<[f64; 3]>,
            wpartner: Vec<u32>,
            wlen: Vec<u32>,
            whist: Vec<History>,
            wroll: Vec<[f64; 3]>,
        }
        let have_old = old.pairs.start.len() == n + 1;
        let blocks: Vec<Block> = (0..n.div_ceil(BLOCK))
            .into_par_iter()
            .map(|b| {
                let mut blk = Block::default();
                for i in b * BLOCK..((b + 1) * BLOCK).min(n) {
                    let (p0, w0) = (blk.partner.len(), blk.wpartner.len());
                    if alive[i] {
                        grid.for_each_near(&pos[i], |j| {
                            if j > i && (body_of[i] == NO_BODY || body_of[i] != body_of[j]) {
                                let cut = radius[i] + radius[j] + skin;
                                if per.delta(&pos[i], &pos[j]).norm_squared() < cut * cut {
                                    blk.partner.push(j as u32);
                                }
                            }
                        });
                        blk.partner[p0..].sort_unstable();
                        for (w, wall) in walls.iter().enumerate() {
                            let (dist, _) = wall.shape.distance(&pos[i], &shifts[w]);
                            if dist < radius[i] + skin {
                                blk.wpartner.push(w as u32);
                            }
                        }
                    }
                    for k in p0..blk.partner.len() {
                        let e = if have_old {
                            old.pairs.find(i, blk.partner[k])
                        } else {
                            None
                        };
                        blk.hist
                            .push(e.map(|e| old.pair_hist[e]).unwrap_or_default());
                        if rolling {
                            blk.roll
                                .push(e.map(|e| old.pair_roll[e]).unwrap_or_default());
                        }
                    }
                    for k in w0..blk.wpartner.len() {
                        let e = if have_old {
                            old.walls.find(i, blk.wpartner[k])
                        } else {
                            None
                        };
                        blk.whist
                            .push(e.map(|e| old.wall_hist[e]).unwrap_or_default());
                        if rolling {
                            blk.wroll
                                .push(e.map(|e| old.wall_roll[e]).unwrap_or_default());
                        }
                    }
                    blk.len.push((blk.partner.len() - p0) as u32);
                    blk.wlen.push((blk.wpartner.len() - w0) as u32);
                }
                blk
            })
            .collect();
        drop(old);
        let mut c = Contacts::default();
        let total: usize = blocks.iter().map(|b| b.partner.len()).sum();
        let wtotal: usize = blocks.iter().map(|b| b.wpartner.len()).sum();
        c.pairs.start.reserve(n + 1);
        c.walls.start.reserve(n + 1);
        c.pairs.start.push(0);
        c.walls.start.push(0);
        c.pairs.partner.reserve(total);
        c.pair_hist.reserve(total);
        c.walls.partner.reserve(wtotal);
        c.wall_hist.reserve(wtotal);
        for b in blocks {
            for l in b.len {
                let last = *c.pairs.start.last().unwrap();
                c.pairs.start.push(last + l);
            }
            for l in b.wlen {
                let last = *c.walls.start.last().unwrap();
                c.walls.start.push(last + l);
            }
            c.pairs.partner.extend(b.partner);
            c.walls.partner.extend(b.wpartner);
            c.pair_hist.extend(b.hist);
            c.pair_roll.extend(b.roll);
            c.wall_hist.extend(b.whist);
            c.wall_roll.extend(b.wroll);
        }
        c.reverse = c.pairs.transpose(n);
        c.reaction = vec![Reaction::default(); c.pairs.partner.len()];
        self.contacts = c;
        self.ref_pos.clone_from(&self.pos);
        self.ref_wall_shift = shifts;
        self.rebuilds += 1;
    }

    /// Computes all contact forces and torques plus gravity at the current state; with
    /// `kick`, also applies the closing half kick of velocity Verlet (fused with the gather so the
    /// particle arrays are traversed once).
    fn compute_forces(&mut self, kick: bool) -> Result<(), EngineError> {
        let n = self.pos.len();
        let nb = n.div_ceil(BLOCK);
        let pb: Vec<usize> = (0..=nb)
            .map(|b| self.contacts.pairs.start[(b * BLOCK).min(n)] as usize)
            .collect();
        let wb: Vec<usize> = (0..=nb)
            .map(|b| self.contacts.walls.start[(b * BLOCK).min(n)] as usize)
            .collect();
        let wall_state: Vec<(V3, V3, bool)> = (0..self.walls.len())
            .map(|w| {
                (
                    self.wall_shift(w),
                    self.wall_surface_velocity(w),
                    self.walls[w].active(self.time),
                )
            })
            .collect();
        let c = &mut self.contacts;
        let hist = split_by(&mut c.pair_hist, &pb);
        let roll = split_by(&mut c.pair_roll, &pb);
        let react = split_by(&mut c.reaction, &pb);
        let whist = split_by(&mut c.wall_hist, &wb);
        let wroll = split_by(&mut c.wall_roll, &wb);
        let (pairs, wlinks) = (&c.pairs, &c.walls);
        let (pos, vel, omega, radius, mass, material, alive) = (
            &self.pos,
            &self.vel,
            &self.omega,
            &self.radius,
            self.contact_mass.as_deref().unwrap_or(&self.mass),
            &self.material,
            &self.alive,
        );
        let (per, model, dt) = (self.per, &self.model, self.dt);
        let (pair_table, wall_table, nm, walls) = (
            &self.pair_table,
            &self.wall_table,
            self.n_materials,
            &self.walls,
        );
        let nw = walls.len();
        let mounted = self.mounted;

        let blocks: Vec<BlockOut> = self
            .force
            .par_chunks_mut(BLOCK)
            .zip(self.torque.par_chunks_mut(BLOCK))
            .zip(
                hist.into_par_iter()
                    .zip(roll)
                    .zip(react)
                    .zip(whist)
                    .zip(wroll),
            )
            .enumerate()
            .map(
                |(b, ((force, torque), ((((hist, roll), react), whist), wroll)))| {
                    let mut out = BlockOut {
                        stats: StepStats::default(),
                        loads: if mounted {
                            vec![WallLoad::default(); nw]
                        } else {
                            Vec::new()
                        },
                    };
                    let st = &mut out.stats;
                    let (p0, w0) = (pb[b], wb[b]);
                    for k in 0..force.len() {
                        let i = b * BLOCK + k;
                        let mut f = V3::zeros();
                        let mut tq = V3::zeros();
                        if !alive[i] {
                            force[k] = f;
                            torque[k] = tq;
                            continue;
                        }
                        let (ri, mi, xi) = (radius[i], mass[i], pos[i]);
                        let mat_i = material[i] as usize;
                        for e in pairs.row(i) {
                            let j = pairs.partner[e] as usize;
                            let le = e - p0;
                            let h = &mut hist[le];
                            let dvec = per.delta(&xi, &pos[j]);
                            let (rj, mj) = (radius[j], mass[j]);
                            let radsum = ri + rj;
                            let r2 = dvec.norm_squared();
                            if r2 >= radsum * radsum && !h.touching() {
                                react[le] = Reaction::default();
                                continue;
                            }
                            let r = r2.sqrt();
                            let g = ContactGeometry {
                                normal: dvec * (1.0 / r),
                                delta: radsum - r,
                                r_eff: ri * rj / radsum,
                                m_eff: mi * mj / (mi + mj),
                            };
                            let kin = ContactKinematics {
                                v_rel: vel[i] - vel[j],
                                w_sum: omega[i] * ri + omega[j] * rj,
                                w_rel: omega[i] - omega[j],
                            };
                            let p = &pair_table[mat_i * nm + material[j] as usize];
                            let roll_h = roll.get_mut(le);
                            let Some(out) =
                                touch(model, p, &g, &kin, h, roll_h, dt, ri.min(rj), i, st)
                            else {
                                react[le] = Reaction::default();
                                continue;
                            };
                            let half_delta = 0.5 * g.delta;
                            f += out.force;
                            tq += out.torque_roll - out.n_cross_ft * (ri - half_delta);
                            react[le] = Reaction {
                                force: -out.force,
                                torque: -out.torque_roll - out.n_cross_ft * (rj - half_delta),
                            };
                        }
                        for e in wlinks.row(i) {
                            let w = wlinks.partner[e] as usize;
                            let le = e - w0;
                            let h = &mut whist[le];
                            let (shift, wvel, active) = wall_state[w];
                            if !active {
                                *h = History::default();
                                continue;
                            }
                            let (dist, normal) = walls[w].shape.distance(&xi, &shift);
                            // The wall is a partner of infinite radius and mass: R* = R_i, m* = m_i.
                            let g = ContactGeometry {
                                normal,
                                delta: ri - dist,
                                r_eff: ri,
                                m_eff: mi,
                            };
                            let kin = ContactKinematics {
                                v_rel: vel[i] - wvel,
                                w_sum: omega[i] * ri,
                                w_rel: omega[i],
                            };
                            let p = &wall_table[mat_i * nw + w];
                            let Some(c) =
                                touch(model, p, &g, &kin, h, wroll.get_mut(le), dt, ri, i, st)
                            else {
                                continue;
                            };
                            f += c.force;
                            tq += c.torque_roll - c.n_cross_ft * (ri - 0.5 * g.delta);
                            if mounted {
                                let l = &mut out.loads[w];
                                l.load -= c.force.z;
                                l.touching += 1;
                                l.max_overlap_ratio = l.max_overlap_ratio.max(g.delta / ri);
                            }
                        }
                        force[k] = f;
                        torque[k] = tq;
                    }
                    out
                },
            )
            .collect();
        // Block results in block order: the maximum is order-independent, the walls' loads are
        // summed in particle order whatever the thread count.
        let mut stats = StepStats::default();
        let mut loads = vec![WallLoad::default(); if mounted { nw } else { 0 }];
        for blk in &blocks {
            stats = StepStats::merge(stats, blk.stats);
            for (l, x) in loads.iter_mut().zip(&blk.loads) {
                l.load += x.load;
                l.touching += x.touching;
                l.max_overlap_ratio = l.max_overlap_ratio.max(x.max_overlap_ratio);
            }
        }

        // Gather the reactions in a fixed order, add gravity, and kick.
        let (reverse, reaction, gravity) = (
            &self.contacts.reverse,
            &self.contacts.reaction,
            self.gravity,
        );
        let half = if kick { 0.5 * dt } else { 0.0 };
        let (inv_m, inv_i) = (&self.inv_mass, &self.inv_inertia);
        // Gravity acts on each sphere's own mass (a clump member's, not its clump's).
        let own_mass = &self.mass;
        self.force
            .par_chunks_mut(BLOCK)
            .zip(self.torque.par_chunks_mut(BLOCK))
            .zip(self.vel.par_chunks_mut(BLOCK))
            .zip(self.omega.par_chunks_mut(BLOCK))
            .enumerate()
            .for_each(|(b, (((force, torque), vel), omega))| {
                for k in 0..force.len() {
                    let i = b * BLOCK + k;
                    if !alive[i] {
                        continue;
                    }
                    let mut f = force[k];
                    let mut tq = torque[k];
                    for e in reverse.row(i) {
                        let r = &reaction[reverse.partner[e] as usize];
                        f += r.force;
                        tq += r.torque;
                    }
                    f += gravity * own_mass[i];
                    force[k] = f;
                    torque[k] = tq;
                    if kick {
                        vel[k] += f * (half * inv_m[i]);
                        omega[k] += tq * (half * inv_i[i]);
                    }
                }
            });
        if !self.bodies.is_empty() {
            self.kick_bodies(kick);
        }
        if mounted {
            self.kick_mounts(&loads, kick);
        }
        self.last_stats = stats;
        if stats.max_overlap_ratio > self.max_overlap_fraction {
            return Err(self.blow_up(
                stats.worst,
                format!(
                    "overlap reached {:.3} of the smaller radius (limit {})",
                    stats.max_overlap_ratio, self.max_overlap_fraction
                ),
            ));
        }
        Ok(())
    }

    /// The mounts' closing half kick under the loads of this evaluation, and the jam events:
    /// a mounted wall off its stop is a jam in progress.
    fn kick_mounts(&mut self, loads: &[WallLoad], kick: bool) {
        let half = 0.5 * self.dt;
        for w in 0..self.walls.len() {
            let Some(mount) = self.walls[w].mount else {
                continue;
            };
            let l = loads[w];
            let m = &mut self.mounts[w];
            m.acceleration = mount.acceleration(l.load, m.lift, m.lift_velocity);
            if kick {
                m.lift_velocity += m.acceleration * half;
            }
            let lifted = m.lift > 0.0;
            let lift = m.lift;
            let open = self
                .jams
                .iter()
                .rposition(|e| e.wall == w && e.end.is_none());
            match (lifted, open) {
                (true, None) => self.jams.push(JamEvent {
                    wall: w,
                    start: self.time,
                    end: None,
                    position: (self.walls[w].shift(self.time)).into(),
                    max_lift: lift,
                    max_load: l.load,
                    max_particles: l.touching,
                    max_overlap_ratio: l.max_overlap_ratio,
                }),
                (true, Some(k)) => {
                    let e = &mut self.jams[k];
                    e.max_lift = e.max_lift.max(lift);
                    e.max_load = e.max_load.max(l.load);
                    e.max_particles = e.max_particles.max(l.touching);
                    e.max_overlap_ratio = e.max_overlap_ratio.max(l.max_overlap_ratio);
                }
                (false, Some(k)) => self.jams[k].end = Some(self.time),
                (false, None) => {}
            }
        }
    }

    /// The whole dynamic state, for a checkpoint ([`super::checkpoint`]).
    pub fn state(&self) -> EngineState {
        let c = &self.contacts;
        EngineState {
            time: self.time,
            step: self.step,
            pos: self.pos.clone(),
            vel: self.vel.clone(),
            omega: self.omega.clone(),
            force: self.force.clone(),
            torque: self.torque.clone(),
            alive: self.alive.clone(),
            bodies: self
                .bodies
                .iter()
                .map(|b| BodyState {
                    x: b.x,
                    v: b.v,
                    q: b.q,
                    l: b.l,
                    force: b.force,
                    torque: b.torque,
                    alive: b.alive,
                })
                .collect(),
            pairs: c.pairs.clone(),
            pair_hist: c.pair_hist.clone(),
            pair_roll: c.pair_roll.clone(),
            walls: c.walls.clone(),
            wall_hist: c.wall_hist.clone(),
            wall_roll: c.wall_roll.clone(),
            ref_pos: self.ref_pos.clone(),
            ref_wall_shift: self.ref_wall_shift.clone(),
            rebuilds: self.rebuilds,
            removed: self.removed,
            lost: self.lost,
            max_overlap_ratio: self.last_stats.max_overlap_ratio,
            worst: self.last_stats.worst,
            mounts: self.mounts.clone(),
            jams: self.jams.clone(),
        }
    }

    /// A simulation of `spec` continued from `state` (taken by [`Simulation::state`] of a
    /// simulation of the same spec): every later step is bitwise the one the original run takes.
    /// A state whose sizes do not fit the spec is refused.
    pub fn restore(spec: SimulationSpec, state: EngineState) -> Result<Self, EngineError> {
        let mut sim = Simulation::new(spec)?;
        let n = sim.len();
        let fits = state.pos.len() == n
            && [
                &state.vel,
                &state.omega,
                &state.force,
                &state.torque,
                &state.ref_pos,
            ]
            .iter()
            .all(|v| v.len() == n)
            && state.alive.len() == n
            && state.bodies.len() == sim.bodies.len()
            && state.mounts.len() == sim.walls.len()
            && state.ref_wall_shift.len() == sim.walls.len()
            && state.pairs.start.len() == n + 1
            && state.walls.start.len() == n + 1
            && state.pair_hist.len() == state.pairs.partner.len()
            && state.wall_hist.len() == state.walls.partner.len()
            && state.pairs.partner.iter().all(|&j| (j as usize) < n)
            && state
                .walls
                .partner
                .iter()
                .all(|&w| (w as usize) < sim.walls.len())
            && (state.pair_roll.is_empty() || state.pair_roll.len() == state.pair_hist.len())
            && (state.wall_roll.is_empty() || state.wall_roll.len() == state.wall_hist.len());
        if !fits {
            return Err(EngineError::Invalid(format!(
                "the checkpoint does not fit this simulation ({} particles, {} walls, {} clumps \
                 saved; {n}, {}, {} specified): it was written for another run",
                state.pos.len(),
                state.mounts.len(),
                state.bodies.len(),
                sim.walls.len(),
                sim.bodies.len()
            )));
        }
        for (b, s) in sim.bodies.iter_mut().zip(state.bodies) {
            b.x = s.x;
            b.v = s.v;
            b.q = s.q;
            b.l = s.l;
            b.force = s.force;
            b.torque = s.torque;
            b.alive = s.alive;
        }
        sim.time = state.time;
        sim.step = state.step;
        sim.pos = state.pos;
        sim.vel = state.vel;
        sim.omega = state.omega;
        sim.force = state.force;
        sim.torque = state.torque;
        sim.alive = state.alive;
        let reverse = state.pairs.transpose(n);
        let reaction = vec![Reaction::default(); state.pairs.partner.len()];
        sim.contacts = Contacts {
            pairs: state.pairs,
            pair_hist: state.pair_hist,
            pair_roll: state.pair_roll,
            reaction,
            reverse,
            walls: state.walls,
            wall_hist: state.wall_hist,
            wall_roll: state.wall_roll,
        };
        sim.ref_pos = state.ref_pos;
        sim.ref_wall_shift = state.ref_wall_shift;
        sim.rebuilds = state.rebuilds;
        sim.removed = state.removed;
        sim.lost = state.lost;
        sim.last_stats = StepStats {
            max_overlap_ratio: state.max_overlap_ratio,
            worst: state.worst,
        };
        sim.mounts = state.mounts;
        sim.jams = state.jams;
        Ok(sim)
    }

    /// Sets a particle's velocity [m/s] (prescribed motion between steps, e.g. a test rig).
    /// For a clump member, sets its clump's centre-of-mass velocity (the spin is kept).
    pub fn set_velocity(&mut self, i: usize, v: V3) {
        match self.body_of[i] {
            NO_BODY => self.vel[i] = v,
            b => {
                let body = &mut self.bodies[b as usize];
                body.v = v;
                let w = body.omega();
                for (k, &m) in body.members.iter().enumerate() {
                    self.vel[m as usize] = body.v + w.cross(&body.arm(k));
                }
            }
        }
    }

    // ---- read access -------------------------------------------------------------------

    /// Current time [s].
    pub fn time(&self) -> f64 {
        self.time
    }
    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }
    /// Time step [s].
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// Verlet skin [m].
    pub fn skin(&self) -> f64 {
        self.skin
    }
    /// Smallest Rayleigh time among the particles [s].
    pub fn rayleigh_time_min(&self) -> f64 {
        self.rayleigh_min
    }
    /// Number of particles, removed ones included.
    pub fn len(&self) -> usize {
        self.pos.len()
    }
    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }
    /// Positions [m] (periodic axes wrapped into the box).
    pub fn positions(&self) -> &[V3] {
        &self.pos
    }
    /// Velocities [m/s].
    pub fn velocities(&self) -> &[V3] {
        &self.vel
    }
    /// Angular velocities [rad/s].
    pub fn angular_velocities(&self) -> &[V3] {
        &self.omega
    }
    /// Radii [m].
    pub fn radii(&self) -> &[f64] {
        &self.radius
    }
    /// Masses [kg].
    pub fn masses(&self) -> &[f64] {
        &self.mass
    }
    /// Material index per particle.
    pub fn material_of(&self, i: usize) -> usize {
        self.material[i] as usize
    }
    /// Materials.
    pub fn materials(&self) -> &[Material] {
        &self.materials
    }
    /// Whether particle i is still in the simulation.
    pub fn alive(&self) -> &[bool] {
        &self.alive
    }
    /// Total forces [N] of the last evaluation.
    pub fn forces(&self) -> &[V3] {
        &self.force
    }
    /// Walls.
    pub fn walls(&self) -> &[Wall] {
        &self.walls
    }
    /// The domain.
    pub fn domain(&self) -> &Domain {
        &self.domain
    }
    /// Particles removed below the removal floor.
    pub fn removed(&self) -> usize {
        self.removed
    }
    /// Particles lost through an open face of the domain.
    pub fn lost(&self) -> usize {
        self.lost
    }
    /// The rigid clumps as lists of member indices.
    pub fn clumps(&self) -> Vec<Vec<usize>> {
        self.bodies
            .iter()
            .map(|b| b.members.iter().map(|&m| m as usize).collect())
            .collect()
    }
    /// Clump index of particle i, if it belongs to one.
    pub fn clump_of(&self, i: usize) -> Option<usize> {
        (self.body_of[i] != NO_BODY).then_some(self.body_of[i] as usize)
    }
    /// Neighbour-list builds so far.
    pub fn rebuilds(&self) -> u64 {
        self.rebuilds
    }
    /// Largest overlap over the smaller diameter at the last force evaluation [-].
    pub fn max_overlap_over_diameter(&self) -> f64 {
        0.5 * self.last_stats.max_overlap_ratio
    }
    /// Number of established particle–particle and particle–wall contacts.
    pub fn contact_counts(&self) -> (usize, usize) {
        (
            self.contacts
                .pair_hist
                .iter()
                .filter(|h| h.touching())
                .count(),
            self.contacts
                .wall_hist
                .iter()
                .filter(|h| h.touching())
                .count(),
        )
    }
    /// Established particle–particle contacts as (i, j) index pairs, i < j.
    pub fn contact_pairs(&self) -> Vec<(usize, usize)> {
        let c = &self.contacts;
        let mut out = Vec::new();
        for i in 0..self.len() {
            for e in c.pairs.row(i) {
                if c.pair_hist[e].touching() {
                    out.push((i, c.pairs.partner[e] as usize));
                }
            }
        }
        out
    }
    /// Minimum-image separation of two positions.
    pub fn separation(&self, a: &V3, b: &V3) -> V3 {
        self.per.delta(a, b)
    }
    /// Energies of the live particles (summed in index order).
    pub fn energies(&self) -> Energies {
        let mut e = Energies::default();
        for i in 0..self.len() {
            if self.alive[i] {
                let m = self.mass[i];
                e.kinetic_translational += 0.5 * m * self.vel[i].norm_squared();
                e.kinetic_rotational += 0.5 * self.sphere_inertia(i) * self.omega[i].norm_squared();
                e.potential_gravity -= m * self.gravity.dot(&self.pos[i]);
            }
        }
        e
    }
    /// A sphere's own moment of inertia (2/5 m r²). Summed with the members' orbital terms over a
    /// clump, it gives the clump's energy and angular momentum (see [`super::clump`]).
    fn sphere_inertia(&self, i: usize) -> f64 {
        if self.body_of[i] == NO_BODY {
            1.0 / self.inv_inertia[i]
        } else {
            0.4 * self.mass[i] * self.radius[i] * self.radius[i]
        }
    }
    /// Total linear momentum of the live particles [kg·m/s].
    pub fn momentum(&self) -> V3 {
        let mut p = V3::zeros();
        for i in 0..self.len() {
            if self.alive[i] {
                p += self.vel[i] * self.mass[i];
            }
        }
        p
    }
    /// Total angular momentum about the origin [kg·m²/s] (meaningful without periodic wrap).
    pub fn angular_momentum(&self) -> V3 {
        let mut l = V3::zeros();
        for i in 0..self.len() {
            if self.alive[i] {
                l += self.pos[i].cross(&self.vel[i]) * self.mass[i]
                    + self.omega[i] * self.sphere_inertia(i);
            }
        }
        l
    }
    /// Approximate heap bytes held by the engine's per-particle and per-contact arrays.
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        let n = self.len();
        let c = &self.contacts;
        // pos, vel, omega, force, torque, ref_pos; radius, mass, inverse mass and inertia.
        let per_particle =
            6 * size_of::<V3>() + 4 * size_of::<f64>() + size_of::<u16>() + size_of::<bool>();
        let csr = |x: &Csr| (x.start.capacity() + x.partner.capacity()) * 4;
        n * per_particle
            + csr(&c.pairs)
            + csr(&c.reverse)
            + csr(&c.walls)
            + c.pair_hist.capacity() * size_of::<History>()
            + c.pair_roll.capacity() * 24
            + c.reaction.capacity() * size_of::<Reaction>()
            + c.wall_hist.capacity() * size_of::<History>()
            + c.wall_roll.capacity() * 24
            + self.body_of.capacity() * size_of::<u32>()
            + self.contact_mass.as_ref().map_or(0, |m| m.capacity() * 8)
            + self
                .bodies
                .iter()
                .map(|b| {
                    size_of::<Body>()
                        + b.members.capacity() * size_of::<u32>()
                        + b.offsets.capacity() * size_of::<V3>()
                })
                .sum::<usize>()
    }
    /// Listed neighbour pairs (within contact distance + skin).
    pub fn neighbor_pairs(&self) -> usize {
        self.contacts.pairs.partner.len()
    }
}
