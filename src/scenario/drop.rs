//! The angle-of-repose experiment (Table 1): powder poured onto a fixed-base dish, by a conical
//! funnel (the paper's method) or by lifting a cylinder off the dish (the other common method).
//!
//! Geometry, scaled from the experiment (50 g through a funnel 50 mm above a 60 mm dish):
//! - **dish**: radius chosen so that the powder is 1.3× the volume of a 40° cone on the dish (the
//!   steepest pile the paper reports is 36°), so the pile reaches the rim and its slope forms
//!   freely: `R_d = (3 V_bulk / (1.3 π tan 40°))^{1/3}`, `V_bulk` = particle volume / 0.58. For
//!   the paper's counts this gives 43 (45–75 µm) to 32 (106–150 µm) mean diameters across, so the
//!   pile is many particles wide and its angle is a bulk property; the angle of repose of a
//!   fixed-base pile does not depend on the pile's size once it is tens of diameters wide.
//!   The dish has a lip one largest diameter high at its rim (a petri dish's rim, cut down), so
//!   that the first particles to arrive stay and the base of the pile is fixed at the rim.
//! - **funnel**: a 60° cone (30° half-angle from the axis) whose outlet is `outlet_diameters`
//!   largest diameters wide (default 8: free-flowing powders pass, strongly cohesive ones
//!   arch, which is reported, not hidden), holding the whole powder; its outlet sits
//!   `drop_ratio` × dish diameter above the dish (the experiment's 50 mm over 60 mm: 0.83).
//! - **filling**: particles generated on a lattice above the funnel fall into it onto a plug at
//!   the outlet; the plug is removed at `fill_time`.
//! - **end**: when every particle has left the funnel's bore and the rms speed has fallen below
//!   5 mm/s (the pile no longer changes; free-rolling spheres keep creeping on the dish), when no
//!   particle has left the bore for 50 ms (it has arched), or at `max_time`. Powder within one
//!   largest diameter of the cone is a film adhering to the wall, not in the bore: cohesive,
//!   rolling-resistant powder leaves one, and it does not block the outlet (it is counted as
//!   `on_funnel_wall`). Particles that roll off the dish are removed at a floor one dish radius
//!   below it and counted. With more than 1 % of the powder held in the bore the pile is
//!   incomplete and no angle is reported.
//! - **cylinder method**: a cylinder of `cylinder_radius` standing on the dish, filled the same
//!   way, lifted at `lift_speed` from `fill_time`; it has left the pile when its bottom edge is
//!   above every particle that rests on the dish directly or through contacts (powder adhering
//!   to the wall is carried up and is not part of the pile), and the run ends when it has and
//!   the pile is at rest.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use super::checkpoint::{self, Checkpointer};
use super::error::{MethodError, RunError, SpecError};
use super::experiment::{Experiment, PowderOnSteel, check_materials, powder_block};
use crate::analysis::{self, ReposeOptions};
use crate::dem::{
    self, ContactModel, DiameterDistribution, Domain, Material, PairOverride, Satellites,
    Simulation, SimulationSpec, V3, Wall, WallShape,
};

/// How the pile is made.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "snake_case", deny_unknown_fields)]
pub enum PourMethod {
    /// Through a conical funnel (the paper).
    Funnel {
        /// Outlet height over the dish diameter (experiment: 50 mm / 60 mm).
        #[serde(default = "default_drop_ratio")]
        drop_ratio: f64,
        /// Outlet diameter in largest particle diameters (default 8). Whether a powder arches
        /// in an outlet depends on the outlet's width in particle diameters, not on the dish's
        /// scale, so a real funnel's outlet maps onto the model's by this ratio.
        #[serde(default = "default_outlet_diameters")]
        outlet_diameters: f64,
    },
    /// A cylinder standing on the dish, lifted off it.
    Cylinder {
        /// Cylinder radius over the dish radius.
        #[serde(default = "default_cyl_ratio")]
        radius_ratio: f64,
        /// Lift speed [m/s].
        #[serde(default = "default_lift_speed")]
        lift_speed: f64,
    },
}

