//! Velocity Verlet (as LAMMPS `fix nve/sphere`): the half kicks and the drift of the spheres,
//! of the rigid clumps and of the walls' mounts, the periodic wrap, and the jam events.

use rayon::prelude::*;

use super::super::V3;
use super::super::neighbor::Periodicity;
use super::super::walls::JamEvent;
use super::{BLOCK, Domain, EngineError, NO_BODY, Simulation, WallLoad};

/// Brings a position back into the box along its periodic axes (the one periodic wrap).
#[inline(always)]
fn wrap(per: &Periodicity, dom: &Domain, p: &mut V3) {
    for a in 0..3 {
        if per.periodic[a] {
            if p[a] >= dom.max[a] {
                p[a] -= per.length[a];
            } else if p[a] < dom.min[a] {
                p[a] += per.length[a];
            }
        }
    }
}

/// Whether a position lies beyond one of the box's open (non-periodic) faces.
#[inline(always)]
fn outside(per: &Periodicity, dom: &Domain, p: &V3) -> bool {
    (0..3).any(|a| !per.periodic[a] && (p[a] < dom.min[a] || p[a] > dom.max[a]))
}

impl Simulation {
    pub(super) fn kick_and_drift(&mut self) -> Result<bool, EngineError> {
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
                    wrap(per, dom, p);
                    if outside(per, dom, p) {
                        alive[k] = false;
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
            wrap(&per, dom, &mut body.x);
            let w = body.omega();
            let mut lost = false;
            for (k, &m) in body.members.iter().enumerate() {
                let i = m as usize;
                let arm = body.arm(k);
                let mut p = body.x + arm;
                wrap(&per, dom, &mut p);
                let r_half = 0.5 * self.radius[i];
                let moved = per.delta(&p, &self.pos[i]).norm();
                if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) || moved > r_half {
                    bad = Some((i, moved));
                    break;
                }
                lost |= outside(&per, dom, &p);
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
    pub(super) fn kick_bodies(&mut self, kick: bool) {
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

    pub(super) fn walls_moved_past_skin(&self) -> bool {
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

    /// The mounts' closing half kick under the loads of this evaluation, and the jam events:
    /// a mounted wall off its stop is a jam in progress.
    pub(super) fn kick_mounts(&mut self, loads: &[WallLoad], kick: bool) {
        let half = 0.5 * self.dt;
        // `loads` has one entry per wall.
        for (w, &l) in loads.iter().enumerate() {
            let Some(mount) = self.walls[w].mount else {
                continue;
            };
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
}
