//! Storage order: the particles are kept in memory in the order of a space-filling curve, so
//! that a particle's neighbours lie near it in every per-particle array.
//!
//! A particle's *id* is its index in the [`SimulationSpec`](super::SimulationSpec)'s list, and
//! every public accessor speaks ids. Inside the engine each particle has a *slot*, its index in
//! the engine's arrays, and the slots follow the Morton (Z-order) curve over cells of the
//! interaction range: the force loop's partners are then in nearby cache lines. The pair list,
//! the contact history and the reductions are all in slot order, so the order of every
//! floating-point sum, and with it every trajectory's rounding, depends on the slots; it depends
//! on nothing else (no thread count, no timing), so runs stay bitwise reproducible.
//!
//! **Why.** Measured in session 23 (BENCHMARKS.md) on the benchmark bed at N = 100,000 with the
//! rows in a random order, in the order of a larger bed's lattice pour and along this curve:
//! 0.8–1.0, 2.0–2.4 and 2.3–2.6 M particle-steps/s on one thread. A bed that flows mixes its
//! particles, so the order is renewed at a neighbour rebuild once [`SORT_INTERVAL`] steps have
//! passed since the last one (as LAMMPS' `atom_modify sort` does every 1,000 steps).
//!
//! **The contact history survives a renumbering.** The half list keeps a pair (i, j) in row
//! min(i, j), so a renumbering can swap the two ends of a listed pair. The rebuild finds each new
//! pair's old entry through the old slots; when the ends are swapped, the tangential
//! displacement ξ_t (i's displacement relative to j) changes sign, and the contact radius and the
//! rolling displacement (whose sliding velocity −R*(ω_i − ω_j) × n is the same from either end,
//! n changing sign with ω_i − ω_j) are kept. The contact law is then exactly antisymmetric: the
//! force on the row particle is bitwise the negative of what it was on its partner
//! (the tests below: the law itself, and a sliding, rolling pair against its swapped twin).

use std::sync::OnceLock;

use super::super::V3;
use super::{NO_BODY, Simulation};

/// Steps between two renumberings at least (the next one happens at the first rebuild after).
pub const SORT_INTERVAL: u64 = 1000;

/// Spreads the low 21 bits of `v` to every third bit (the Morton code's interleave).
#[inline]
fn spread3(v: u64) -> u64 {
    let mut x = v & 0x1f_ffff;
    x = (x | (x << 32)) & 0x001f_0000_0000_ffff;
    x = (x | (x << 16)) & 0x001f_0000_ff00_00ff;
    x = (x | (x << 8)) & 0x100f_00f0_0f00_f00f;
    x = (x | (x << 4)) & 0x10c3_0c30_c30c_30c3;
    x = (x | (x << 2)) & 0x1249_2492_4924_9249;
    x
}

/// The Morton code of cell coordinates (x in the lowest bit of each triple).
#[inline]
fn morton(c: [u64; 3]) -> u64 {
    spread3(c[0]) | (spread3(c[1]) << 1) | (spread3(c[2]) << 2)
}

/// The slots in their new order: live particles along the Morton curve over cubic cells of side
/// `cell` spanning their bounding box, ties (particles of one cell) in slot order, then the
/// removed particles in slot order. `from[s]` is the current slot of the particle that goes to
/// slot s.
pub fn spatial_order(pos: &[V3], alive: &[bool], cell: f64) -> Vec<u32> {
    let lo = pos
        .iter()
        .zip(alive)
        .filter(|(_, a)| **a)
        .fold(V3::repeat(f64::INFINITY), |lo, (p, _)| lo.inf(p));
    let inv = 1.0 / cell;
    let key = |s: usize| -> u64 {
        if !alive[s] {
            return u64::MAX;
        }
        let c = [0, 1, 2].map(|k| (((pos[s][k] - lo[k]) * inv) as u64).min(0x1f_ffff));
        morton(c)
    };
    let mut keyed: Vec<(u64, u32)> = (0..pos.len()).map(|s| (key(s), s as u32)).collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, s)| s).collect()
}

/// `out[s] = v[from[s]]`.
fn gather<T: Copy>(v: &[T], from: &[u32]) -> Vec<T> {
    from.iter().map(|&s| v[s as usize]).collect()
}