impl PourMethod {
    /// Checks the method's parameters: the one place both a scenario file and `pipeline.yaml`
    /// are checked against.
    pub fn check(&self) -> Result<(), MethodError> {
        let bad = |key, value, why| Err(MethodError { key, value, why });
        match *self {
            PourMethod::Funnel {
                drop_ratio,
                outlet_diameters,
            } => {
                if !(drop_ratio > 0.0 && drop_ratio.is_finite()) {
                    return bad(
                        "drop_ratio",
                        drop_ratio,
                        "the outlet's height over the dish diameter must be > 0 (the paper's: 0.8333)",
                    );
                }
                if !(outlet_diameters >= 1.0 && outlet_diameters.is_finite()) {
                    return bad(
                        "outlet_diameters",
                        outlet_diameters,
                        "the funnel's outlet width in largest particle diameters must be a finite \
                         number of at least 1 (default 8)",
                    );
                }
            }
            PourMethod::Cylinder {
                radius_ratio,
                lift_speed,
            } => {
                if !(radius_ratio > 0.0 && radius_ratio < 1.0) {
                    return bad(
                        "radius_ratio",
                        radius_ratio,
                        "the cylinder's radius over the dish's must lie in (0, 1), the cylinder \
                         standing on the dish",
                    );
                }
                if !(lift_speed > 0.0 && lift_speed.is_finite()) {
                    return bad(
                        "lift_speed",
                        lift_speed,
                        "the cylinder is lifted at a speed > 0 m/s (10 mm/s here)",
                    );
                }
            }
        }
        Ok(())
    }
}

fn default_drop_ratio() -> f64 {
    50.0 / 60.0
}
/// The model funnel's outlet width in largest diameters ([`PourMethod::Funnel`]).
pub const DEFAULT_OUTLET_DIAMETERS: f64 = 8.0;
fn default_outlet_diameters() -> f64 {
    DEFAULT_OUTLET_DIAMETERS
}
fn default_cyl_ratio() -> f64 {
    0.5
}
fn default_lift_speed() -> f64 {
    0.01
}

/// An angle-of-repose run. SI units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DropSpec {
    /// The powder's material (its surface energy is the calibrated quantity).
    pub powder: Material,
    /// Funnel and dish material.
    pub steel: Material,
    /// Overrides for powder–steel contacts.
    #[serde(default)]
    pub wall_contact: PairOverride,
    /// Particle diameters [m].
    pub diameter: DiameterDistribution,
    /// Satellites on a fraction of the particles, as rigid clumps (the `clumps` mechanism);
    /// none by default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub satellites: Option<Satellites>,
    /// Number of particles (clumps count as one).
    pub count: usize,
    /// Funnel or cylinder.
    pub method: PourMethod,
    /// Dish radius [m]; default from the powder volume (module doc).
    #[serde(default)]
    pub dish_radius: Option<f64>,
    /// Time the plug is removed / the cylinder starts to rise [s].
    #[serde(default = "default_fill_time")]
    pub fill_time: f64,
    /// Longest simulated time [s].
    #[serde(default = "default_max_time")]
    pub max_time: f64,
    /// Seed.
    pub seed: u64,
    /// Time step as a fraction of the Rayleigh time.
    #[serde(default = "default_rayleigh_fraction")]
    pub rayleigh_fraction: f64,
    /// The contact law.
    #[serde(default)]
    pub contact: ContactModel,
}

fn default_fill_time() -> f64 {
    0.05
}
fn default_max_time() -> f64 {
    1.0
}
fn default_rayleigh_fraction() -> f64 {
    dem::simulation::AUTO_RAYLEIGH_FRACTION
}

/// What an angle-of-repose run measures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DropResult {
    /// Angle of repose [°] (mean over sectors) and its spread (std over sectors), `None` if no
    /// pile formed (see `failure`).
    pub angle_deg: Option<f64>,
    pub spread_deg: Option<f64>,
    /// Why no angle was measured (the funnel jammed, too little powder on the dish).
    pub failure: Option<String>,
    /// Particles generated, resting on the dish, removed off the dish, left in the funnel.
    pub particles: usize,
    pub on_dish: usize,
    pub removed: usize,
    pub in_funnel: usize,
    /// Of `in_funnel`, the particles within one largest diameter of the funnel's wall: a film
    /// adhering to the cone, which does not block the outlet (only the rest, held in the bore,
    /// is a jam). Not written when 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub on_funnel_wall: usize,
    /// Dish radius [m], simulated time [s], steps, time step [s].
    pub dish_radius: f64,
    pub simulated_time: f64,
    pub steps: u64,
    pub time_step: f64,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// Derived geometry of a drop run [m].
