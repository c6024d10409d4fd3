//! The raking experiment (the paper's Fig. 3, Figs. 9–12): a box periodic in y over a stainless
//! platform, a heap of powder settled at the start edge, a stainless blade moving along x at
//! speed v with its lower edge at gap δ above the platform.
//!
//! Geometry (x along the raking direction, platform at z = 0):
//! - the blade's front face starts at x = 0 (the blade occupies x ∈ [−thickness, 0]);
//! - the powder is generated on a lattice in front of it, x ∈ [0, heap length], over the full
//!   width, and settles for `settle_time` into a heap leaning on the blade;
//! - the blade then moves at `speed` until its rear face has passed x = `length` by two largest
//!   diameters, so the whole platform x ∈ [0, length] has been swept; powder pushed past
//!   x = length + 2 d_max + thickness leaves the box and is counted as removed;
//! - the bed is measured on x ∈ [0, length] × [0, width] in 400 µm × 500 µm cells.

use serde::{Deserialize, Serialize};

use super::checkpoint::{self, Checkpointer};
use super::error::{RunError, SpecError};
use super::experiment::{Experiment, PowderOnSteel, check_materials, powder_block};
use crate::analysis::measure::measure_bed;
use crate::analysis::{self, ContactAngles, Region};
use crate::dem::{
    self, ContactModel, DiameterDistribution, Domain, Material, PairOverride, Satellites,
    Simulation, SimulationSpec, V3, Wall, WallShape,
};

/// A raking run. SI units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RakeSpec {
    /// The powder's material.
    pub powder: Material,
    /// Platform and blade material.
    pub steel: Material,
    /// Overrides for powder–steel contacts (e.g. rough walls).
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
    /// Platform length along x [m] (a whole number of 400 µm cells).
    pub length: f64,
    /// Periodic width along y [m] (a whole number of 500 µm cells).
    pub width: f64,
    /// Box height [m].
    pub height: f64,
    /// Blade speed [m/s].
    pub speed: f64,
    /// Gap between the blade's lower edge and the platform [m].
    pub gap: f64,
    /// Blade thickness along x [m].
    #[serde(default = "default_blade_thickness")]
    pub blade_thickness: f64,
    /// Radius of the blade's rounded lower edge [m] (default thickness/2).
    #[serde(default)]
    pub blade_edge_radius: Option<f64>,
    /// How the blade is held: a spring-loaded mount that lifts when powder jams under it
    /// ([`BladeMount`], the default), or `null` for a rigid blade that follows its prescribed
    /// path whatever the load (a jam then ends the run at the overlap guard).
    #[serde(default = "default_mount")]
    pub blade_mount: Option<BladeMount>,
    /// Height of the initial lattice block of powder [m].
    #[serde(default = "default_heap_height")]
    pub heap_height: f64,
    /// Time the heap settles before the blade moves [s].
    #[serde(default = "default_settle_time")]
    pub settle_time: f64,
    /// Seed of the particle sizes and lattice jitter.
    pub seed: u64,
    /// Time step as a fraction of the Rayleigh time.
    #[serde(default = "default_rayleigh_fraction")]
    pub rayleigh_fraction: f64,
    /// The contact law.
    #[serde(default)]
    pub contact: ContactModel,
    /// Interval between contact-angle samples during raking [s].
    #[serde(default = "default_sample_interval")]
    pub sample_interval: f64,
    /// Width of the contact-angle window in front of the blade, in largest diameters.
    #[serde(default = "default_window")]
    pub angle_window_diameters: f64,
}

/// The blade's compliant mount, in the powder's own terms (the engine's [`dem::Mount`] in SI
/// units follows from it and the materials).
///
/// Why a mount, and why these values: the engine's Young's modulus is reduced (10 MPa instead of
/// 113 GPa), so a particle wedged between a rigid blade and the platform is squeezed ~10⁴ times
/// deeper, for the same force, than the real one. A real recoater resolves such a jam with
/// micrometre-scale deflections of its blade and gantry; a rigid blade in the model
/// compresses the particle until the overlap guard stops the run. Keeping the *ratio* of the
/// blade's compliance to the powder's contact compliance, as the modulus reduction requires,
/// gives a mount that yields at a small particle overlap:
/// - `preload_overlap`: the blade lifts once the powder pushes it up harder than one
///   blade contact of the smallest particle (Hertz) at this overlap over its radius (default
///   0.05: a quarter of the 20 % overlap guard, and above the overlaps of ordinary raking, ~1–2 %
///   at the blade's impact speeds);
/// - `travel_diameters`: a further preload of load lifts it by this many smallest diameters
///   (default 0.5), so clearing a particle costs about one more preload;
/// - `mass_particles`: its moving mass in largest-particle masses (default 10): heavy enough to
///   be stable at the particles' time step, light enough that its period (~0.5 ms at 45–75 µm)
///   is no longer than the time the blade takes to pass one particle;
/// - `damping_ratio`: of its spring (default 1, critical: no ringing after a jam).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BladeMount {
    #[serde(default = "default_preload_overlap")]
    pub preload_overlap: f64,
    #[serde(default = "default_travel")]
    pub travel_diameters: f64,
    #[serde(default = "default_mass_particles")]
    pub mass_particles: f64,
    #[serde(default = "default_damping_ratio")]
    pub damping_ratio: f64,
}