/// Copies of the particle arrays in id order, made when an accessor first asks after the state
/// changed (the storage is in slot order). The static ones (radius, mass) and the slot of each
/// id are kept until the next renumbering; the dynamic ones are dropped at every step.
#[derive(Debug, Default)]
pub(super) struct ById {
    pub pos: OnceLock<Vec<V3>>,
    pub vel: OnceLock<Vec<V3>>,
    pub omega: OnceLock<Vec<V3>>,
    pub force: OnceLock<Vec<V3>>,
    pub alive: OnceLock<Vec<bool>>,
    pub radius: OnceLock<Vec<f64>>,
    pub mass: OnceLock<Vec<f64>>,
    /// The slot of each id (the inverse of `Simulation::id_of`).
    pub slot_of: OnceLock<Vec<u32>>,
}

impl ById {
    /// Drops the copies of what a step changes.
    pub fn state_changed(&mut self) {
        for c in [
            &mut self.pos,
            &mut self.vel,
            &mut self.omega,
            &mut self.force,
        ] {
            c.take();
        }
        self.alive.take();
    }

    /// Drops every copy (the slots moved).
    pub fn order_changed(&mut self) {
        self.state_changed();
        self.radius.take();
        self.mass.take();
        self.slot_of.take();
    }

    /// Heap bytes of the copies held now.
    pub fn bytes(&self) -> usize {
        let v3 = |c: &OnceLock<Vec<V3>>| c.get().map_or(0, |v| v.capacity() * 24);
        let f = |c: &OnceLock<Vec<f64>>| c.get().map_or(0, |v| v.capacity() * 8);
        v3(&self.pos)
            + v3(&self.vel)
            + v3(&self.omega)
            + v3(&self.force)
            + self.alive.get().map_or(0, |v| v.capacity())
            + f(&self.radius)
            + f(&self.mass)
            + self.slot_of.get().map_or(0, |v| v.capacity() * 4)
    }
}

/// `v` in id order: `out[id] = v[slot of id]`.
pub(super) fn by_id<T: Copy>(v: &[T], id_of: &[u32]) -> Vec<T> {
    let mut out = v.to_vec();
    for (s, &id) in id_of.iter().enumerate() {
        out[id as usize] = v[s];
    }
    out
}

impl Simulation {
    /// Whether the storage is renumbered at the next rebuild: at the first one, and at the first
    /// one [`SORT_INTERVAL`] steps after the last renumbering.
    pub(super) fn sort_due(&self) -> bool {
        self.rebuilds == 0 || self.step >= self.sorted_at + SORT_INTERVAL
    }

    /// Moves every particle to the slot `from` gives it (see [`spatial_order`]): the particle
    /// arrays, the ids, the clumps' member slots and the reference positions. The contact lists
    /// are left in the old slots: the rebuild that follows reads them through `from`.
    pub(super) fn apply_order(&mut self, from: &[u32]) {
        let n = self.pos.len();
        debug_assert_eq!(from.len(), n);
        self.radius = gather(&self.radius, from);
        self.mass = gather(&self.mass, from);
        if let Some(m) = &self.contact_mass {
            self.contact_mass = Some(gather(m, from));
        }
        self.inv_mass = gather(&self.inv_mass, from);
        self.inv_inertia = gather(&self.inv_inertia, from);
        self.material = gather(&self.material, from);
        self.pos = gather(&self.pos, from);
        self.vel = gather(&self.vel, from);
        self.omega = gather(&self.omega, from);
        self.force = gather(&self.force, from);
        self.torque = gather(&self.torque, from);
        self.alive = gather(&self.alive, from);
        self.body_of = gather(&self.body_of, from);
        if self.ref_pos.len() == n {
            self.ref_pos = gather(&self.ref_pos, from);
        }
        self.id_of = gather(&self.id_of, from);
        if !self.bodies.is_empty() {
            let mut to = vec![0u32; n];
            for (s, &o) in from.iter().enumerate() {
                to[o as usize] = s as u32;
            }
            for b in &mut self.bodies {
                for m in &mut b.members {
                    *m = to[*m as usize];
                }
            }
            debug_assert!(
                self.body_of
                    .iter()
                    .all(|&b| b == NO_BODY || (b as usize) < n)
            );
        }
        self.in_id_order = self
            .id_of
            .iter()
            .enumerate()
            .all(|(s, &id)| id as usize == s);
        self.by_id.order_changed();
        self.sorted_at = self.step;
    }

