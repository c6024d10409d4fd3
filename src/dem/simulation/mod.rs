//! The simulation: its state and the time step, read as the algorithm.
//!
//! One [`Simulation::step`] is velocity Verlet: half kick and drift ([`integrate`]), a
//! neighbour rebuild when some particle or wall has used up half the skin ([`neighbors`]), the
//! contact forces at the new positions and the closing half kick ([`forces`]). What a
//! simulation is made of and how it is validated is in [`spec`].
//!
//! **Determinism.** Every floating-point sum has a fixed order that depends on the particles'
//! slots and the pair indices only, never on the thread count (the slots follow a space-filling
//! curve and are renewed at fixed steps, [`order`]): the force loop runs over blocks of particles in
//! parallel, each particle sums its own row of the half neighbour list (and its walls) in row
//! order and writes the reaction on its partner into that pair's slot; a second parallel pass
//! adds, for each particle, the reactions stored for it, in increasing pair order (the transposed
//! index). The only cross-thread reductions are maxima, which are order-independent.

mod forces;
mod integrate;
mod neighbors;
mod order;
mod spec;

pub use order::SORT_INTERVAL;
pub use spec::{
    AUTO_RAYLEIGH_FRACTION, Domain, Energies, EngineError, MAX_RAYLEIGH_FRACTION, ParticleInit,
    SimulationSpec, TimeStep, rayleigh_time,
};

use std::sync::OnceLock;

use super::V3;
use super::checkpoint::{BodyState, EngineState};
use super::clump::Body;
use super::contact::{ContactModel, History};
use super::material::{Material, PairParams};
use super::neighbor::{Csr, Periodicity};
use super::walls::{JamEvent, MountState, Wall};

/// Whether `ids` holds every index below `n` once.
fn is_permutation(ids: &[u32], n: usize) -> bool {
    let mut seen = vec![false; n];
    ids.len() == n
        && ids
            .iter()
            .all(|&i| (i as usize) < n && !std::mem::replace(&mut seen[i as usize], true))
}

/// Particles per parallel work item. Results do not depend on it.
const BLOCK: usize = 256;
/// `body_of` value of a particle that belongs to no clump.
const NO_BODY: u32 = u32::MAX;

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

    /// The id (index in the spec) of the particle in each slot (see [`order`]).
    id_of: Vec<u32>,
    /// Whether every slot holds the particle of the same id (the accessors then lend the
    /// storage itself).
    in_id_order: bool,
    /// Step of the last renumbering.
    sorted_at: u64,
    /// Id-ordered copies for the accessors.
    by_id: order::ById,
}

impl Simulation {
    /// Advances one time step (velocity Verlet, as LAMMPS `fix nve/sphere`): half kick, drift,
    /// neighbour rebuild if needed, forces at the new positions, half kick.
    pub fn step(&mut self) -> Result<(), EngineError> {
        self.by_id.state_changed();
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

    /// The blow-up error of the particle in `slot`.
    fn blow_up(&self, slot: usize, what: String) -> EngineError {
        EngineError::BlowUp {
            step: self.step,
            time: self.time,
            particle: self.id(slot),
            what,
            dt: self.dt,
            suggest: 0.5 * self.dt.min(AUTO_RAYLEIGH_FRACTION * self.rayleigh_min),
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
            id_of: self.id_of.clone(),
            sorted_at: self.sorted_at,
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
            && is_permutation(&state.id_of, n)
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
            // Rolling history is stored exactly when the spec has rolling friction.
            && state.pair_roll.len() == if sim.rolling { state.pair_hist.len() } else { 0 }
            && state.wall_roll.len() == if sim.rolling { state.wall_hist.len() } else { 0 };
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
        // The static arrays into the saved slots: from the order `new` chose to the saved one.
        let from: Vec<u32> = state
            .id_of
            .iter()
            .map(|&id| sim.slot(id as usize) as u32)
            .collect();
        sim.apply_order(&from);
        sim.sorted_at = state.sorted_at;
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
    pub fn set_velocity(&mut self, id: usize, v: V3) {
        self.by_id.state_changed();
        let i = self.slot(id);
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
    /// `v` (a per-slot array) in id order, from `cache` (filled on first use).
    fn in_ids<'a, T: Copy>(&'a self, v: &'a [T], cache: &'a OnceLock<Vec<T>>) -> &'a [T] {
        if self.in_id_order {
            v
        } else {
            cache.get_or_init(|| order::by_id(v, &self.id_of))
        }
    }
    /// Positions [m] (periodic axes wrapped into the box), by particle id (the index in the
    /// spec's list), as every accessor.
    pub fn positions(&self) -> &[V3] {
        self.in_ids(&self.pos, &self.by_id.pos)
    }
    /// Velocities [m/s].
    pub fn velocities(&self) -> &[V3] {
        self.in_ids(&self.vel, &self.by_id.vel)
    }
    /// Angular velocities [rad/s].
    pub fn angular_velocities(&self) -> &[V3] {
        self.in_ids(&self.omega, &self.by_id.omega)
    }
    /// Radii [m].
    pub fn radii(&self) -> &[f64] {
        self.in_ids(&self.radius, &self.by_id.radius)
    }
    /// Masses [kg].
    pub fn masses(&self) -> &[f64] {
        self.in_ids(&self.mass, &self.by_id.mass)
    }
    /// Material index of particle `id`.
    pub fn material_of(&self, id: usize) -> usize {
        self.material[self.slot(id)] as usize
    }
    /// Materials.
    pub fn materials(&self) -> &[Material] {
        &self.materials
    }
    /// Whether each particle is still in the simulation.
    pub fn alive(&self) -> &[bool] {
        self.in_ids(&self.alive, &self.by_id.alive)
    }
    /// Total forces [N] of the last evaluation.
    pub fn forces(&self) -> &[V3] {
        self.in_ids(&self.force, &self.by_id.force)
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
    /// The rigid clumps as lists of member ids, in the spec's order.
    pub fn clumps(&self) -> Vec<Vec<usize>> {
        self.bodies
            .iter()
            .map(|b| b.members.iter().map(|&m| self.id(m as usize)).collect())
            .collect()
    }
    /// Clump index of particle `id`, if it belongs to one.
    pub fn clump_of(&self, id: usize) -> Option<usize> {
        let b = self.body_of[self.slot(id)];
        (b != NO_BODY).then_some(b as usize)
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
    /// Established particle–particle contacts as (i, j) id pairs, i < j, sorted.
    pub fn contact_pairs(&self) -> Vec<(usize, usize)> {
        let c = &self.contacts;
        let mut out = Vec::new();
        for i in 0..self.len() {
            for e in c.pairs.row(i) {
                if c.pair_hist[e].touching() {
                    let (a, b) = (self.id(i), self.id(c.pairs.partner[e] as usize));
                    out.push((a.min(b), a.max(b)));
                }
            }
        }
        out.sort_unstable();
        out
    }
    /// Minimum-image separation of two positions.
    pub fn separation(&self, a: &V3, b: &V3) -> V3 {
        self.per.delta(a, b)
    }
    /// Energies of the live particles (summed in slot order).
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
            + self.id_of.capacity() * size_of::<u32>()
            + self.by_id.bytes()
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
