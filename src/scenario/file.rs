//! The scenario file that `replicate sim` reads: YAML, SI units, unknown keys rejected.
//!
//! Parsing goes through `serde_path_to_error`, so a type error or an unknown key is reported with
//! its path (`walls[1].blade.gapp`) and the line; value checks that serde cannot express
//! (a negative radius, a blade below the platform) are done in [`SimFile::to_spec_in`] and name the
//! key the same way.
//!
//! Particles can be read from a snapshot (`particles: [{from: {file, material}}]`, a `final.csv`
//! or a LAMMPS text dump), and `initial_overlap: keep` starts a settled bed with its contacts
//! ([`InitialOverlap`]).

use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::dem::{
    self, ContactModel, DiameterDistribution, Domain, Material, PairOverride, ParticleInit,
    Placement, SimulationSpec, TimeStep, V3, Wall, WallShape, v3,
};

/// A scenario file, as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimFile {
    /// Named materials.
    pub materials: BTreeMap<String, Material>,
    /// Overrides of mixed coefficients for named pairs of materials.
    #[serde(default)]
    pub interactions: Vec<InteractionSpec>,
    /// The contact law (defaults: exact restitution damping, Mindlin, SDS rolling when μ_r > 0).
    #[serde(default)]
    pub contact: ContactModel,
    /// Gravitational acceleration [m/s²].
    pub gravity: [f64; 3],
    /// The box.
    pub domain: DomainSpec,
    /// Explicit particles, generated blocks and snapshots read from files, in id order.
    #[serde(default)]
    pub particles: Vec<ParticleEntry>,
    /// Whether particles may overlap at the start (default: refused).
    #[serde(default)]
    pub initial_overlap: InitialOverlap,
    /// Walls.
    #[serde(default)]
    pub walls: Vec<WallEntry>,
    /// `auto`, `{auto: fraction}` or a step in seconds.
    #[serde(default = "auto_step")]
    pub time_step: serde_yaml::Value,
    /// Simulated time [s].
    pub duration: f64,
    /// Interval between trajectory frames and log lines [s].
    pub output_interval: f64,
    /// Verlet skin [m] (default 0.2 × the smallest radius).
    #[serde(default)]
    pub skin: Option<f64>,
    /// Blow-up threshold: overlap over the smaller radius (default 0.2).
    #[serde(default)]
    pub max_overlap_fraction: Option<f64>,
}

/// What to do with particles that overlap at the start (`initial_overlap`); maps to
/// [`SimulationSpec::allow_initial_overlap`].
///
/// With `keep`, every pair that overlaps (δ > 0) starts as a contact at the first force
/// evaluation: its JKR contact radius is solved from the overlap, and its tangential (and
/// rolling) displacement starts at zero, because neither a `final.csv` nor a LAMMPS dump carries
/// contact history. This is what LAMMPS does on `read_data`/`read_dump` (history is not in a
/// dump); friction re-mobilises within a few contact times. Pairs within the JKR tension range but
/// not overlapping (δ_c < δ ≤ 0) start apart: a snapshot cannot tell a contact in tension from a
/// near miss, and in a settled bed under gravity contacts sit at δ > 0 (the JKR zero-load overlap
/// a0²/(3R*) is positive).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialOverlap {
    /// An overlapping pair at the start is an input error (particles placed by hand or generated
    /// must not overlap).
    #[default]
    Refuse,
    /// Overlapping pairs start as contacts (a restart from a settled state).
    Keep,
}

fn auto_step() -> serde_yaml::Value {
    serde_yaml::Value::String("auto".into())
}

/// Override for one pair of materials.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InteractionSpec {
    /// The two material names.
    pub materials: [String; 2],
    /// Coefficient of restitution e [-].
    pub restitution: Option<f64>,
    /// Sliding friction μ_s [-].
    pub friction: Option<f64>,
    /// Rolling friction μ_r [-].
    pub rolling_friction: Option<f64>,
    /// Surface energy γ [J/m²].
    pub surface_energy: Option<f64>,
}