#[derive(Debug, Clone, Copy)]
struct Geometry {
    dish_r: f64,
    outlet_z: f64,
    outlet_r: f64,
    top_z: f64,
    top_r: f64,
    fill_lo: V3,
    fill_hi: V3,
}

/// A drop run's loop state, as a checkpoint keeps it.
#[derive(Debug, Serialize, Deserialize)]
struct DropProgress {
    /// The end of the 5 ms chunk under way [s] (`None` between chunks and during the fill).
    target: Option<f64>,
    /// Particles in the funnel at the last decrease, and its time [s].
    last_count: usize,
    last_change: f64,
}

impl DropSpec {
    fn mean_particle_volume(&self) -> f64 {
        // Mean of (π/6)d³ over the distribution, by sampling a fixed stream (exact enough for
        // sizing the geometry, and deterministic).
        use rand_core::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let n = 4096;
        (0..n)
            .map(|_| PI / 6.0 * self.diameter.sample(&mut rng).powi(3))
            .sum::<f64>()
            / n as f64
    }

    fn geometry(&self) -> Geometry {
        let dmax = self.diameter.max_diameter();
        let v_bulk = self.count as f64 * self.mean_particle_volume() / 0.58;
        let dish_r = self
            .dish_radius
            .unwrap_or_else(|| (3.0 * v_bulk / (1.3 * PI * 40f64.to_radians().tan())).cbrt());
        let (outlet_z, outlet_r, top_r, top_z) = match self.method {
            PourMethod::Funnel {
                drop_ratio,
                outlet_diameters,
            } => {
                let outlet_r = 0.5 * outlet_diameters * dmax;
                let oz = drop_ratio * 2.0 * dish_r;
                // Frustum with a 30° half-angle holding 1.5 × the bulk volume.
                let t = 30f64.to_radians().tan();
                let mut top_r = outlet_r * 1.5;
                while PI * (top_r - outlet_r) / t / 3.0
                    * (top_r * top_r + top_r * outlet_r + outlet_r * outlet_r)
                    < 1.5 * v_bulk
                {
                    top_r *= 1.02;
                }
                (oz, outlet_r, top_r, oz + (top_r - outlet_r) / t)
            }
            PourMethod::Cylinder { radius_ratio, .. } => {
                let r = radius_ratio * dish_r;
                let h = 1.5 * v_bulk / (PI * r * r);
                (0.0, r, r, h)
            }
        };
        // The lattice block above the funnel (or inside the cylinder), inscribed in its top.
        let half = top_r / 2f64.sqrt() * 0.95;
        let a = 1.02 * (dmax * dem::generate::extent(self.satellites.as_ref()));
        let per_layer = ((2.0 * half / a).floor()).powi(2);
        let layers = (self.count as f64 / per_layer).ceil();
        let z0 = match self.method {
            PourMethod::Funnel { .. } => top_z + dmax,
            PourMethod::Cylinder { .. } => dmax * 0.6,
        };
        let fill_lo = V3::new(-half, -half, z0);
        let fill_hi = V3::new(half, half, z0 + layers * a + 1e-9);
        Geometry {
            dish_r,
            outlet_z,
            outlet_r,
            top_z,
            top_r,
            fill_lo,
            fill_hi,
        }
    }