impl Default for BladeMount {
    fn default() -> Self {
        BladeMount {
            preload_overlap: default_preload_overlap(),
            travel_diameters: default_travel(),
            mass_particles: default_mass_particles(),
            damping_ratio: default_damping_ratio(),
        }
    }
}

fn default_mount() -> Option<BladeMount> {
    Some(BladeMount::default())
}
fn default_preload_overlap() -> f64 {
    0.05
}
fn default_travel() -> f64 {
    0.5
}
fn default_mass_particles() -> f64 {
    10.0
}
fn default_damping_ratio() -> f64 {
    1.0
}

impl BladeMount {
    /// The engine's mount for a blade of `steel` raking `powder` of diameters in
    /// [`d_min`, `d_max`] [m].
    pub fn mount(&self, powder: &Material, steel: &Material, d_min: f64, d_max: f64) -> dem::Mount {
        let e_eff = 1.0
            / ((1.0 - powder.poisson_ratio.powi(2)) / powder.youngs_modulus
                + (1.0 - steel.poisson_ratio.powi(2)) / steel.youngs_modulus);
        let r = 0.5 * d_min;
        let delta = self.preload_overlap * r;
        // Hertz, sphere on a plane: F = (4/3)·E*·sqrt(R)·δ^{3/2}.
        let preload = 4.0 / 3.0 * e_eff * r.sqrt() * delta.powf(1.5);
        let m_max = powder.density * std::f64::consts::PI / 6.0 * d_max.powi(3);
        dem::Mount {
            preload,
            stiffness: preload / (self.travel_diameters * d_min),
            mass: self.mass_particles * m_max,
            damping_ratio: self.damping_ratio,
        }
    }

    fn check(&self) -> Result<(), SpecError> {
        for (k, v) in [
            ("preload_overlap", self.preload_overlap),
            ("travel_diameters", self.travel_diameters),
            ("mass_particles", self.mass_particles),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(SpecError::MountNotPositive { key: k, value: v });
            }
        }
        if !(self.damping_ratio >= 0.0 && self.damping_ratio.is_finite()) {
            return Err(SpecError::MountDamping(self.damping_ratio));
        }
        Ok(())
    }
}

fn default_blade_thickness() -> f64 {
    2.0e-4
}
fn default_heap_height() -> f64 {
    1.5e-3
}
fn default_settle_time() -> f64 {
    0.04
}
fn default_rayleigh_fraction() -> f64 {
    dem::simulation::AUTO_RAYLEIGH_FRACTION
}
fn default_sample_interval() -> f64 {
    2.0e-3
}
fn default_window() -> f64 {
    5.0
}

/// A raking run's loop state, as a checkpoint keeps it.
#[derive(Debug, Serialize, Deserialize)]
struct RakeProgress {
    angles: ContactAngles,
    samples: u64,
    /// Time of the next contact-angle sample [s].
    next: f64,
}

/// What a raking run measures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RakeResult {
    /// Area ratio over the cells: mean and standard deviation [-].
    pub area_ratio_mean: f64,
    pub area_ratio_std: f64,
    /// Volume fraction in cells × [0, gap]: mean and standard deviation [-].
    pub volume_fraction_mean: f64,
    pub volume_fraction_std: f64,
    /// Mean height over diameter of the bed particles [-] (1 = a single layer).
    pub mean_z_over_d: Option<f64>,
    /// Number of cells (x, y).
    pub cells: [usize; 2],
    /// Area ratio and volume fraction over the deposited region alone (from the platform's
    /// start to the last cell column covered to 10 %: `analysis::bed::deposited_columns`);
    /// `None` when no column is.
    #[serde(default)]
    pub deposited: Option<analysis::DepositedBed>,
    /// Particles generated, left on the platform in the measured region, pushed off the end.
    pub particles: usize,
    pub in_bed: usize,
    pub removed: usize,
    /// Lowest particle bottom relative to the platform over diameter at the end [-].
    pub lowest_bottom_over_d: f64,
    /// Final x of the blade's rear face [m].
    pub blade_rear_final: f64,
    /// Contact-angle histogram near the blade (1° bins) and its peak [°].
    pub contact_angle_histogram: Vec<u64>,
    pub contact_angle_peak_deg: Option<f64>,
    pub contact_angle_samples: u64,
    /// Mean diameter of the powder [m].
    pub mean_diameter: f64,
    /// Steps and time step [s].
    pub steps: u64,
    pub time_step: f64,
    /// Jams: the intervals in which the powder lifted the blade off its mount's stop (when,
    /// where, how many particles touched it, the largest lift, load and overlap).
    #[serde(default)]
    pub jams: Vec<dem::JamEvent>,
}