/// The box [m] and its periodic axes.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DomainSpec {
    pub min: [f64; 3],
    pub max: [f64; 3],
    #[serde(default)]
    pub periodic: [bool; 3],
}

/// One entry of `particles`: exactly one of an explicit particle (`material`, `radius`,
/// `position`, optional `velocity` and `angular_velocity`, default zero), `{generate: ...}` or
/// `{from: ...}`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticleEntry {
    pub material: Option<String>,
    pub radius: Option<f64>,
    pub position: Option<[f64; 3]>,
    pub velocity: Option<[f64; 3]>,
    pub angular_velocity: Option<[f64; 3]>,
    pub generate: Option<GenerateSpec>,
    pub from: Option<FromSpec>,
}

/// Particles read from a snapshot file, in id order, all of one material.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FromSpec {
    /// A CSV with the columns of `final.csv` ([`crate::snapshot::SNAPSHOT_HEADER`]) or a LAMMPS
    /// text dump (its last frame), read by [`crate::snapshot::read_particles`]; SI units. A
    /// relative path is resolved against the scenario file's directory.
    pub file: PathBuf,
    /// The material (a name of `materials`) of every particle read.
    pub material: String,
}

/// A generated block of particles.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GenerateSpec {
    pub material: String,
    /// Number of particles.
    pub count: usize,
    /// Diameter distribution [m].
    pub diameter: DiameterDistribution,
    /// Box the particles are placed in [m].
    pub region: RegionSpec,
    #[serde(default)]
    pub placement: Placement,
    /// Seed of the ChaCha8 stream.
    pub seed: u64,
    /// Initial velocity of every particle [m/s].
    #[serde(default)]
    pub velocity: [f64; 3],
    /// Satellites on a fraction of the particles, as rigid clumps (`{fraction, ratio}`).
    #[serde(default)]
    pub satellites: Option<dem::Satellites>,
}

/// An axis-aligned box [m].
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegionSpec {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

/// One wall: exactly one shape key, its material, and optional activity window [s].
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallEntry {
    pub plane: Option<PlaneSpec>,
    pub blade: Option<BladeSpec>,
    pub funnel: Option<FunnelSpec>,
    pub cylinder: Option<CylinderSpec>,
    pub dish: Option<DishSpec>,
    pub material: String,
    #[serde(default)]
    pub active_from: f64,
    #[serde(default)]
    pub active_until: Option<f64>,
}

/// An infinite plane; particles stay on the side `normal` points to.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlaneSpec {
    pub point: [f64; 3],
    pub normal: [f64; 3],
}

/// The spreader blade, spanning the y axis.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BladeSpec {
    /// x of the front (leading) face at t = 0 [m].
    pub x: f64,
    /// Height of the lower edge above the platform [m].
    pub gap: f64,
    /// Plate thickness along x [m].
    pub thickness: f64,
    /// Plate height [m].
    pub height: f64,
    /// Velocity [m/s].
    pub velocity: [f64; 3],
    /// Radius of the rounded lower edge [m] (default thickness/2).
    pub edge_radius: Option<f64>,
    /// Height of the platform the gap is measured from [m] (default domain.min z).
    pub platform_z: Option<f64>,
    /// Time the blade starts moving [s] (default 0).
    #[serde(default)]
    pub start: f64,
}

/// A conical funnel (thin shell), axis vertical, outlet at the bottom.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FunnelSpec {
    /// Axis position (x, y) [m].
    pub center: [f64; 2],
    pub outlet_z: f64,
    pub outlet_radius: f64,
    pub top_z: f64,
    pub top_radius: f64,
}

/// A vertical cylinder (thin shell) that can be lifted (the lifted-cylinder repose test).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CylinderSpec {
    pub center: [f64; 2],
    pub radius: f64,
    pub bottom_z: f64,
    pub top_z: f64,
    /// Lift speed [m/s] (0 = fixed).
    #[serde(default)]
    pub lift_speed: f64,
    /// Time the lift starts [s].
    #[serde(default)]
    pub lift_from: f64,
}