    /// The engine specification (materials 0 = powder, 1 = steel).
    pub fn simulation_spec(&self) -> Result<SimulationSpec, SpecError> {
        check_materials(&self.powder, &self.steel, &self.diameter)?;
        if self.count == 0 {
            return Err(SpecError::NoParticles);
        }
        self.method.check()?;
        let g = self.geometry();
        let dmax = self.diameter.max_diameter();
        if g.dish_r < 5.0 * dmax {
            return Err(SpecError::SmallDish { radius: g.dish_r });
        }
        let powder = powder_block(
            self.count,
            &self.diameter,
            (g.fill_lo, g.fill_hi),
            self.seed,
            self.satellites.as_ref(),
        )?;
        let dish = Wall::fixed(
            WallShape::Revolved {
                axis_x: 0.0,
                axis_y: 0.0,
                rho0: 0.0,
                z0: 0.0,
                rho1: g.dish_r,
                z1: 0.0,
            },
            1,
        );
        let lip = Wall::fixed(
            WallShape::Revolved {
                axis_x: 0.0,
                axis_y: 0.0,
                rho0: g.dish_r,
                z0: 0.0,
                rho1: g.dish_r,
                z1: dmax,
            },
            1,
        );
        let mut walls = vec![dish, lip];
        match self.method {
            PourMethod::Funnel { .. } => {
                walls.push(Wall::fixed(
                    WallShape::Revolved {
                        axis_x: 0.0,
                        axis_y: 0.0,
                        rho0: g.outlet_r,
                        z0: g.outlet_z,
                        rho1: g.top_r,
                        z1: g.top_z,
                    },
                    1,
                ));
                let mut plug = Wall::fixed(
                    WallShape::Revolved {
                        axis_x: 0.0,
                        axis_y: 0.0,
                        rho0: 0.0,
                        z0: g.outlet_z,
                        rho1: g.outlet_r * 1.05,
                        z1: g.outlet_z,
                    },
                    1,
                );
                plug.active_until = self.fill_time;
                walls.push(plug);
            }
            PourMethod::Cylinder { lift_speed, .. } => {
                let mut cyl = Wall::fixed(
                    WallShape::Revolved {
                        axis_x: 0.0,
                        axis_y: 0.0,
                        rho0: g.outlet_r,
                        z0: 0.0,
                        rho1: g.outlet_r,
                        z1: g.top_z.max(g.fill_hi.z),
                    },
                    1,
                );
                cyl.velocity = V3::new(0.0, 0.0, lift_speed);
                cyl.move_from = self.fill_time;
                walls.push(cyl);
            }
        }
        let reach = g.dish_r.max(g.top_r) + 4.0 * dmax;
        let domain = Domain {
            min: V3::new(-reach, -reach, -2.0 * g.dish_r),
            max: V3::new(reach, reach, g.fill_hi.z + 4.0 * dmax + g.top_z),
            periodic: [false; 3],
        };
        let materials =
            PowderOnSteel::new(&self.powder, &self.steel, &self.wall_contact, self.contact);
        Ok(materials.spec(
            self.rayleigh_fraction,
            domain,
            powder,
            walls,
            Some(-g.dish_r),
        ))
    }

    /// The particles still in the funnel (above its outlet): those held in its bore, and those
    /// within one largest diameter of its cone (a film adhering to the wall). A jam is powder
    /// held across the bore (an arch or a plug); a film on the wall does not block the outlet
    /// and leaves a complete pile below it. The film is told apart by the gap between a
    /// particle's surface and the cone, measured normal to the cone (extended below the rim
    /// for particles in the outlet's plane).
    fn retained(&self, g: &Geometry, s: &Simulation) -> (usize, usize) {
        let dmax = self.diameter.max_diameter();
        let (tan, cos) = (30f64.to_radians().tan(), 30f64.to_radians().cos());
        let (mut bore, mut wall) = (0, 0);
        for i in (0..s.len()).filter(|&i| s.alive()[i]) {
            let (p, r) = (s.positions()[i], s.radii()[i]);
            if p.z <= g.outlet_z - r {
                continue;
            }
            let cone = g.outlet_r + (p.z - g.outlet_z) * tan;
            let gap = (cone - p.x.hypot(p.y)) * cos - r;
            if gap < dmax {
                wall += 1;
            } else {
                bore += 1;
            }
        }
        (bore, wall)
    }
}

impl Experiment for DropSpec {
    type Outcome = DropResult;

