//! `pipeline.yaml`: the stage definitions, the profiles and every parameter, with validation that
//! names the file, the line and the key.

use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::dem::{ContactModel, Material};
use crate::scenario::PourMethod;

/// The whole file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineFile {
    /// Format version (1).
    pub version: u32,
    /// Materials of the powder and of the platform, blade, funnel and dish.
    pub materials: Materials,
    /// The contact law.
    #[serde(default)]
    pub contact: ContactModel,
    /// Time step as a fraction of the smallest Rayleigh time.
    pub rayleigh_fraction: f64,
    /// How the raking blade is held (`null`: rigid).
    #[serde(default = "compliant_blade")]
    pub blade_mount: Option<crate::scenario::rake::BladeMount>,
    /// Sieved size ranges by name [m].
    pub size_ranges: BTreeMap<String, SizeRange>,
    /// Work scaling: `ci`, `default`, `paper`.
    pub profiles: BTreeMap<String, Profile>,
    /// The stages by name.
    pub stages: BTreeMap<String, StageDef>,
}

fn compliant_blade() -> Option<crate::scenario::rake::BladeMount> {
    Some(Default::default())
}

/// The two materials.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Materials {
    pub powder: Material,
    pub steel: Material,
}

/// A sieve range [m], diameters uniform by number inside it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SizeRange {
    pub min: f64,
    pub max: f64,
}

/// How a profile scales the work. Particle sizes, surface energies, speeds and gaps are never
/// scaled; box length and width are, with particle counts in proportion to the platform area.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// What the profile keeps and loses.
    pub description: String,
    /// Raking box [m]; counts scale by (length × width)/(60 mm × 2 mm).
    pub rake: RakeScale,
    /// Angle-of-repose runs.
    pub drop: DropScale,
    /// Replicate seeds of every job.
    pub seeds: Vec<u64>,
    /// Stages this profile does not run but takes from another profile's store (stage →
    /// profile), e.g. `borrow: {calibrate_gamma: default}`: the paper-scale raking with the
    /// `default` calibration's γ. The borrowed summary's hash is in every dependent job's key,
    /// and every figure drawn from them names the profile it borrowed from.
    #[serde(default)]
    pub borrow: BTreeMap<String, String>,
    /// Its name (the key in `profiles`; set when the file is loaded).
    #[serde(skip)]
    pub name: String,
}

/// Raking box of a profile [m].
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RakeScale {
    pub length: f64,
    pub width: f64,
    pub height: f64,
}

/// Angle-of-repose scaling of a profile.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DropScale {
    /// Particle counts relative to the paper's (10,000 / 6,000 / 4,000).
    pub count_scale: f64,
    /// Longest simulated time of a drop [s].
    pub max_time: f64,
}

/// The paper's raking box [m].
pub const PAPER_BOX: [f64; 2] = [60.0e-3, 2.0e-3];

