//! The force pass: every listed contact of every particle through one routine ([`touch`]) for
//! pairs and walls, in parallel over blocks of particles, then the gather of the reactions in
//! a fixed order, gravity and the closing half kick (see the determinism note in the module
//! above).

use rayon::prelude::*;

use super::super::V3;
use super::super::contact::{self, ContactGeometry, ContactKinematics, ContactModel, History};
use super::super::material::PairParams;
use super::super::neighbor::split_by;
use super::{BLOCK, EngineError, Reaction, Simulation, StepStats, WallLoad};

/// What one block of particles reports from the force pass.
struct BlockOut {
    stats: StepStats,
    /// Per wall, only when a wall has a mount.
    loads: Vec<WallLoad>,
}

/// A listed pair that may be in contact: its entry and separation (pass 1 of the pair loop).
#[derive(Clone, Copy, Default)]
struct Near {
    e: u32,
    dvec: V3,
    r2: f64,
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

impl Simulation {
    /// Computes all contact forces and torques plus gravity at the current state; with
    /// `kick`, also applies the closing half kick of velocity Verlet (fused with the gather so the
    /// particle arrays are traversed once).
    pub(super) fn compute_forces(&mut self, kick: bool) -> Result<(), EngineError> {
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
                    let mut near: Vec<Near> = Vec::new();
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
                        // Pass 1, without a data-dependent branch: the row's pairs that are
                        // in contact or were (a JKR contact survives in tension), with their
                        // separation. Pass 2 runs the contact law on those only, in row order,
                        // so every sum is as it would be in one pass.
                        let row = pairs.row(i);
                        if near.len() < row.len() {
                            near.resize(row.len(), Near::default());
                        }
                        let mut nn = 0;
                        for e in row {
                            let j = pairs.partner[e] as usize;
                            let dvec = per.delta(&xi, &pos[j]);
                            let radsum = ri + radius[j];
                            let r2 = dvec.norm_squared();
                            near[nn] = Near {
                                e: e as u32,
                                dvec,
                                r2,
                            };
                            nn += ((r2 < radsum * radsum) | hist[e - p0].touching()) as usize;
                        }
                        for c in &near[..nn] {
                            let e = c.e as usize;
                            let j = pairs.partner[e] as usize;
                            let le = e - p0;
                            let h = &mut hist[le];
                            let dvec = c.dvec;
                            let (rj, mj) = (radius[j], mass[j]);
                            let radsum = ri + rj;
                            let r = c.r2.sqrt();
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
}