    /// The slot of particle `id`.
    #[inline]
    pub(super) fn slot(&self, id: usize) -> usize {
        if self.in_id_order {
            return id;
        }
        self.by_id.slot_of.get_or_init(|| {
            let mut s = vec![0u32; self.id_of.len()];
            for (slot, &id) in self.id_of.iter().enumerate() {
                s[id as usize] = slot as u32;
            }
            s
        })[id] as usize
    }

    /// The id of the particle in `slot`.
    #[inline]
    pub(super) fn id(&self, slot: usize) -> usize {
        self.id_of[slot] as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn morton_interleaves_the_axes() {
        assert_eq!(morton([1, 0, 0]), 0b001);
        assert_eq!(morton([0, 1, 0]), 0b010);
        assert_eq!(morton([0, 0, 1]), 0b100);
        assert_eq!(morton([3, 0, 0]), 0b1001);
        assert_eq!(morton([0x1f_ffff, 0, 0]), 0x1249_2492_4924_9249);
        assert_eq!(
            morton([0x1f_ffff; 3]),
            0x7fff_ffff_ffff_ffff,
            "63 bits, no overlap between axes"
        );
    }

    #[test]
    fn the_order_follows_the_curve_and_puts_the_removed_last() {
        // Cells of 1: four particles at the corners of a square, one removed.
        let pos = [
            V3::new(1.5, 1.5, 0.0),
            V3::new(0.5, 0.5, 0.0),
            V3::new(1.5, 0.5, 0.0),
            V3::new(0.5, 1.5, 0.0),
            V3::new(0.7, 0.6, 0.0),
        ];
        let alive = [true, true, true, true, false];
        // Z-order: (0,0), (1,0), (0,1), (1,1); the removed one last.
        assert_eq!(spatial_order(&pos, &alive, 1.0), vec![1, 2, 3, 0, 4]);
        // Two particles of one cell keep their slot order.
        let pos = [V3::new(0.2, 0.0, 0.0), V3::new(0.1, 0.0, 0.0)];
        assert_eq!(spatial_order(&pos, &[true, true], 1.0), vec![0, 1]);
    }

    use crate::dem::{
        ContactModel, Domain, Material, ParticleInit, Placement, SimulationSpec, TimeStep, Wall,
        WallShape, generate_block,
    };

    /// Cohesive Ti-6Al-4V with rolling resistance, the engine's default contact law.
    fn spec(
        particles: Vec<ParticleInit>,
        walls: Vec<Wall>,
        gravity: f64,
        periodic: bool,
    ) -> SimulationSpec {
        let mut ti = Material::ti64(1.0e-4);
        ti.rolling_friction = 0.1;
        SimulationSpec {
            materials: vec![ti],
            overrides: vec![],
            contact: ContactModel::default(),
            gravity: V3::new(0.0, 0.0, -gravity),
            domain: Domain {
                min: V3::zeros(),
                max: if periodic {
                    V3::new(6.0e-4, 6.0e-4, 2.0e-3)
                } else {
                    V3::new(1.0e-3, 1.0e-3, 2.0e-3)
                },
                periodic: [periodic, periodic, false],
            },
            particles,
            walls,
            remove_below: None,
            time_step: TimeStep::Auto { fraction: 0.2 },
            skin: None,
            max_overlap_fraction: 0.2,
            allow_initial_overlap: true,
            clumps: vec![],
        }
    }

    /// The state of a simulation by particle id, bit for bit.
    fn by_ids(s: &Simulation) -> Vec<[u64; 9]> {
        (0..s.len())
            .map(|i| {
                let (x, v, w) = (
                    s.positions()[i],
                    s.velocities()[i],
                    s.angular_velocities()[i],
                );
                [x.x, x.y, x.z, v.x, v.y, v.z, w.x, w.y, w.z].map(f64::to_bits)
            })
            .collect()
    }

    #[test]
    fn the_contact_law_is_antisymmetric_when_the_ends_swap() {
        // Seen from j: n, v_rel and ω_i − ω_j change sign, R_i ω_i + R_j ω_j does not; with ξ_t
        // reversed and the rolling displacement kept, the force on j is minus the force on i,
        // the rolling torque changes sign and n × F_t does not, exactly. Two regimes: springs
        // (slow) and sliders at their Coulomb limits (fast).
        use crate::dem::contact::{ContactGeometry, ContactKinematics, History, evaluate};
        use crate::dem::material::PairParams;
        let p = PairParams::from_values(5.6e6, 2.1e6, 0.3, 0.5, 0.1, 1e-4);
        let model = ContactModel::default();
        let n = V3::new(0.6, 0.0, 0.8);
        let (t1, t2) = (V3::new(0.8, 0.0, -0.6), V3::y());
        let g = ContactGeometry {
            normal: n,
            delta: 1e-8,
            r_eff: 1.5e-5,
            m_eff: 2.5e-10,
        };
        for (speed, spin) in [(1e-6, 1e-2), (1e-2, 50.0)] {
            let k = ContactKinematics {
                v_rel: (t1 * 0.3 + t2 - n * 0.2) * speed,
                w_sum: (t2 + n * 0.5) * spin,
                w_rel: (t1 - t2 * 0.4) * spin,
            };
            let swapped = ContactKinematics {
                v_rel: -k.v_rel,
                w_sum: k.w_sum,
                w_rel: -k.w_rel,
            };
            let g_swapped = ContactGeometry { normal: -n, ..g };
            let xi: [f64; 3] = ((t1 * 2.0 + t2) * 1e-9).into();
            let roll: [f64; 3] = ((t1 - t2) * 5e-10).into();
            let h = History {
                sqrt_a: 7e-4,
                xi_t: xi,
            };
            let (mut h_i, mut roll_i) = (h, roll);
            let (mut h_j, mut roll_j) = (
                History {
                    xi_t: xi.map(|x| -x),
                    ..h
                },
                roll,
            );
            let on_i = evaluate(&model, &p, &g, &k, &mut h_i, Some(&mut roll_i), 1e-7);
            let on_j = evaluate(
                &model,
                &p,
                &g_swapped,
                &swapped,
                &mut h_j,
                Some(&mut roll_j),
                1e-7,
            );
            assert_eq!(on_j.force, -on_i.force);
            assert_eq!(on_j.torque_roll, -on_i.torque_roll);
            assert_eq!(on_j.n_cross_ft, on_i.n_cross_ft);
            assert_eq!(h_j.xi_t, h_i.xi_t.map(|x| -x));
            assert_eq!((h_j.sqrt_a, roll_j), (h_i.sqrt_a, roll_i));
            if speed < 1e-3 {
                // The test can tell: with the rolling displacement reversed as well, the rolling
                // torque is another.
                let mut h_x = History {
                    xi_t: xi.map(|x| -x),
                    ..h
                };
                let mut roll_x = roll.map(|x| -x);
                let wrong = evaluate(
                    &model,
                    &p,
                    &g_swapped,
                    &swapped,
                    &mut h_x,
                    Some(&mut roll_x),
                    1e-7,
                );
                assert!(
                    (wrong.torque_roll + on_i.torque_roll).norm() > 0.1 * on_i.torque_roll.norm()
                );
            }
        }
    }

    #[test]
    fn swapping_the_ends_of_a_sliding_rolling_contact_changes_no_bit() {
        // Two cohesive spheres in contact, sliding past each other and spinning, no gravity:
        // after 300 steps the tangential and rolling springs are loaded. One twin is then
        // renumbered so that the pair's ends swap (its history moves to the other end's row,
        // ξ_t reversed), the other rebuilt in place. With one contact every sum has one term,
        // and the contact law is exactly antisymmetric, so the twins stay bitwise equal.
        let r = 3.0e-5;
        let p = |x: f64, vy: f64, wz: f64| ParticleInit {
            material: 0,
            radius: r,
            position: V3::new(x, 5.0e-4, 1.0e-3),
            velocity: V3::new(0.0, vy, 0.0),
            angular_velocity: V3::new(0.0, 0.0, wz),
        };
        // 2 nm of overlap: about the JKR contact's at zero load, so the pair neither bounces nor parts.
        let particles = vec![
            p(4.7e-4, 2.0e-3, 30.0),
            p(4.7e-4 + 2.0 * r - 2.0e-9, -2.0e-3, -10.0),
        ];
        let mut a = Simulation::new(spec(particles.clone(), vec![], 0.0, false)).unwrap();
        let mut b = Simulation::new(spec(particles, vec![], 0.0, false)).unwrap();
        for s in [&mut a, &mut b] {
            s.run_while(|s| s.steps() < 40).unwrap();
        }
        assert_eq!(
            b.id_of,
            vec![0, 1],
            "the first renumbering kept the spec's order"
        );
        let c = &b.contacts;
        assert!(c.pair_hist[0].touching() && c.pair_roll[0] != [0.0; 3]);
        assert!(c.pair_hist[0].xi_t != [0.0; 3]);
        a.rebuild_in(None);
        b.rebuild_in(Some(vec![1, 0]));
        assert_eq!(b.id_of, vec![1, 0]);
        assert_eq!(by_ids(&a), by_ids(&b));
        for s in [&mut a, &mut b] {
            s.run_while(|s| s.steps() < 600).unwrap();
        }
        assert_eq!(a.contact_counts(), (1, 0));
        assert_eq!(by_ids(&a), by_ids(&b));
    }

    #[test]
    fn renumbering_a_bed_mid_run_keeps_every_contact() {
        // A cohesive bed poured onto a floor; at step 20,000 (10 ms) one twin is renumbered at random.
        // The same contacts exist by id before and after, and the next forces agree to
        // rounding: a contact that lost its history would be off by its tangential force.
        let block = generate_block(
            300,
            &crate::dem::DiameterDistribution::UniformNumber {
                min: 45e-6,
                max: 75e-6,
            },
            V3::zeros(),
            V3::new(6.0e-4, 6.0e-4, 6.0e-4),
            Placement::Lattice,
            3,
        )
        .unwrap();
        let particles: Vec<ParticleInit> = block
            .into_iter()
            .map(|(x, r)| ParticleInit {
                material: 0,
                radius: r,
                position: x,
                velocity: V3::new(0.0, 0.0, -0.3),
                angular_velocity: V3::zeros(),
            })
            .collect();
        let floor = Wall::fixed(
            WallShape::Plane {
                point: V3::zeros(),
                normal: V3::z(),
            },
            0,
        );
        let make = || {
            let mut s = spec(particles.clone(), vec![floor.clone()], 9.81, true);
            s.allow_initial_overlap = false;
            Simulation::new(s).unwrap()
        };
        let (mut a, mut b) = (make(), make());
        for s in [&mut a, &mut b] {
            s.run_while(|s| s.steps() < 20_000).unwrap();
        }
        assert!(
            a.sorted_at >= SORT_INTERVAL,
            "a renumbering happened on its own"
        );
        assert_eq!(by_ids(&a), by_ids(&b));
        let pairs = a.contact_pairs();
        assert!(pairs.len() > 200, "{} contacts", pairs.len());
        let mut from: Vec<u32> = (0..b.len() as u32).collect();
        use rand_core::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for k in (1..from.len()).rev() {
            let j = (rng.next_u64() % (k as u64 + 1)) as usize;
            from.swap(k, j);
        }
        a.rebuild_in(None);
        b.rebuild_in(Some(from));
        assert_eq!(b.contact_pairs(), pairs);
        for s in [&mut a, &mut b] {
            s.compute_forces(false).unwrap();
        }
        let fmax = a.forces().iter().map(|f| f.norm()).fold(0.0, f64::max);
        for (fa, fb) in a.forces().iter().zip(b.forces()) {
            assert!((fa - fb).norm() < 1e-9 * fmax, "{fa} vs {fb}");
        }
        for s in [&mut a, &mut b] {
            s.run_while(|s| s.steps() < 20_100).unwrap();
        }
        assert_eq!(b.contact_pairs(), a.contact_pairs());
    }

    #[test]
    fn by_id_inverts_the_slots() {
        let id_of = [2u32, 0, 1];
        assert_eq!(by_id(&['c', 'a', 'b'], &id_of), vec!['a', 'b', 'c']);
    }
}