/// How a raking run ended, besides its final bed: what [`RakeResult::measure`] does not read
/// from the spheres.
#[derive(Debug, Clone)]
pub struct RunEnd {
    /// Particles generated, and those removed off the end of the box (or lost).
    pub particles: usize,
    pub removed: usize,
    /// Final x of the blade's rear face [m] (NaN when not known).
    pub blade_rear_final: f64,
    /// The contact angles sampled in front of the blade and the number of samples; `None` when
    /// none were sampled (a state another engine made).
    pub angles: Option<(ContactAngles, u64)>,
    /// Steps and time step [s].
    pub steps: u64,
    pub time_step: f64,
    pub jams: Vec<dem::JamEvent>,
}

impl RakeResult {
    /// The measures of a raking run's end on `spheres` (every particle left in the box): the bed
    /// on the platform `[0, length] × [0, width]` with the gap as layer height, the mean
    /// diameter and the lowest particle, beside what `end` reports.
    pub fn measure(
        rake: &RakeSpec,
        spheres: &[analysis::Sphere],
        end: RunEnd,
    ) -> Result<RakeResult, analysis::MeasureError> {
        let region = Region {
            x0: 0.0,
            x1: rake.length,
            y0: 0.0,
            y1: rake.width,
        };
        let bed = measure_bed(spheres, &region, rake.gap)?;
        let mean_d = 2.0 * spheres.iter().map(|s| s.r).sum::<f64>() / spheres.len().max(1) as f64;
        let lowest = spheres
            .iter()
            .map(|s| (s.c[2] - s.r) / (2.0 * s.r))
            .fold(f64::INFINITY, f64::min);
        let (contact_angle_histogram, contact_angle_peak_deg, contact_angle_samples) =
            match end.angles {
                Some((a, samples)) => (a.histogram.clone(), a.peak_deg(), samples),
                None => (Vec::new(), None, 0),
            };
        Ok(RakeResult {
            area_ratio_mean: bed.area.mean,
            area_ratio_std: bed.area.std,
            volume_fraction_mean: bed.volume.mean,
            volume_fraction_std: bed.volume.std,
            mean_z_over_d: bed.mean_z_over_d,
            cells: [bed.area.nx, bed.area.ny],
            deposited: bed.deposited,
            particles: end.particles,
            in_bed: bed.particles,
            removed: end.removed,
            lowest_bottom_over_d: lowest,
            blade_rear_final: end.blade_rear_final,
            contact_angle_histogram,
            contact_angle_peak_deg,
            contact_angle_samples,
            mean_diameter: mean_d,
            steps: end.steps,
            time_step: end.time_step,
            jams: end.jams,
        })
    }
}