/// One stage.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum StageDef {
    /// Funnel drops over a grid of surface energies and size ranges; the calibrated γ.
    CalibrateGamma {
        surface_energies: Vec<f64>,
        ranges: Vec<String>,
        /// Particles per range at the paper's scale.
        counts: BTreeMap<String, usize>,
        /// Experimental angles of repose per range [°]: mean and standard deviation.
        experiment_deg: BTreeMap<String, [f64; 2]>,
        method: PourMethod,
        /// When the cylinder starts to rise (the funnel's plug is removed) [s]; the drop
        /// module's 0.05 s when not given.
        #[serde(default)]
        fill_time: Option<f64>,
        /// Used downstream when no size range brackets its experimental angle [J/m²]
        /// (reported as such; the paper's pick).
        fallback_gamma: f64,
        /// Time step as a fraction of the Rayleigh time, where this stage needs a smaller one
        /// than the file's `rayleigh_fraction` (the rule there) [-].
        #[serde(default)]
        rayleigh_fraction: Option<f64>,
    },
    /// Raking by size range (Fig. 9).
    RakeSizeRanges {
        #[serde(default)]
        needs: Vec<String>,
        /// `calibrated` or a pinned value [J/m²].
        surface_energy: serde_yaml::Value,
        ranges: Vec<String>,
        counts: BTreeMap<String, usize>,
        speed: f64,
        gap: f64,
        /// Time step as a fraction of the Rayleigh time, where this stage needs a smaller one
        /// than the file's `rayleigh_fraction` (the rule there) [-].
        #[serde(default)]
        rayleigh_fraction: Option<f64>,
        /// The same for single size ranges (above the stage's own, for those ranges): the step
        /// is a fraction of the smallest particle's Rayleigh time, and how small a fraction the
        /// rule asks for differs with the range (a coarse bed's particles collide where a fine
        /// one's cohere) [-].
        #[serde(default)]
        rayleigh_fraction_by_range: BTreeMap<String, f64>,
    },
    /// Raking over speed × gap (Fig. 10).
    RakeSpeedGap {
        #[serde(default)]
        needs: Vec<String>,
        surface_energy: serde_yaml::Value,
        range: String,
        count: usize,
        speeds: Vec<f64>,
        gaps: Vec<f64>,
        /// Time step as a fraction of the Rayleigh time, where this stage needs a smaller one
        /// than the file's `rayleigh_fraction` (the rule there) [-].
        #[serde(default)]
        rayleigh_fraction: Option<f64>,
    },
    /// Monodisperse raking (Fig. 11), equal powder volume for every diameter.
    MonodisperseSweep {
        #[serde(default)]
        needs: Vec<String>,
        surface_energy: serde_yaml::Value,
        diameters: Vec<f64>,
        speed: f64,
        gap: f64,
        /// The powder volume is that of `count` particles of this size range.
        volume_of: VolumeOf,
        /// Time step as a fraction of the Rayleigh time, where this stage needs a smaller one
        /// than the file's `rayleigh_fraction` (the rule there) [-].
        #[serde(default)]
        rayleigh_fraction: Option<f64>,
    },
    /// The contact-angle histogram of one sweep run (Fig. 12).
    ContactAngles {
        #[serde(default)]
        needs: Vec<String>,
        diameter: f64,
    },
    /// Time-step convergence: representative jobs of other stages rerun at smaller time steps
    /// (fractions of the Rayleigh time), with every seed of the profile; the pipeline's own
    /// step comes from the referenced stage's summary.
    TimestepConvergence {
        #[serde(default)]
        needs: Vec<String>,
        /// Each representative job is rerun at its stage's step divided by each of these
        /// (e.g. `[2, 4]`: half and a quarter of it) [-].
        refinements: Vec<f64>,
        /// The profiles it runs in (all when empty); in the others it has no jobs.
        #[serde(default)]
        profiles: Vec<String>,
        /// The representative jobs: a stage this one needs, and the conditions of one of its
        /// jobs (its params, e.g. `{range: "106-150", gamma: 1.0e-4}`).
        jobs: Vec<ConvergenceJob>,
    },
    /// Pile-size convergence: the angle of repose against the particle count (the dish radius
    /// follows the powder volume, the drop module's rule), per size range and pour method, with
    /// every seed of the profile; the converged count is the smallest whose angle agrees with the
    /// next larger count's within their seed errors (`stages::converged_count`).
    PileSizeConvergence {
        #[serde(default)]
        needs: Vec<String>,
        ranges: Vec<String>,
        /// Surface energy of the powder and of its contacts with steel [J/m²].
        surface_energy: f64,
        /// Particle counts, ascending, used as given (not scaled by the profile) [-].
        counts: Vec<usize>,
        /// How each pile is made; one of each method kind (`cylinder`, `funnel`).
        methods: Vec<PourMethod>,
        /// Seeds of every count (the profile's when empty): the rule needs a seed error, so
        /// a one-seed profile such as `paper` needs its own here.
        #[serde(default)]
        seeds: Vec<u64>,
        /// The profiles it runs in (all when empty); in the others it has no jobs.
        #[serde(default)]
        profiles: Vec<String>,
        /// Time step as a fraction of the Rayleigh time, where this stage needs a smaller one
        /// than the file's `rayleigh_fraction` (the rule there) [-].
        #[serde(default)]
        rayleigh_fraction: Option<f64>,
    },
    /// Critical diameters vs gap, with the sweep's threshold.
    GapAnalysis {
        #[serde(default)]
        needs: Vec<String>,
        gaps: Vec<f64>,
        /// Tolerance on mean z/d above 1 that counts as particles on others.
        tolerance: f64,
    },
}