/// A finite flat dish; particles whose centre falls below `floor` are removed and counted.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DishSpec {
    pub center: [f64; 3],
    pub radius: f64,
    pub floor: f64,
}

/// A scenario ready to run: the engine's spec plus run control.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub spec: SimulationSpec,
    /// Simulated time [s].
    pub duration: f64,
    /// Output interval [s].
    pub output_interval: f64,
}

/// An error in a scenario file, with the key path and, when known, the line of the file as
/// written.
#[derive(Debug, thiserror::Error)]
#[error("{key}: {message}")]
pub struct KeyError {
    /// Path of the offending key, e.g. `walls[1].blade.gap`.
    pub key: String,
    pub message: String,
    /// The 1-based line of the file the error is at (the parser's, or the key's line found by
    /// [`crate::yaml::line_of`]).
    pub line: Option<usize>,
}

fn err(key: impl Into<String>, message: impl Into<String>) -> KeyError {
    KeyError {
        key: key.into(),
        message: message.into(),
        line: None,
    }
}

/// Parses YAML text into a [`SimFile`], naming the key of any error.
pub fn parse(text: &str) -> Result<SimFile, KeyError> {
    crate::yaml::from_str(text).map_err(|e| {
        let key = if e.key == "." {
            "(top level)".to_string()
        } else {
            e.key
        };
        let msg = e.message;
        // The YAML error may already start with the path; do not say it twice.
        let msg = msg
            .strip_prefix(&format!("{key}: "))
            .map(str::to_string)
            .unwrap_or(msg);
        KeyError {
            line: e.line,
            ..err(key, msg)
        }
    })
}

fn positive(key: &str, v: f64) -> Result<f64, KeyError> {
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(err(key, format!("{v} must be positive")))
    }
}

fn non_negative(key: &str, v: f64) -> Result<f64, KeyError> {
    if v >= 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(err(key, format!("{v} must be >= 0")))
    }
}

impl SimFile {
    /// [`SimFile::to_spec_in`] with relative `from` files read from the current directory.
    pub fn to_spec(&self) -> Result<Scenario, KeyError> {
        self.to_spec_in(Path::new(""))
    }

    /// [`SimFile::to_spec_in`] with relative `from` files read from the directory of
    /// `scenario_path`, the file this was parsed from (what `replicate sim` does).
    pub fn to_spec_for(&self, scenario_path: &Path) -> Result<Scenario, KeyError> {
        self.to_spec_in(scenario_path.parent().unwrap_or(Path::new("")))
    }