    /// Runs the pour, continued from the checkpoint if there is one (see [`super::checkpoint`]),
    /// and measures the pile; the result is bitwise that of an uninterrupted run.
    fn run_checkpointed(
        &self,
        mut ck: Option<&mut Checkpointer>,
    ) -> Result<(DropResult, Simulation), RunError> {
        let spec = self.simulation_spec()?;
        let g = self.geometry();
        let fresh = DropProgress {
            target: None,
            last_count: usize::MAX,
            last_change: self.fill_time,
        };
        let (mut sim, mut at) = checkpoint::start(spec, &ck, fresh)?;
        let n = sim.len() as f64;
        let mean_mass: f64 = sim.masses().iter().sum::<f64>() / n;
        // Settled: rms speed below 5 mm/s (spheres without rolling resistance keep rolling slowly
        // on the dish long after the pile has formed, so "at rest" cannot mean exactly zero).
        let rest = |count: f64| 0.5 * mean_mass * 25e-6 * count;
        // At each check: how many particles are still in the funnel (for the cylinder, 1 while
        // its bottom is below the pile's top, else 0), and whether the pile is at rest.
        let check = |s: &Simulation| -> (usize, bool) {
            match self.method {
                PourMethod::Funnel { .. } => (
                    self.retained(&g, s).0,
                    s.energies().kinetic_translational < rest(n),
                ),
                PourMethod::Cylinder { lift_speed, .. } => {
                    // The pile: the particles that rest on the dish directly or through
                    // contacts (`analysis::repose::supported`). The cylinder has left it once
                    // its bottom is above the pile's top, and the pile's own rms speed decides
                    // rest. Powder adhering to the wall is carried up and touches nothing on
                    // the dish: counting it kept cohesive piles running to `max_time` after
                    // they had formed (its height, and its speed, are the cylinder's).
                    let (alive, spheres) = analysis::indexed_spheres_of(s);
                    let on = analysis::repose::supported_mask(&spheres, 0.0);
                    let (mut top, mut kinetic, mut count) = (0.0f64, 0.0, 0usize);
                    for ((&i, sp), _) in alive.iter().zip(&spheres).zip(&on).filter(|x| *x.1) {
                        top = top.max(sp.c[2] + sp.r);
                        kinetic += 0.5 * s.masses()[i] * s.velocities()[i].norm_squared();
                        count += 1;
                    }
                    let bottom = lift_speed * (s.time() - self.fill_time).max(0.0);
                    (usize::from(bottom < top), kinetic < rest(count as f64))
                }
            }
        };
        checkpoint::advance(&mut sim, self.fill_time, &mut ck, &at)?;
        if at.target.is_none() {
            // The fill ends on the step that reaches fill_time.
            at.last_change = sim.time();
        }
        // A funnel that lets no particle out for 50 ms has arched: stop early, report the jam.
        loop {
            // Checks every 5 ms of simulated time, counted from the last check.
            let t = *at
                .target
                .get_or_insert((sim.time() + 5e-3).min(self.max_time));
            checkpoint::advance(&mut sim, t, &mut ck, &at)?;
            at.target = None;
            if sim.time() + 0.5 * sim.dt() >= self.max_time {
                break;
            }
            let (inside, at_rest) = check(&sim);
            if inside < at.last_count {
                at.last_count = inside;
                at.last_change = sim.time();
            } else if matches!(self.method, PourMethod::Funnel { .. })
                && inside > 0
                && sim.time() - at.last_change > 0.05
            {
                break;
            }
            if inside == 0 && at_rest {
                break;
            }
        }
        let (in_bore, on_funnel_wall) = match self.method {
            PourMethod::Funnel { .. } => self.retained(&g, &sim),
            PourMethod::Cylinder { .. } => (0, 0),
        };
        let in_funnel = in_bore + on_funnel_wall;
        // The pile: below the funnel's outlet, or below the lifted cylinder's lower edge
        // (powder adhering to the cylinder is carried up with it and is not part of the pile),
        // and not fallen off the dish.
        let below = |s: &analysis::Sphere| match self.method {
            PourMethod::Funnel { .. } => s.c[2] < g.outlet_z - s.r,
            PourMethod::Cylinder { lift_speed, .. } => {
                s.c[2] + s.r < lift_speed * (sim.time() - self.fill_time).max(0.0)
            }
        };
        let (on_dish, above): (Vec<analysis::Sphere>, Vec<analysis::Sphere>) =
            analysis::spheres_of(&sim).into_iter().partition(below);
        let on_dish: Vec<analysis::Sphere> =
            on_dish.into_iter().filter(|s| s.c[2] > -s.r).collect();
        let (angle, spread, failure) = if in_bore * 100 > sim.len() {
            (
                None,
                None,
                Some(format!(
                    "the funnel jammed: {in_bore} particles held in its bore ({on_funnel_wall} \
                     more on its wall) at t = {:.3} s",
                    sim.time()
                )),
            )
        } else if matches!(self.method, PourMethod::Cylinder { .. })
            && 2 * on_dish.len() < sim.len()
        {
            (
                None,
                None,
                Some(format!(
                    "only {} of {} particles stayed on the dish: {} rose with the cylinder, {} \
                     fell off the dish",
                    on_dish.len(),
                    sim.len(),
                    above.len(),
                    sim.len() - on_dish.len() - above.len()
                )),
            )
        } else {
            let o = ReposeOptions {
                center: [0.0, 0.0],
                base_z: 0.0,
                base_radius: Some(g.dish_r),
                ..Default::default()
            };
            match analysis::angle_of_repose(&on_dish, &o) {
                Ok(r) => (Some(r.angle_deg), Some(r.spread_deg), None),
                Err(e) => (None, None, Some(e.to_string())),
            }
        };
        Ok((
            DropResult {
                angle_deg: angle,
                spread_deg: spread,
                failure,
                particles: sim.len(),
                on_dish: on_dish.len(),
                removed: sim.removed() + sim.lost(),
                in_funnel,
                on_funnel_wall,
                dish_radius: g.dish_r,
                simulated_time: sim.time(),
                steps: sim.steps(),
                time_step: sim.dt(),
            },
            sim,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Five spheres placed by hand in the paper's funnel (outlet 8 largest diameters): on the
    /// cone, half a largest diameter off it, 1.5 largest diameters off it, on the axis, and
    /// below the outlet. The first two are the wall's film, the next two are in the bore, the
    /// last is out of the funnel.
    #[test]
    fn powder_on_the_cone_is_film_and_powder_across_the_bore_is_a_jam() {
        let d = DropSpec {
            powder: Material::ti64(1.0e-4),
            steel: Material::ti64(1.0e-4),
            wall_contact: PairOverride::default(),
            diameter: DiameterDistribution::UniformNumber {
                min: 100e-6,
                max: 100e-6,
            },
            satellites: None,
            count: 2000,
            method: PourMethod::Funnel {
                drop_ratio: default_drop_ratio(),
                outlet_diameters: DEFAULT_OUTLET_DIAMETERS,
            },
            dish_radius: None,
            fill_time: default_fill_time(),
            max_time: default_max_time(),
            seed: 1,
            rayleigh_fraction: default_rayleigh_fraction(),
            contact: ContactModel::default(),
        };
        let (g, r, dmax) = (d.geometry(), 50e-6, 100e-6);
        let (tan, cos) = (30f64.to_radians().tan(), 30f64.to_radians().cos());
        // A centre whose surface is `gap` from the cone at height `h` above the outlet, on the
        // x axis.
        let off_cone = |h: f64, gap: f64| {
            let z = g.outlet_z + h;
            V3::new(g.outlet_r + h * tan - (gap + r) / cos, 0.0, z)
        };
        let at = [
            off_cone(5.0 * dmax, 0.01 * dmax),
            off_cone(10.0 * dmax, 0.5 * dmax),
            off_cone(15.0 * dmax, 1.5 * dmax),
            V3::new(0.0, 0.0, g.outlet_z + 20.0 * dmax),
            V3::new(0.0, 0.0, g.outlet_z - 3.0 * dmax),
        ];
        let mut spec = d.simulation_spec().unwrap();
        spec.particles = at
            .iter()
            .map(|&position| dem::ParticleInit {
                material: 0,
                radius: r,
                position,
                velocity: V3::zeros(),
                angular_velocity: V3::zeros(),
            })
            .collect();
        spec.clumps.clear();
        let sim = Simulation::new(spec).unwrap();
        assert_eq!(d.retained(&g, &sim), (2, 2));
    }
}