/// A job of another stage, by its conditions (`timestep_convergence`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvergenceJob {
    pub stage: String,
    pub params: BTreeMap<String, serde_json::Value>,
}

/// A reference powder volume.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VolumeOf {
    pub range: String,
    pub count: usize,
}

impl StageDef {
    /// The stages this one reads.
    pub fn needs(&self) -> &[String] {
        match self {
            StageDef::CalibrateGamma { .. } => &[],
            StageDef::RakeSizeRanges { needs, .. }
            | StageDef::RakeSpeedGap { needs, .. }
            | StageDef::MonodisperseSweep { needs, .. }
            | StageDef::ContactAngles { needs, .. }
            | StageDef::TimestepConvergence { needs, .. }
            | StageDef::PileSizeConvergence { needs, .. }
            | StageDef::GapAnalysis { needs, .. } => needs,
        }
    }

    /// The stage's own time step as a fraction of the Rayleigh time, where it sets one
    /// (`None`: the file's `rayleigh_fraction`; always `None` for stages that do not simulate).
    pub fn rayleigh_fraction(&self) -> Option<f64> {
        match self {
            StageDef::CalibrateGamma {
                rayleigh_fraction, ..
            }
            | StageDef::RakeSizeRanges {
                rayleigh_fraction, ..
            }
            | StageDef::RakeSpeedGap {
                rayleigh_fraction, ..
            }
            | StageDef::MonodisperseSweep {
                rayleigh_fraction, ..
            }
            | StageDef::PileSizeConvergence {
                rayleigh_fraction, ..
            } => *rayleigh_fraction,
            _ => None,
        }
    }

    /// The step of one of the stage's jobs, by its conditions (`params`, e.g. `{range:
    /// "106-150"}`): the stage's `rayleigh_fraction_by_range` for the job's range where it
    /// gives one, else [`StageDef::rayleigh_fraction`] (`None`: the file's).
    pub fn rayleigh_fraction_for(
        &self,
        params: &BTreeMap<String, serde_json::Value>,
    ) -> Option<f64> {
        if let StageDef::RakeSizeRanges {
            rayleigh_fraction_by_range,
            ..
        } = self
            && let Some(fr) = params
                .get("range")
                .and_then(|r| r.as_str())
                .and_then(|r| rayleigh_fraction_by_range.get(r))
        {
            return Some(*fr);
        }
        self.rayleigh_fraction()
    }

    /// The kind name, as in the file.
    pub fn kind(&self) -> &'static str {
        match self {
            StageDef::CalibrateGamma { .. } => "calibrate_gamma",
            StageDef::RakeSizeRanges { .. } => "rake_size_ranges",
            StageDef::RakeSpeedGap { .. } => "rake_speed_gap",
            StageDef::MonodisperseSweep { .. } => "monodisperse_sweep",
            StageDef::ContactAngles { .. } => "contact_angles",
            StageDef::GapAnalysis { .. } => "gap_analysis",
            StageDef::TimestepConvergence { .. } => "timestep_convergence",
            StageDef::PileSizeConvergence { .. } => "pile_size_convergence",
        }
    }
}

/// A surface-energy choice of a raking stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gamma {
    /// From `calibrate_gamma`.
    Calibrated,
    /// Pinned [J/m²].
    Pinned(f64),
}

/// An error in `pipeline.yaml`: file, line (when known) and key.
#[derive(Debug, thiserror::Error)]
#[error("{file}:{line}: {key}: {message}")]
pub struct ConfigError {
    pub file: String,
    pub line: String,
    pub key: String,
    pub message: String,
}

/// A profile name that `pipeline.yaml` does not define (`known`: the profiles it does).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("unknown profile `{name}`; profiles: {}", .known.join(", "))]
pub struct UnknownProfile {
    pub name: String,
    pub known: Vec<String>,
}

pub use crate::yaml::line_of;