impl RakeSpec {
    fn check(&self) -> Result<(), SpecError> {
        check_materials(&self.powder, &self.steel, &self.diameter)?;
        for (k, v) in [
            ("length", self.length),
            ("width", self.width),
            ("height", self.height),
            ("speed", self.speed),
            ("blade_thickness", self.blade_thickness),
            ("heap_height", self.heap_height),
            ("settle_time", self.settle_time),
            ("sample_interval", self.sample_interval),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(SpecError::NotPositive { key: k, value: v });
            }
        }
        if !(self.gap >= 0.0) {
            return Err(SpecError::NegativeGap(self.gap));
        }
        let dmax = self.diameter.max_diameter();
        if dmax > self.width / 2.0 || dmax > self.height / 2.0 {
            return Err(SpecError::TooLarge {
                dmax,
                width: self.width,
                height: self.height,
            });
        }
        if self.count == 0 {
            return Err(SpecError::NoParticles);
        }
        if let Some(m) = &self.blade_mount {
            m.check()?;
        }
        Ok(())
    }

    /// The x extent of the lattice block that holds `count` particles [m].
    pub fn heap_length(&self) -> f64 {
        let a =
            self.diameter.max_diameter() * dem::generate::extent(self.satellites.as_ref()) * 1.02;
        let per_row = (self.width / a).floor() * (self.heap_height / a).floor();
        (self.count as f64 / per_row).ceil() * a + 1e-9
    }

    /// The engine specification (materials 0 = powder, 1 = steel).
    pub fn simulation_spec(&self) -> Result<SimulationSpec, SpecError> {
        self.check()?;
        let dmax = self.diameter.max_diameter();
        let t = self.blade_thickness;
        let heap = self.heap_length();
        let powder = powder_block(
            self.count,
            &self.diameter,
            (V3::zeros(), V3::new(heap, self.width, self.heap_height)),
            self.seed,
            self.satellites.as_ref(),
        )?;
        let x_end = self.length + t + 2.0 * dmax;
        let mut blade = Wall::fixed(
            WallShape::Blade {
                front: 0.0,
                base: 0.0,
                gap: self.gap,
                thickness: t,
                height: self.height,
                edge_radius: self.blade_edge_radius.unwrap_or(0.5 * t),
            },
            1,
        );
        blade.velocity = V3::new(self.speed, 0.0, 0.0);
        blade.move_from = self.settle_time;
        blade.mount = self.blade_mount.as_ref().map(|m| {
            m.mount(
                &self.powder,
                &self.steel,
                self.diameter.min_diameter(),
                dmax,
            )
        });
        let walls = vec![
            Wall::fixed(
                WallShape::Plane {
                    point: V3::zeros(),
                    normal: V3::z(),
                },
                1,
            ),
            blade,
        ];
        let domain = Domain {
            min: V3::new(-t - 2.0 * dmax, 0.0, -dmax),
            max: V3::new(x_end + dmax.max(heap), self.width, self.height + heap),
            periodic: [false, true, false],
        };
        let materials =
            PowderOnSteel::new(&self.powder, &self.steel, &self.wall_contact, self.contact);
        Ok(materials.spec(self.rayleigh_fraction, domain, powder, walls, None))
    }

    /// Total simulated time [s]: settling plus the blade's travel.
    pub fn duration(&self) -> f64 {
        self.settle_time
            + (self.length + 2.0 * self.blade_thickness + 2.0 * self.diameter.max_diameter())
                / self.speed
    }
}

impl Experiment for RakeSpec {
    type Outcome = RakeResult;

    /// Runs the settling and the blade's pass, continued from the checkpoint if there is one
    /// (see [`super::checkpoint`]), and measures the bed; the result is bitwise that of an
    /// uninterrupted run.
    fn run_checkpointed(
        &self,
        mut ck: Option<&mut Checkpointer>,
    ) -> Result<(RakeResult, Simulation), RunError> {
        let spec = self.simulation_spec()?;
        let dmax = self.diameter.max_diameter();
        let fresh = RakeProgress {
            angles: ContactAngles::default(),
            samples: 0,
            next: self.settle_time + self.sample_interval,
        };
        let (mut sim, mut at) = checkpoint::start(spec, &ck, fresh)?;
        checkpoint::advance(&mut sim, self.settle_time, &mut ck, &at)?;
        let end = self.duration();
        while sim.time() + 0.5 * sim.dt() < end {
            let t = at.next.min(end);
            checkpoint::advance(&mut sim, t, &mut ck, &at)?;
            // Contact angles among the particles just in front of the blade.
            let front = self.speed * (sim.time() - self.settle_time).max(0.0);
            let window = Some((front, front + self.angle_window_diameters * dmax));
            let sph = analysis::spheres_of(&sim);
            let sph = analysis::bed::with_periodic_images(&sph, Some((0.0, self.width)));
            at.angles.merge(&analysis::contact_angles(
                &sph,
                window,
                analysis::angles::CONTACT_TOLERANCE,
            ));
            at.samples += 1;
            at.next += self.sample_interval;
        }
        let blade_rear_final = sim
            .walls()
            .iter()
            .find_map(|w| match w.shape {
                WallShape::Blade {
                    front, thickness, ..
                } => Some(front - thickness + w.shift(sim.time()).x),
                _ => None,
            })
            .unwrap_or(f64::NAN);
        let end = RunEnd {
            particles: sim.len(),
            removed: sim.removed() + sim.lost(),
            blade_rear_final,
            angles: Some((at.angles, at.samples)),
            steps: sim.steps(),
            time_step: sim.dt(),
            jams: sim.jams().to_vec(),
        };
        Ok((
            RakeResult::measure(self, &analysis::spheres_of(&sim), end)?,
            sim,
        ))
    }
}