    /// Checks every value and builds the engine specification; relative `particles[k].from.file`
    /// paths are resolved against `base_dir` (the scenario file's directory).
    pub fn to_spec_in(&self, base_dir: &Path) -> Result<Scenario, KeyError> {
        let names: Vec<&String> = self.materials.keys().collect();
        if names.is_empty() {
            return Err(err("materials", "at least one material is needed"));
        }
        for (name, m) in &self.materials {
            m.validate().map_err(|e| {
                err(
                    format!("materials.{name}.{}", e.key),
                    format!("= {}: {}", e.value, e.why),
                )
            })?;
        }
        let mat = |key: &str, name: &str| {
            names.iter().position(|n| *n == name).ok_or_else(|| {
                err(
                    key,
                    format!(
                        "unknown material `{name}`; defined: {}",
                        names
                            .iter()
                            .map(|s| s.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                )
            })
        };
        let mut overrides = Vec::new();
        for (k, it) in self.interactions.iter().enumerate() {
            let key = format!("interactions[{k}].materials");
            let values = PairOverride {
                restitution: it.restitution,
                friction: it.friction,
                rolling_friction: it.rolling_friction,
                surface_energy: it.surface_energy,
            };
            overrides.push((
                (mat(&key, &it.materials[0])?, mat(&key, &it.materials[1])?),
                values,
            ));
        }
        let dmin = v3(self.domain.min);
        let dmax = v3(self.domain.max);
        for k in 0..3 {
            if !(dmax[k] > dmin[k]) {
                return Err(err(format!("domain.max[{k}]"), "must exceed domain.min"));
            }
        }
        let domain = Domain {
            min: dmin,
            max: dmax,
            periodic: self.domain.periodic,
        };

        let mut particles = Vec::new();
        let mut clumps: Vec<Vec<usize>> = Vec::new();
        let mut sources: Vec<Source> = Vec::new();
        for (k, p) in self.particles.iter().enumerate() {
            let key = format!("particles[{k}]");
            let explicit = p.material.is_some()
                || p.radius.is_some()
                || p.position.is_some()
                || p.velocity.is_some()
                || p.angular_velocity.is_some();
            let kinds: Vec<&str> = [
                (explicit, "explicit particle fields"),
                (p.generate.is_some(), "`generate`"),
                (p.from.is_some(), "`from`"),
            ]
            .into_iter()
            .filter_map(|(on, name)| on.then_some(name))
            .collect();
            if kinds.len() > 1 {
                return Err(err(
                    &key,
                    format!(
                        "has {}; an entry is exactly one of: an explicit particle (material, \
                         radius, position, velocity, angular_velocity), `generate` or `from`",
                        kinds.join(" and ")
                    ),
                ));
            }
            let first = particles.len();
            if let Some(g) = &p.generate {
                let gk = format!("{key}.generate");
                let m = mat(&format!("{gk}.material"), &g.material)?;
                g.diameter
                    .validate()
                    .map_err(|e| err(format!("{gk}.diameter"), e.to_string()))?;
                if let Some(sat) = &g.satellites {
                    sat.validate()
                        .map_err(|e| err(format!("{gk}.satellites"), e.to_string()))?;
                }
                let (block, members) = dem::generate_clumped_block(
                    g.count,
                    &g.diameter,
                    v3(g.region.min),
                    v3(g.region.max),
                    g.placement,
                    g.seed,
                    g.satellites.as_ref(),
                )
                .map_err(|e| err(format!("{gk}.region"), e.to_string()))?;
                clumps.extend(
                    members
                        .into_iter()
                        .map(|c| c.into_iter().map(|i| first + i).collect::<Vec<_>>()),
                );
                for (pos, r) in block {
                    particles.push(ParticleInit {
                        material: m,
                        radius: r,
                        position: pos,
                        velocity: v3(g.velocity),
                        angular_velocity: V3::zeros(),
                    });
                }
                sources.push(Source {
                    first,
                    key: gk,
                    file: None,
                });
            } else if let Some(f) = &p.from {
                let fk = format!("{key}.from");
                let m = mat(&format!("{fk}.material"), &f.material)?;
                let (path, rows) = read_from(&format!("{fk}.file"), &f.file, base_dir, &domain)?;
                for r in &rows {
                    particles.push(ParticleInit {
                        material: m,
                        radius: r.radius,
                        position: v3(r.position),
                        velocity: v3(r.velocity),
                        angular_velocity: v3(r.angular_velocity),
                    });
                }
                sources.push(Source {
                    first,
                    key: fk,
                    file: Some((path, rows.iter().map(|r| r.id).collect())),
                });
            } else {
                let material = p
                    .material
                    .as_deref()
                    .ok_or_else(|| err(format!("{key}.material"), "missing"))?;
                let radius = p
                    .radius
                    .ok_or_else(|| err(format!("{key}.radius"), "missing"))?;
                let position = p
                    .position
                    .ok_or_else(|| err(format!("{key}.position"), "missing"))?;
                particles.push(ParticleInit {
                    material: mat(&format!("{key}.material"), material)?,
                    radius: positive(&format!("{key}.radius"), radius)?,
                    position: v3(position),
                    velocity: v3(p.velocity.unwrap_or_default()),
                    angular_velocity: v3(p.angular_velocity.unwrap_or_default()),
                });
                sources.push(Source {
                    first,
                    key,
                    file: None,
                });
            }
        }

        let mut walls = Vec::new();
        let mut remove_below: Option<f64> = None;
        for (k, w) in self.walls.iter().enumerate() {
            let key = format!("walls[{k}]");
            let material = mat(&format!("{key}.material"), &w.material)?;
            let shapes = [
                w.plane.is_some(),
                w.blade.is_some(),
                w.funnel.is_some(),
                w.cylinder.is_some(),
                w.dish.is_some(),
            ];
            if shapes.iter().filter(|s| **s).count() != 1 {
                return Err(err(
                    &key,
                    "needs exactly one of plane, blade, funnel, cylinder, dish",
                ));
            }
            let mut wall = if let Some(p) = &w.plane {
                let nrm = v3(p.normal);
                if !(nrm.norm() > 0.0) {
                    return Err(err(
                        format!("{key}.plane.normal"),
                        "must be a non-zero vector",
                    ));
                }
                Wall::fixed(
                    WallShape::Plane {
                        point: v3(p.point),
                        normal: nrm.normalize(),
                    },
                    material,
                )
            } else if let Some(b) = &w.blade {
                let bk = format!("{key}.blade");
                let thickness = positive(&format!("{bk}.thickness"), b.thickness)?;
                let height = positive(&format!("{bk}.height"), b.height)?;
                if !(b.gap >= 0.0) {
                    return Err(err(
                        format!("{bk}.gap"),
                        format!(
                            "{} puts the blade's lower edge below the platform; it must be >= 0",
                            b.gap
                        ),
                    ));
                }
                let edge_radius = b.edge_radius.unwrap_or(0.5 * thickness);
                if !(0.0..=0.5 * thickness).contains(&edge_radius) {
                    return Err(err(
                        format!("{bk}.edge_radius"),
                        format!("{edge_radius} must lie in [0, thickness/2]"),
                    ));
                }
                let mut wall = Wall::fixed(
                    WallShape::Blade {
                        front: b.x,
                        base: b.platform_z.unwrap_or(self.domain.min[2]),
                        gap: b.gap,
                        thickness,
                        height,
                        edge_radius,
                    },
                    material,
                );
                wall.velocity = v3(b.velocity);
                wall.move_from = non_negative(&format!("{bk}.start"), b.start)?;
                wall
            } else if let Some(f) = &w.funnel {
                let fk = format!("{key}.funnel");
                positive(&format!("{fk}.outlet_radius"), f.outlet_radius)?;
                positive(&format!("{fk}.top_radius"), f.top_radius)?;
                if !(f.top_z > f.outlet_z) {
                    return Err(err(format!("{fk}.top_z"), "must be above outlet_z"));
                }
                Wall::fixed(
                    WallShape::Revolved {
                        axis_x: f.center[0],
                        axis_y: f.center[1],
                        rho0: f.outlet_radius,
                        z0: f.outlet_z,
                        rho1: f.top_radius,
                        z1: f.top_z,
                    },
                    material,
                )
            } else if let Some(c) = &w.cylinder {
                let ck = format!("{key}.cylinder");
                positive(&format!("{ck}.radius"), c.radius)?;
                if !(c.top_z > c.bottom_z) {
                    return Err(err(format!("{ck}.top_z"), "must be above bottom_z"));
                }
                let mut wall = Wall::fixed(
                    WallShape::Revolved {
                        axis_x: c.center[0],
                        axis_y: c.center[1],
                        rho0: c.radius,
                        z0: c.bottom_z,
                        rho1: c.radius,
                        z1: c.top_z,
                    },
                    material,
                );
                wall.velocity = V3::new(
                    0.0,
                    0.0,
                    non_negative(&format!("{ck}.lift_speed"), c.lift_speed)?,
                );
                wall.move_from = non_negative(&format!("{ck}.lift_from"), c.lift_from)?;
                wall
            } else {
                let d = w.dish.as_ref().expect("one shape");
                let dk = format!("{key}.dish");
                positive(&format!("{dk}.radius"), d.radius)?;
                if !(d.floor < d.center[2]) {
                    return Err(err(format!("{dk}.floor"), "must lie below the dish"));
                }
                if d.floor <= self.domain.min[2] {
                    return Err(err(
                        format!("{dk}.floor"),
                        "must lie inside the domain (above domain.min z)",
                    ));
                }
                remove_below = Some(remove_below.map_or(d.floor, |f: f64| f.max(d.floor)));
                Wall::fixed(
                    WallShape::Revolved {
                        axis_x: d.center[0],
                        axis_y: d.center[1],
                        rho0: 0.0,
                        z0: d.center[2],
                        rho1: d.radius,
                        z1: d.center[2],
                    },
                    material,
                )
            };
            wall.active_from = non_negative(&format!("{key}.active_from"), w.active_from)?;
            if let Some(u) = w.active_until {
                if !(u > wall.active_from) {
                    return Err(err(
                        format!("{key}.active_until"),
                        "must be after active_from",
                    ));
                }
                wall.active_until = u;
            }
            walls.push(wall);
        }

        let time_step = match &self.time_step {
            serde_yaml::Value::String(s) if s == "auto" => TimeStep::Auto {
                fraction: dem::simulation::AUTO_RAYLEIGH_FRACTION,
            },
            serde_yaml::Value::Number(n) => {
                TimeStep::Fixed(positive("time_step", n.as_f64().unwrap_or(f64::NAN))?)
            }
            serde_yaml::Value::Mapping(m) if m.len() == 1 && m.get("auto").is_some() => {
                let f = m.get("auto").and_then(|v| v.as_f64()).ok_or_else(|| {
                    err(
                        "time_step.auto",
                        "must be a number (fraction of the Rayleigh time)",
                    )
                })?;
                TimeStep::Auto {
                    fraction: positive("time_step.auto", f)?,
                }
            }
            other => {
                return Err(err(
                    "time_step",
                    format!("{other:?} is not `auto`, `{{auto: fraction}}` or a number of seconds"),
                ));
            }
        };
        let duration = positive("duration", self.duration)?;
        let output_interval = positive("output_interval", self.output_interval)?;
        if let Some(s) = self.skin {
            positive("skin", s)?;
        }
        let max_overlap_fraction = positive(
            "max_overlap_fraction",
            self.max_overlap_fraction.unwrap_or(0.2),
        )?;
        if self.initial_overlap == InitialOverlap::Keep {
            check_kept_overlaps(&particles, &clumps, &domain, &sources, max_overlap_fraction)?;
        }
        let scenario = Scenario {
            spec: SimulationSpec {
                materials: self.materials.values().cloned().collect(),
                overrides,
                contact: self.contact,
                gravity: v3(self.gravity),
                domain,
                particles,
                walls,
                remove_below,
                time_step,
                skin: self.skin,
                max_overlap_fraction,
                allow_initial_overlap: self.initial_overlap == InitialOverlap::Keep,
                clumps,
            },
            duration,
            output_interval,
        };
        if self.initial_overlap == InitialOverlap::Refuse {
            refuse_start_overlaps(&scenario.spec, &sources, max_overlap_fraction)?;
        }
        Ok(scenario)
    }
}

/// Where a run of particles came from, for messages: `particles[first..]` up to the next source.
struct Source {
    /// Index of its first particle.
    first: usize,
    /// Its key (`particles[2].from`).
    key: String,
    /// For `from`: the resolved file and the file's id of each particle, in order.
    file: Option<(PathBuf, Vec<usize>)>,
}

/// The key of particle `i`'s source, and a phrase naming where particles `i` and `j` came from
/// (`ids 7 and 9 of bed.csv, `particles[0].from``).
fn describe_pair(sources: &[Source], i: usize, j: usize) -> (&str, String) {
    let find = |i: usize| {
        let k = sources
            .iter()
            .rposition(|s| s.first <= i)
            .expect("every particle has a source");
        (k, &sources[k])
    };
    let ((ki, si), (kj, sj)) = (find(i), find(j));
    let one = |s: &Source, i: usize| match &s.file {
        Some((path, ids)) => format!("id {} of {}, `{}`", ids[i - s.first], path.display(), s.key),
        None => format!("`{}`", s.key),
    };
    let what = match (&si.file, ki == kj) {
        (Some((path, ids)), true) => format!(
            "ids {} and {} of {}, `{}`",
            ids[i - si.first],
            ids[j - si.first],
            path.display(),
            si.key
        ),
        (None, true) => format!("both from `{}`", si.key),
        _ => format!("particle {i}: {}; particle {j}: {}", one(si, i), one(sj, j)),
    };
    (&si.key, what)
}

/// Reads the particles of a `from` block: resolves the path, reads it with
/// [`crate::snapshot::read_particles`], orders by id, and checks what the readers cannot (ids
/// unique, numbers finite, radii positive, positions inside the non-periodic extent of the
/// domain). Positions on periodic axes are wrapped into the box (LAMMPS `xu` columns are
/// unwrapped); positions inside it are kept bit for bit.
fn read_from(
    key: &str,
    file: &Path,
    base_dir: &Path,
    domain: &Domain,
) -> Result<(PathBuf, Vec<crate::snapshot::SnapshotRow>), KeyError> {
    let path = base_dir.join(file);
    // Where a relative path was looked for, when the file is not there.
    let whence = if file.is_absolute() || path.is_file() {
        String::new()
    } else if base_dir.as_os_str().is_empty() {
        format!(
            " (`{}` is relative to the current directory)",
            file.display()
        )
    } else {
        format!(
            " (`{}` is relative to the scenario file's directory, {})",
            file.display(),
            base_dir.display()
        )
    };
    let mut rows =
        crate::snapshot::read_particles(&path).map_err(|e| err(key, format!("{e:#}{whence}")))?;
    let at = |id: usize, what: String| err(key, format!("{}: id {id}: {what}", path.display()));
    if rows.is_empty() {
        return Err(err(
            key,
            format!(
                "{} holds no particles: a `from` block needs at least one",
                path.display()
            ),
        ));
    }
    rows.sort_by_key(|r| r.id);
    if let Some(w) = rows.windows(2).find(|w| w[0].id == w[1].id) {
        return Err(at(
            w[0].id,
            "appears more than once: a snapshot holds each particle once (a `trajectory.csv` \
             holds every frame; use `final.csv`)"
                .into(),
        ));
    }
    let axis = ["x", "y", "z"];
    for r in &mut rows {
        if !(r.radius > 0.0 && r.radius.is_finite()) {
            return Err(at(r.id, format!("radius {} m must be positive", r.radius)));
        }
        for (name, v) in [
            ("position", r.position),
            ("velocity", r.velocity),
            ("angular velocity", r.angular_velocity),
        ] {
            if let Some(a) = (0..3).find(|&a| !v[a].is_finite()) {
                return Err(at(
                    r.id,
                    format!("{name} {} = {} is not finite", axis[a], v[a]),
                ));
            }
        }
        for (a, name) in axis.iter().enumerate() {
            let (lo, hi, x) = (domain.min[a], domain.max[a], r.position[a]);
            if domain.periodic[a] {
                if x < lo || x >= hi {
                    let wrapped = lo + (x - lo).rem_euclid(hi - lo);
                    r.position[a] = if wrapped < hi { wrapped } else { lo };
                }
            } else if x < lo || x > hi {
                return Err(at(
                    r.id,
                    format!(
                        "{name} = {x:e} m lies outside the domain [{lo:e}, {hi:e}] m: widen \
                         `domain` (the file's box is not used) or check the file's units (SI)"
                    ),
                ));
            }
        }
    }
    Ok((path, rows))
}

/// The engine's start check ([`dem::Simulation::new`] refuses overlapping pairs), asked at
/// parse time so that its error ([`dem::EngineError::InitialOverlap`]) can name the sources and
/// the key, and say how to keep the overlaps. Any other error of the engine is left to the run,
/// which reports it as before.
fn refuse_start_overlaps(
    spec: &SimulationSpec,
    sources: &[Source],
    max_overlap_fraction: f64,
) -> Result<(), KeyError> {
    if spec.particles.is_empty() {
        return Ok(());
    }
    let Err(dem::EngineError::InitialOverlap {
        i,
        j,
        distance: r,
        r_i,
        r_j,
    }) = dem::Simulation::new(spec.clone())
    else {
        return Ok(());
    };
    let (key, what) = describe_pair(sources, i, j);
    let ratio = (r_i + r_j - r) / r_i.min(r_j);
    let fix = if ratio > max_overlap_fraction {
        format!(
            "move them apart (an overlap of {ratio:.3} of the smaller radius is beyond \
             `max_overlap_fraction` ({max_overlap_fraction}), so `initial_overlap: keep` \
             cannot start it either)"
        )
    } else {
        "move them apart, or, for a restart from a settled state, set `initial_overlap: \
         keep` to start overlapping pairs as contacts"
            .into()
    };
    Err(err(
        key,
        format!(
            "particles {i} and {j} overlap at the start (centres {r:.4e} m apart, radii \
             {r_i:.4e} + {r_j:.4e} m; {what}): {fix}"
        ),
    ))
}

/// With `initial_overlap: keep`, refuses overlaps beyond `max_overlap_fraction` of the smaller
/// radius, which the engine would report as a blow-up at step 0 with advice on the time step
/// that does not apply: a settled bed overlaps far less, so such a file has the wrong units or
/// sizes. Same grid and pairs as the engine's start check.
fn check_kept_overlaps(
    particles: &[ParticleInit],
    clumps: &[Vec<usize>],
    domain: &Domain,
    sources: &[Source],
    max_overlap_fraction: f64,
) -> Result<(), KeyError> {
    let n = particles.len();
    if n == 0 {
        return Ok(());
    }
    let length = [0, 1, 2].map(|k| domain.max[k] - domain.min[k]);
    let per = dem::neighbor::Periodicity {
        length,
        periodic: domain.periodic,
    };
    let pos: Vec<V3> = particles.iter().map(|p| p.position).collect();
    let radius: Vec<f64> = particles.iter().map(|p| p.radius).collect();
    let max_radius = radius.iter().cloned().fold(0.0, f64::max);
    let mut body_of = vec![usize::MAX; n];
    for (b, members) in clumps.iter().enumerate() {
        for &i in members {
            body_of[i] = b;
        }
    }
    let grid = dem::neighbor::CellGrid::build(
        domain.min,
        length,
        domain.periodic,
        2.0 * max_radius,
        &pos,
        &vec![true; n],
    );
    // (overlap over the smaller radius, i, j) of the worst pair.
    let mut worst: Option<(f64, usize, usize)> = None;
    for i in 0..n {
        grid.for_each_near(&pos[i], |j| {
            if j > i && (body_of[i] == usize::MAX || body_of[i] != body_of[j]) {
                let r = per.delta(&pos[i], &pos[j]).norm();
                let delta = radius[i] + radius[j] - r;
                let ratio = delta / radius[i].min(radius[j]);
                if ratio > max_overlap_fraction && worst.is_none_or(|w| ratio > w.0) {
                    worst = Some((ratio, i, j));
                }
            }
        });
    }
    if let Some((ratio, i, j)) = worst {
        let (key, what) = describe_pair(sources, i, j);
        return Err(err(
            key,
            format!(
                "particles {i} and {j} start overlapping by {ratio:.3} of the smaller radius \
                 ({what}), beyond `max_overlap_fraction` ({max_overlap_fraction}), at which \
                 the engine stops a run as a blow-up; a settled bed overlaps far less: check \
                 that the file is in SI units (LAMMPS `units si`) and whether its size column is \
                 a radius or a diameter"
            ),
        ));
    }
    Ok(())
}