/// The loaded file with its path and text (for error lines).
#[derive(Debug, Clone)]
pub struct Pipeline {
    pub path: PathBuf,
    pub text: String,
    pub file: PipelineFile,
}

impl Pipeline {
    /// A profile by name; the error lists the profiles.
    pub fn profile(&self, name: &str) -> Result<&Profile, UnknownProfile> {
        self.file.profiles.get(name).ok_or_else(|| UnknownProfile {
            name: name.to_string(),
            known: self.file.profiles.keys().cloned().collect(),
        })
    }

    /// Reads and validates `pipeline.yaml`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let fname = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: fname.clone(),
            line: "-".into(),
            key: "(file)".into(),
            message: if e.kind() == std::io::ErrorKind::NotFound {
                format!(
                    "{e} (looked for relative to {}): run from the repository root or pass \
                     --pipeline PATH",
                    std::env::current_dir().map_or("?".into(), |d| d.display().to_string())
                )
            } else {
                e.to_string()
            },
        })?;
        let file: PipelineFile = crate::yaml::from_str(&text).map_err(|e| {
            let key = e.key;
            let msg = e.message;
            // An unknown key is found by name under its parent (positions inside tagged
            // enums are lost by the parser); otherwise the parser's own line.
            let unknown = msg
                .split("unknown field `")
                .nth(1)
                .and_then(|r| r.split('`').next())
                .map(str::to_string);
            let line = unknown
                .and_then(|u| line_of(&text, &format!("{key}.{u}")))
                .or(e.line)
                .or_else(|| line_of(&text, &key))
                .map(|l| l.to_string())
                .unwrap_or_else(|| "-".into());
            let msg = match msg.split_once("unknown field") {
                Some((_, rest)) => format!("unknown field{rest}"),
                None => msg,
            };
            ConfigError {
                file: fname.clone(),
                line,
                key,
                message: msg,
            }
        })?;
        let mut file = file;
        for (name, p) in file.profiles.iter_mut() {
            p.name = name.clone();
        }
        let p = Pipeline {
            path: path.to_path_buf(),
            text,
            file,
        };
        p.validate()?;
        Ok(p)
    }

    fn error(&self, key: &str, message: impl Into<String>) -> ConfigError {
        ConfigError {
            file: self.path.display().to_string(),
            line: line_of(&self.text, key)
                .map(|l| l.to_string())
                .unwrap_or_else(|| "-".into()),
            key: key.to_string(),
            message: message.into(),
        }
    }

    /// The time step of a stage's job with the conditions `params`, as a fraction of the
    /// Rayleigh time: the stage's own for the job ([`StageDef::rayleigh_fraction_for`]), or
    /// the file's.
    pub fn step_of(&self, stage: &str, params: &BTreeMap<String, serde_json::Value>) -> f64 {
        self.file
            .stages
            .get(stage)
            .and_then(|d| d.rayleigh_fraction_for(params))
            .unwrap_or(self.file.rayleigh_fraction)
    }

    /// The surface-energy choice of a stage.
    pub fn gamma_of(&self, stage: &str, v: &serde_yaml::Value) -> Result<Gamma, ConfigError> {
        let key = format!("stages.{stage}.surface_energy");
        match v {
            serde_yaml::Value::String(s) if s == "calibrated" => Ok(Gamma::Calibrated),
            serde_yaml::Value::Number(n) => match n.as_f64() {
                Some(g) if g >= 0.0 => Ok(Gamma::Pinned(g)),
                _ => Err(self.error(&key, "a pinned surface energy must be >= 0 J/m²")),
            },
            _ => Err(self.error(&key, "must be `calibrated` or a number in J/m²")),
        }
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let f = &self.file;
        if f.version != 1 {
            return Err(self.error(
                "version",
                format!("{} is not a known version (1)", f.version),
            ));
        }
        for (name, m) in [
            ("powder", &f.materials.powder),
            ("steel", &f.materials.steel),
        ] {
            m.validate().map_err(|e| {
                self.error(
                    &format!("materials.{name}.{}", e.key),
                    format!("= {}: {}", e.value, e.why),
                )
            })?;
        }
        if !(f.rayleigh_fraction > 0.0
            && f.rayleigh_fraction <= crate::dem::simulation::MAX_RAYLEIGH_FRACTION)
        {
            return Err(self.error("rayleigh_fraction", "must lie in (0, 0.5]"));
        }
        for (n, r) in &f.size_ranges {
            if !(r.min > 0.0 && r.max >= r.min) {
                return Err(
                    self.error(&format!("size_ranges.{n}"), "needs 0 < min <= max (metres)")
                );
            }
        }
        let dmax_all = f.size_ranges.values().map(|r| r.max).fold(0.0, f64::max);
        for (n, p) in &f.profiles {
            let k = format!("profiles.{n}");
            let cells = [
                p.rake.length / crate::analysis::BED_CELL[0],
                p.rake.width / crate::analysis::BED_CELL[1],
            ];
            for (axis, c) in ["length", "width"].iter().zip(cells) {
                if !(c >= 1.0 && (c - c.round()).abs() < 1e-6 * c) {
                    return Err(self.error(
                        &format!("{k}.rake.{axis}"),
                        "must be a whole number of 400 µm (length) / 500 µm (width) cells",
                    ));
                }
            }
            if p.rake.height <= 0.0 {
                return Err(self.error(&format!("{k}.rake.height"), "must be positive"));
            }
            if !(p.drop.count_scale > 0.0 && p.drop.max_time > 0.0) {
                return Err(self.error(
                    &format!("{k}.drop"),
                    "count_scale and max_time must be positive",
                ));
            }
            if p.seeds.is_empty() {
                return Err(self.error(&format!("{k}.seeds"), "needs at least one seed"));
            }
            for (stage, from) in &p.borrow {
                let key = format!("{k}.borrow.{stage}");
                if !f.stages.contains_key(stage) {
                    return Err(self.error(&key, format!("`{stage}` is not a stage")));
                }
                match f.profiles.get(from) {
                    None => {
                        return Err(self.error(&key, format!("`{from}` is not a profile")));
                    }
                    Some(_) if from == n => {
                        return Err(self.error(&key, "a profile cannot borrow from itself"));
                    }
                    Some(q) if q.borrow.contains_key(stage) => {
                        return Err(self.error(
                            &key,
                            format!("profile `{from}` borrows `{stage}` too: name the profile that runs it"),
                        ));
                    }
                    Some(_) => {}
                }
            }
            if 2.0 * dmax_all > p.rake.width {
                return Err(self.error(
                    &format!("{k}.rake.width"),
                    format!(
                        "{} m is less than two of the largest particles ({} m)",
                        p.rake.width, dmax_all
                    ),
                ));
            }
        }
        for name in ["ci", "default", "paper"] {
            if !f.profiles.contains_key(name) {
                return Err(self.error("profiles", format!("profile `{name}` is missing")));
            }
        }
        let range_ok = |key: String, r: &str| -> Result<(), ConfigError> {
            if f.size_ranges.contains_key(r) {
                Ok(())
            } else {
                Err(self.error(
                    &key,
                    format!(
                        "unknown size range `{r}`; defined: {}",
                        f.size_ranges.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                ))
            }
        };
        for (sname, st) in &f.stages {
            let k = format!("stages.{sname}");
            if let Some(fr) = st.rayleigh_fraction()
                && !(fr > 0.0 && fr <= crate::dem::simulation::MAX_RAYLEIGH_FRACTION)
            {
                return Err(self.error(&format!("{k}.rayleigh_fraction"), "must lie in (0, 0.5]"));
            }
            if let StageDef::RakeSizeRanges {
                ranges,
                rayleigh_fraction_by_range,
                ..
            } = st
            {
                for (r, &fr) in rayleigh_fraction_by_range {
                    let key = format!("{k}.rayleigh_fraction_by_range.{r}");
                    if !ranges.contains(r) {
                        return Err(self.error(
                            &key,
                            format!(
                                "`{r}` is not one of the stage's ranges ({}); give a step only for a range it runs",
                                ranges.join(", ")
                            ),
                        ));
                    }
                    if !(fr > 0.0 && fr <= crate::dem::simulation::MAX_RAYLEIGH_FRACTION) {
                        return Err(self.error(&key, "must lie in (0, 0.5]"));
                    }
                }
            }
            for (i, dep) in st.needs().iter().enumerate() {
                if !f.stages.contains_key(dep) {
                    return Err(
                        self.error(&format!("{k}.needs[{i}]"), format!("unknown stage `{dep}`"))
                    );
                }
            }
            let check_gap = |key: String, g: f64| -> Result<(), ConfigError> {
                if g >= 0.0 {
                    Ok(())
                } else {
                    Err(self.error(
                        &key,
                        format!("{g} puts the blade below the platform: a gap must be >= 0 m"),
                    ))
                }
            };
            let check_speed = |key: String, v: f64| -> Result<(), ConfigError> {
                if v > 0.0 {
                    Ok(())
                } else {
                    Err(self.error(&key, "a blade speed must be > 0 m/s"))
                }
            };
            let check_count = |key: String, n: usize| -> Result<(), ConfigError> {
                if n > 0 {
                    Ok(())
                } else {
                    Err(self.error(&key, "must be a positive particle count"))
                }
            };
            let check_method = |key: String, m: &PourMethod| -> Result<(), ConfigError> {
                m.check().map_err(|e| {
                    self.error(
                        &format!("{key}.{}", e.key),
                        format!("{}: {}", e.value, e.why),
                    )
                })
            };
            match st {
                StageDef::CalibrateGamma {
                    surface_energies,
                    ranges,
                    counts,
                    experiment_deg,
                    method,
                    fallback_gamma,
                    fill_time,
                    ..
                } => {
                    check_method(format!("{k}.method"), method)?;
                    if let Some(t) = fill_time
                        && !(*t > 0.0
                            && *t
                                < f.profiles
                                    .values()
                                    .map(|p| p.drop.max_time)
                                    .fold(f64::INFINITY, f64::min))
                    {
                        return Err(self.error(
                            &format!("{k}.fill_time"),
                            format!("{t} s: the fill must last > 0 s and end before every profile's drop max_time"),
                        ));
                    }
                    if !(*fallback_gamma >= 0.0 && fallback_gamma.is_finite()) {
                        return Err(self.error(
                            &format!("{k}.fallback_gamma"),
                            "must be >= 0 J/m² (the paper's pick: 1.0e-4)",
                        ));
                    }
                    for (r, n) in counts {
                        check_count(format!("{k}.counts.{r}"), *n)?;
                    }
                    for (r, [mean, sd]) in experiment_deg {
                        if !(*mean > 0.0 && *mean < 90.0 && *sd >= 0.0 && sd.is_finite()) {
                            return Err(self.error(
                                &format!("{k}.experiment_deg.{r}"),
                                format!("[{mean}, {sd}]: an angle of repose in (0, 90)° and its standard deviation >= 0"),
                            ));
                        }
                    }
                    for (i, g) in surface_energies.iter().enumerate() {
                        if !(*g >= 0.0) {
                            return Err(self.error(
                                &format!("{k}.surface_energies[{i}]"),
                                "must be >= 0 J/m²",
                            ));
                        }
                    }
                    for (i, r) in ranges.iter().enumerate() {
                        range_ok(format!("{k}.ranges[{i}]"), r)?;
                        if !counts.contains_key(r) || !experiment_deg.contains_key(r) {
                            return Err(self.error(
                                &format!("{k}.ranges[{i}]"),
                                format!("`{r}` needs an entry in counts and experiment_deg"),
                            ));
                        }
                    }
                }
                StageDef::RakeSizeRanges {
                    surface_energy,
                    ranges,
                    counts,
                    speed,
                    gap,
                    ..
                } => {
                    self.gamma_of(sname, surface_energy)?;
                    for (r, n) in counts {
                        check_count(format!("{k}.counts.{r}"), *n)?;
                    }
                    for (i, r) in ranges.iter().enumerate() {
                        range_ok(format!("{k}.ranges[{i}]"), r)?;
                        if !counts.contains_key(r) {
                            return Err(
                                self.error(&format!("{k}.counts"), format!("no count for `{r}`"))
                            );
                        }
                    }
                    check_speed(format!("{k}.speed"), *speed)?;
                    check_gap(format!("{k}.gap"), *gap)?;
                }
                StageDef::RakeSpeedGap {
                    surface_energy,
                    range,
                    count,
                    speeds,
                    gaps,
                    ..
                } => {
                    self.gamma_of(sname, surface_energy)?;
                    check_count(format!("{k}.count"), *count)?;
                    range_ok(format!("{k}.range"), range)?;
                    for (i, v) in speeds.iter().enumerate() {
                        check_speed(format!("{k}.speeds[{i}]"), *v)?;
                    }
                    for (i, g) in gaps.iter().enumerate() {
                        check_gap(format!("{k}.gaps[{i}]"), *g)?;
                    }
                }
                StageDef::MonodisperseSweep {
                    surface_energy,
                    diameters,
                    speed,
                    gap,
                    volume_of,
                    ..
                } => {
                    self.gamma_of(sname, surface_energy)?;
                    check_speed(format!("{k}.speed"), *speed)?;
                    check_gap(format!("{k}.gap"), *gap)?;
                    range_ok(format!("{k}.volume_of.range"), &volume_of.range)?;
                    check_count(format!("{k}.volume_of.count"), volume_of.count)?;
                    for (pn, p) in &f.profiles {
                        for (i, d) in diameters.iter().enumerate() {
                            if !(*d > 0.0) {
                                return Err(
                                    self.error(&format!("{k}.diameters[{i}]"), "must be > 0 m")
                                );
                            }
                            if 2.0 * d > p.rake.width || 2.0 * d > p.rake.height {
                                return Err(self.error(&format!("{k}.diameters[{i}]"), format!("a {d} m particle is larger than half the `{pn}` profile's box")));
                            }
                        }
                    }
                }
                StageDef::ContactAngles { diameter, needs } => {
                    let sweep = needs.iter().find(|n| {
                        matches!(f.stages.get(*n), Some(StageDef::MonodisperseSweep { .. }))
                    });
                    match sweep.and_then(|n| f.stages.get(n)) {
                        Some(StageDef::MonodisperseSweep { diameters, .. })
                            if diameters.iter().any(|d| (d - diameter).abs() < 1e-12) => {}
                        _ => return Err(self.error(
                            &format!("{k}.diameter"),
                            "must be one of the diameters of a monodisperse_sweep stage it needs",
                        )),
                    }
                }
                StageDef::TimestepConvergence {
                    refinements,
                    jobs,
                    needs,
                    profiles,
                } => {
                    for (i, p) in profiles.iter().enumerate() {
                        if !f.profiles.contains_key(p) {
                            return Err(self.error(
                                &format!("{k}.profiles[{i}]"),
                                format!("unknown profile `{p}`"),
                            ));
                        }
                    }
                    for (i, r) in refinements.iter().enumerate() {
                        if !(*r > 1.0 && r.is_finite()) {
                            return Err(self.error(
                                &format!("{k}.refinements[{i}]"),
                                "must be a finite number > 1 (the step is divided by it)",
                            ));
                        }
                    }
                    for (i, j) in jobs.iter().enumerate() {
                        let runs_jobs = matches!(
                            f.stages.get(&j.stage),
                            Some(
                                StageDef::CalibrateGamma { .. }
                                    | StageDef::RakeSizeRanges { .. }
                                    | StageDef::RakeSpeedGap { .. }
                                    | StageDef::MonodisperseSweep { .. }
                                    | StageDef::PileSizeConvergence { .. }
                            )
                        );
                        if !runs_jobs || !needs.contains(&j.stage) {
                            return Err(self.error(
                                &format!("{k}.jobs[{i}].stage"),
                                format!(
                                    "`{}` must be a stage that runs simulations and is listed in `needs`",
                                    j.stage
                                ),
                            ));
                        }
                    }
                }
                StageDef::PileSizeConvergence {
                    ranges,
                    surface_energy,
                    counts,
                    methods,
                    profiles,
                    ..
                } => {
                    if ranges.is_empty() {
                        return Err(
                            self.error(&format!("{k}.ranges"), "needs at least one size range")
                        );
                    }
                    for (i, r) in ranges.iter().enumerate() {
                        range_ok(format!("{k}.ranges[{i}]"), r)?;
                    }
                    if !(*surface_energy >= 0.0 && surface_energy.is_finite()) {
                        return Err(self.error(&format!("{k}.surface_energy"), "must be >= 0 J/m²"));
                    }
                    if counts.len() < 2 {
                        return Err(self.error(
                            &format!("{k}.counts"),
                            "needs at least two particle counts (each is compared with the next larger)",
                        ));
                    }
                    for (i, w) in counts.windows(2).enumerate() {
                        if w[0] == 0 || w[1] <= w[0] {
                            return Err(self.error(
                                &format!("{k}.counts[{}]", i + 1),
                                format!(
                                    "counts must be positive and strictly ascending ({} after {})",
                                    w[1], w[0]
                                ),
                            ));
                        }
                    }
                    if methods.is_empty() {
                        return Err(
                            self.error(&format!("{k}.methods"), "needs at least one pour method")
                        );
                    }
                    for (i, m) in methods.iter().enumerate() {
                        check_method(format!("{k}.methods[{i}]"), m)?;
                        let name = super::job::method_name(m);
                        if methods[..i]
                            .iter()
                            .any(|o| super::job::method_name(o) == name)
                        {
                            return Err(self.error(
                                &format!("{k}.methods[{i}]"),
                                format!("a second `{name}` method: one of each kind (the jobs are labelled by it)"),
                            ));
                        }
                    }
                    for (i, p) in profiles.iter().enumerate() {
                        if !f.profiles.contains_key(p) {
                            return Err(self.error(
                                &format!("{k}.profiles[{i}]"),
                                format!("unknown profile `{p}`"),
                            ));
                        }
                    }
                }
                StageDef::GapAnalysis {
                    gaps, tolerance, ..
                } => {
                    if !(*tolerance > 0.0 && tolerance.is_finite()) {
                        return Err(self.error(
                            &format!("{k}.tolerance"),
                            "must be > 0: the mean z/d above 1 that counts as particles on others",
                        ));
                    }
                    for (i, g) in gaps.iter().enumerate() {
                        if !(*g > 0.0) {
                            return Err(
                                self.error(&format!("{k}.gaps[{i}]"), "a gap must be > 0 m")
                            );
                        }
                    }
                }
            }
        }
        // Cycles.
        let order = self.topological_order();
        if order.len() != f.stages.len() {
            let stuck: Vec<&String> = f.stages.keys().filter(|s| !order.contains(s)).collect();
            return Err(self.error(
                &format!("stages.{}", stuck[0]),
                format!("the stages {stuck:?} form a cycle through `needs`"),
            ));
        }
        // A convergence job is planned with the summaries its stage needs (after the cycle
        // check: a cycle would show up here first).
        for (sname, st) in &f.stages {
            if let StageDef::TimestepConvergence { jobs, needs, .. } = st {
                for j in jobs {
                    if let Some(n) = f.stages[&j.stage]
                        .needs()
                        .iter()
                        .find(|n| !needs.contains(n))
                    {
                        return Err(self.error(
                            &format!("stages.{sname}.needs"),
                            format!("must also list `{n}`, which `{}` needs", j.stage),
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// The stages in an order where every stage follows those it needs (Kahn's algorithm with
    /// ties broken by name, so the order is stable).
    pub fn topological_order(&self) -> Vec<String> {
        let stages = &self.file.stages;
        let mut done: Vec<String> = Vec::new();
        loop {
            let next = stages
                .iter()
                .find(|(n, s)| !done.contains(n) && s.needs().iter().all(|d| done.contains(d)))
                .map(|(n, _)| n.clone());
            match next {
                Some(n) => done.push(n),
                None => break,
            }
        }
        done
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_of_finds_nested_keys_and_list_items() {
        let text = "a: 1\nstages:\n  one:\n    kind: x\n    gaps: [1, -2]\n  two:\n    needs:\n      - one\n      - three\n";
        assert_eq!(line_of(text, "stages.one.gaps[1]"), Some(5));
        assert_eq!(line_of(text, "stages.two.needs[1]"), Some(9));
        assert_eq!(line_of(text, "stages.two"), Some(6));
        assert_eq!(line_of(text, "a"), Some(1));
    }
}
