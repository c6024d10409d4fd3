//! The recordings file: measured observations that a model is compared with (YAML, SI units,
//! unknown keys rejected).
//!
//! A recording is one measured number (or curve) with its uncertainty, the conditions the
//! experiment varied and, where it differs from the default, the set-up it was made with, so that
//! recordings made elsewhere (a lab, another code) can be simulated as they were made:
//!
//! ```yaml
//! version: 1
//! description: "free text"                # optional
//! observations:
//!   - id: repose-45-75-exp                # unique; letters, digits, '-', '_', '.'
//!     observable: angle_of_repose         # see Observable (its unit is fixed)
//!     conditions:
//!       range: [45.0e-6, 75.0e-6]         # sieve range [m], or `diameter: 80.0e-6`; exactly one
//!       surface_energy: 1.0e-4            # [J/m²], only where it is a setting (a simulation)
//!       speed: 0.04                       # blade speed [m/s], raking observables only (required)
//!       gap: 1.5e-4                       # blade gap [m], raking observables only (required)
//!     setup:                              # optional, where the set-up differs from the default
//!       method: funnel                    # or cylinder (repose only)
//!       funnel_height: 0.05               # [m] (repose only; with method: funnel)
//!       funnel_outlet: 2.5e-3             # [m] outlet diameter; the model keeps it in particle
//!                                         #   diameters (default 8 largest diameters)
//!       dish_radius: 0.03                 # [m] (repose only)
//!     value: 25.6                         # scalar observables ...
//!     uncertainty: 0.7                    # ... one standard deviation, same unit, > 0
//!     # curve: {x: [...], y: [...], uncertainty: 0.1 or [...]}   # curve observables instead
//!     unit: deg                           # must be the observable's unit
//!     source: "paper Sect. 3.1"           # required
//! ```
//!
//! Parsing goes through [`crate::yaml::from_str`], so an unknown key, an unknown observable or a
//! wrong type is reported with its path and line; every rule serde cannot express (units, exactly one of
//! `range`/`diameter`, raking conditions on raking observables only, positive uncertainties, ...)
//! is checked in [`Recordings::validate`]. Every error names the file, the observation (by id and
//! index, or by index where the id is missing), the key, and says how to fix it
//! (`tests/fixtures/recordings/bad/` holds one file per rule with the message it produces).
//!
//! [`to_yaml`] writes a file that [`parse`] reads back equal (numbers in shortest round-trip form),
//! so generated recordings (`replicate conceal`) go through the same checks as hand-written ones.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// The file format version this module reads and writes.
pub const VERSION: u32 = 1;

/// A recordings file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recordings {
    /// File format version; must be [`VERSION`].
    pub version: u32,
    /// Free text: where the recordings come from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// The observations, at least one, ids unique.
    pub observations: Vec<Observation>,
}

/// One measured observation: a scalar (`value`, `uncertainty`) or a curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Observation {
    /// Unique name within the file (letters, digits, `-`, `_`, `.`).
    pub id: String,
    /// What was measured.
    pub observable: Observable,
    /// What the experiment varied.
    pub conditions: Conditions,
    /// How it was made, where that differs from the default set-up.
    #[serde(default, skip_serializing_if = "Setup::is_default")]
    pub setup: Setup,
    /// The measured value of a scalar observable, in [`Observable::unit`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<f64>,
    /// One standard deviation of `value`, same unit, > 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<f64>,
    /// The measured curve of a curve observable.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub curve: Option<Curve>,
    /// The unit of `value` (or the curve's y); must equal [`Observable::unit`].
    pub unit: String,
    /// Where the number comes from (paper section, table, figure; lab and date), non-empty.
    pub source: String,
}

/// The observables a recording can hold, each with a fixed unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Observable {
    /// Angle of repose of a poured pile [deg].
    AngleOfRepose,
    /// Mass on the dish's balance vs time: a curve, x = time [s], y = mass [kg] (repose).
    BalanceMass,
    /// Area ratio of the raked bed (covered fraction of the platform) [-].
    AreaRatio,
    /// Standard deviation of the area ratio over the bed's cells [-].
    AreaRatioSpread,
    /// Volume fraction of the bed in cells × [platform, gap] [-].
    VolumeFraction,
    /// Mean particle height over diameter, (z − z_p + R)/(2R) averaged [-].
    MeanZOverD,
    /// Number-mean diameter of the particles left on the platform [m], as image analysis of
    /// the spread layer sizes them: a clump (a particle with a satellite) counts as one particle
    /// of its volume-equivalent diameter.
    LayerMeanDiameter,
    /// Bed height vs position: a curve, x = position along the raking direction [m], y = bed
    /// height [m] (raking).
    HeightProfile,
}

impl Observable {
    /// The measurement noise (one standard deviation) of a recorded value of this observable:
    /// what concealment adds to each recorded value, and the floor of a spread in discovery.
    pub fn measurement_noise(self) -> f64 {
        match self {
            Observable::AngleOfRepose => 0.5,
            Observable::AreaRatio | Observable::AreaRatioSpread => 0.01,
            Observable::VolumeFraction => 0.005,
            Observable::MeanZOverD => 0.02,
            // Image analysis of the layer: 1 µm on the mean of some hundred particles sized at
            // about 1 µm per pixel (calibration, focus and edge detection).
            Observable::LayerMeanDiameter => 1.0e-6,
            // A profilometer scan of the bed: 5 µm, a tenth of the finest particles.
            Observable::HeightProfile => 5.0e-6,
            Observable::BalanceMass => f64::NAN,
        }
    }

    /// Every observable, in file order of the documentation.
    pub const ALL: [Observable; 8] = [
        Observable::AngleOfRepose,
        Observable::BalanceMass,
        Observable::AreaRatio,
        Observable::AreaRatioSpread,
        Observable::VolumeFraction,
        Observable::MeanZOverD,
        Observable::LayerMeanDiameter,
        Observable::HeightProfile,
    ];

    /// The name used in files (`angle_of_repose`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Observable::AngleOfRepose => "angle_of_repose",
            Observable::BalanceMass => "balance_mass",
            Observable::AreaRatio => "area_ratio",
            Observable::AreaRatioSpread => "area_ratio_spread",
            Observable::VolumeFraction => "volume_fraction",
            Observable::MeanZOverD => "mean_z_over_d",
            Observable::LayerMeanDiameter => "layer_mean_diameter",
            Observable::HeightProfile => "height_profile",
        }
    }

    /// The unit of the value (of y for a curve): `deg`, `-`, `kg` or `m`.
    pub fn unit(self) -> &'static str {
        match self {
            Observable::AngleOfRepose => "deg",
            Observable::BalanceMass => "kg",
            Observable::AreaRatio
            | Observable::AreaRatioSpread
            | Observable::VolumeFraction
            | Observable::MeanZOverD => "-",
            Observable::LayerMeanDiameter | Observable::HeightProfile => "m",
        }
    }

    /// The unit of a curve's x (`s` or `m`), `None` for a scalar observable.
    pub fn x_unit(self) -> Option<&'static str> {
        match self {
            Observable::BalanceMass => Some("s"),
            Observable::HeightProfile => Some("m"),
            _ => None,
        }
    }

    /// Whether the observable is a curve (`curve:`) rather than a scalar (`value:`).
    pub fn is_curve(self) -> bool {
        self.x_unit().is_some()
    }

    /// Whether it is measured on a raked bed (needs `speed` and `gap`).
    pub fn is_raking(self) -> bool {
        !self.is_repose()
    }

    /// Whether it is measured on a poured pile (the angle-of-repose experiment).
    pub fn is_repose(self) -> bool {
        matches!(self, Observable::AngleOfRepose | Observable::BalanceMass)
    }
}

impl fmt::Display for Observable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What the experiment varied. SI units.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Conditions {
    /// Sieve range `[min, max]` [m] (diameters uniform by number inside); or `diameter`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range: Option<[f64; 2]>,
    /// Monodisperse diameter [m]; or `range`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diameter: Option<f64>,
    /// Surface energy γ [J/m²], only where it is a setting (a simulation's input); absent for
    /// lab data.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub surface_energy: Option<f64>,
    /// Blade speed v [m/s] (raking observables only, required there).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed: Option<f64>,
    /// Blade gap δ [m] (raking observables only, required there).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gap: Option<f64>,
}

impl Conditions {
    /// The particle size the residual trends are taken against [m]: the diameter, or the middle
    /// of the sieve range `(min + max)/2` (the paper's "average particle size" of Fig. 9).
    pub fn mean_diameter(&self) -> Option<f64> {
        match (self.range, self.diameter) {
            (Some([lo, hi]), _) => Some(0.5 * (lo + hi)),
            (None, Some(d)) => Some(d),
            (None, None) => None,
        }
    }
}

/// How a pile is made (repose observables).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PileMethod {
    /// Poured through a funnel onto the dish (the paper's method).
    Funnel,
    /// A filled cylinder standing on the dish, lifted off it.
    Cylinder,
}

impl PileMethod {
    /// Its name in recordings files and job labels: `funnel` or `cylinder`.
    pub fn name(self) -> &'static str {
        match self {
            PileMethod::Funnel => "funnel",
            PileMethod::Cylinder => "cylinder",
        }
    }
}

/// The set-up, where it differs from the default (every key optional). SI units.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Setup {
    /// Funnel or lifted cylinder (repose only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub method: Option<PileMethod>,
    /// Diameter of the funnel's outlet [m] (repose, `method: funnel`). The model's funnel keeps
    /// it at the same width in largest particle diameters (arching depends on that ratio); when
    /// absent, 8 largest diameters.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub funnel_outlet: Option<f64>,
    /// Height of the funnel's outlet above the dish [m] (repose, `method: funnel`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub funnel_height: Option<f64>,
    /// Cylinder radius over the dish radius, in (0, 1) (repose, `method: cylinder`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cylinder_radius_ratio: Option<f64>,
    /// Speed at which the cylinder is lifted [m/s] (repose, `method: cylinder`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lift_speed: Option<f64>,
    /// Radius of the dish [m] (repose).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dish_radius: Option<f64>,
    /// Platform `[length, width]` [m] (raking).
    #[serde(default, rename = "box", skip_serializing_if = "Option::is_none")]
    pub box_size: Option<[f64; 2]>,
    /// Number of particles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<u64>,
}

impl Setup {
    /// Whether nothing differs from the default set-up.
    pub fn is_default(&self) -> bool {
        *self == Setup::default()
    }
}

/// A measured curve: `y(x)` with its uncertainty.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Curve {
    /// Abscissae, strictly increasing, in [`Observable::x_unit`].
    pub x: Vec<f64>,
    /// Values, in [`Observable::unit`], one per x.
    pub y: Vec<f64>,
    /// One standard deviation of y: one number for every point, or one per point.
    pub uncertainty: CurveUncertainty,
}

/// The uncertainty of a curve: one number for all points, or one per point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum CurveUncertainty {
    /// The same standard deviation at every point.
    Same(f64),
    /// One standard deviation per point.
    PerPoint(Vec<f64>),
}

impl Curve {
    /// The uncertainty of point `i`.
    pub fn uncertainty_at(&self, i: usize) -> f64 {
        match &self.uncertainty {
            CurveUncertainty::Same(u) => *u,
            CurveUncertainty::PerPoint(u) => u[i],
        }
    }
}

/// An error in a recordings file: the file, the observation, the key and what to do.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct RecordingsError {
    /// The file (or the name the text was given).
    pub file: String,
    /// Index of the observation in `observations`, `None` for a top-level key.
    pub index: Option<usize>,
    /// Its id, where it has one.
    pub id: Option<String>,
    /// The key, relative to the observation (`conditions.speed`), or a top-level key.
    pub key: String,
    /// What is wrong and how to fix it.
    pub message: String,
    /// The line of the error, when the YAML parser knows it (an entry that does not fit the
    /// format; the rules checked after parsing name the key only). 1-based, so `NonZeroUsize`
    /// (which also keeps the error within clippy's size limit for an `Err`).
    pub line: Option<std::num::NonZeroUsize>,
}

impl fmt::Display for RecordingsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{l}: ", self.file)?,
            None => write!(f, "{}: ", self.file)?,
        }
        match (&self.index, &self.id) {
            (Some(i), Some(id)) => write!(f, "observation `{id}` (observations[{i}]): ")?,
            (Some(i), None) => write!(f, "observations[{i}]: ")?,
            _ => {}
        }
        write!(f, "{}: {}", self.key, self.message)
    }
}

/// Why a recordings file cannot be loaded: it cannot be read, or it is not valid recordings.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file cannot be read.
    #[error("{}: cannot read recordings: {error}", .path.display())]
    Read {
        path: std::path::PathBuf,
        error: std::io::Error,
    },
    /// The file does not parse or breaks a rule of the format.
    #[error(transparent)]
    Invalid(#[from] RecordingsError),
}

/// Reads and checks a recordings file.
pub fn load(path: &Path) -> Result<Recordings, LoadError> {
    let text = std::fs::read_to_string(path).map_err(|error| LoadError::Read {
        path: path.to_path_buf(),
        error,
    })?;
    Ok(parse(&text, &path.display().to_string())?)
}

/// Parses and checks recordings from YAML text; `name` (the file) is used in error messages.
pub fn parse(text: &str, name: &str) -> Result<Recordings, RecordingsError> {
    let recordings: Recordings =
        crate::yaml::from_str(text).map_err(|e| yaml_error(e, text, name))?;
    recordings.validate(name)?;
    Ok(recordings)
}

/// Writes recordings as YAML that [`parse`] reads back equal.
pub fn to_yaml(recordings: &Recordings) -> String {
    // Serialising these plain structs cannot fail (no maps with non-string keys, no NaN checks).
    serde_yaml::to_string(recordings).expect("recordings serialise to YAML")
}

/// Turns a YAML error into a [`RecordingsError`]: splits its key path into the observation
/// (`observations[2]`) and the key inside it (`conditions.speed`), looks the observation's id up
/// in the raw YAML, and adds how to fix it.
fn yaml_error(e: crate::yaml::YamlError, text: &str, name: &str) -> RecordingsError {
    let crate::yaml::YamlError {
        key: full_path,
        mut message,
        line,
    } = e;
    let line = line.and_then(std::num::NonZeroUsize::new);
    let observation = full_path
        .strip_prefix("observations[")
        .and_then(|r| r.split_once(']'))
        .and_then(|(i, rest)| Some((i.parse::<usize>().ok()?, rest)));
    let (index, mut key) = match observation {
        Some((i, rest)) => (Some(i), rest.strip_prefix('.').unwrap_or(rest).to_string()),
        // The top level itself.
        None if full_path == "." => (None, String::new()),
        None => (None, full_path.clone()),
    };
    // (`crate::yaml::from_str` has taken the key path off the front of the message.)
    if key.is_empty() {
        // A missing field is reported at its parent: name the field itself.
        key = backticked_after(&message, "missing field ").unwrap_or_else(|| {
            if index.is_some() {
                "(the observation)".to_string()
            } else {
                "(top level)".to_string()
            }
        });
    }
    let hint = if message.contains("unknown field") {
        "; remove the key or correct its spelling (the allowed keys are listed above)"
    } else if message.contains("unknown variant") {
        "; use one of the names listed above"
    } else if message.contains("missing field") {
        "; add it"
    } else if message.contains("did not match any variant") {
        "; give one number for every point or a list with one number per point"
    } else if message.contains("invalid type") || message.contains("invalid length") {
        "; give a value of the expected type"
    } else {
        ""
    };
    message.push_str(hint);
    let id = index.and_then(|i| id_in_raw_yaml(text, i));
    RecordingsError {
        file: name.to_string(),
        index,
        id,
        key,
        message,
        line,
    }
}

/// The text between backticks right after `prefix` in `s`.
fn backticked_after(s: &str, prefix: &str) -> Option<String> {
    let start = s.find(prefix)? + prefix.len();
    let rest = s[start..].strip_prefix('`')?;
    Some(rest[..rest.find('`')?].to_string())
}

/// The id of observation `i`, read from the YAML without the schema (for error messages).
fn id_in_raw_yaml(text: &str, i: usize) -> Option<String> {
    let v: serde_yaml::Value = serde_yaml::from_str(text).ok()?;
    Some(
        v.get("observations")?
            .get(i)?
            .get("id")?
            .as_str()?
            .to_string(),
    )
}

/// Whether `x` is a finite number > 0 (rejects NaN).
fn positive(x: f64) -> bool {
    x > 0.0 && x.is_finite()
}

impl Recordings {
    /// Checks every rule of the format (module doc); `name` is the file for the messages.
    pub fn validate(&self, name: &str) -> Result<(), RecordingsError> {
        let top = |key: &str, message: String| RecordingsError {
            file: name.to_string(),
            index: None,
            id: None,
            key: key.to_string(),
            message,
            line: None,
        };
        if self.version != VERSION {
            return Err(top(
                "version",
                format!(
                    "version {} is not supported; this rakedem reads version {VERSION} \
                     (write `version: {VERSION}`)",
                    self.version
                ),
            ));
        }
        if self.observations.is_empty() {
            return Err(top(
                "observations",
                "the list is empty; give at least one observation".to_string(),
            ));
        }
        for (i, obs) in self.observations.iter().enumerate() {
            obs.validate().map_err(|(key, message)| RecordingsError {
                file: name.to_string(),
                index: Some(i),
                id: (!obs.id.is_empty()).then(|| obs.id.clone()),
                key,
                message,
                line: None,
            })?;
            if let Some(j) = self.observations[..i].iter().position(|o| o.id == obs.id) {
                return Err(RecordingsError {
                    file: name.to_string(),
                    index: Some(i),
                    id: Some(obs.id.clone()),
                    key: "id".to_string(),
                    message: format!(
                        "duplicate id: observations[{j}] has the same id; give each observation \
                         its own id"
                    ),
                    line: None,
                });
            }
        }
        Ok(())
    }

    /// The observation with id `id`.
    pub fn get(&self, id: &str) -> Option<&Observation> {
        self.observations.iter().find(|o| o.id == id)
    }
}

/// A rule broken: the key and the message.
type Broken = (String, String);

fn broken(key: &str, message: impl Into<String>) -> Broken {
    (key.to_string(), message.into())
}

const RAKING_LIST: &str = "area_ratio, area_ratio_spread, volume_fraction, mean_z_over_d, \
                           height_profile";

impl Observation {
    /// Checks one observation; the key and message of the first rule it breaks.
    fn validate(&self) -> Result<(), Broken> {
        let obs = self.observable;
        if self.id.is_empty() {
            return Err(broken("id", "is empty; give the observation a unique name"));
        }
        if let Some(c) = self
            .id
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')))
        {
            return Err(broken(
                "id",
                format!(
                    "`{}` contains {c:?}; use letters, digits, '-', '_' and '.' only (ids name \
                     simulation jobs and report rows)",
                    self.id
                ),
            ));
        }
        if self.unit != obs.unit() {
            return Err(broken(
                "unit",
                format!(
                    "`{}` does not match {obs}, whose unit is `{}`; write `unit: \"{}\"` \
                     (and convert the numbers if they were in another unit)",
                    self.unit,
                    obs.unit(),
                    obs.unit()
                ),
            ));
        }
        if self.source.trim().is_empty() {
            return Err(broken(
                "source",
                "is empty; say where the number comes from (paper section, table, lab)",
            ));
        }
        self.validate_value()?;
        self.validate_conditions()?;
        self.validate_setup()
    }

    fn validate_value(&self) -> Result<(), Broken> {
        let obs = self.observable;
        match (&self.value, &self.curve) {
            (Some(_), Some(_)) => {
                return Err(broken(
                    "value",
                    format!(
                        "value and curve are both given; {obs} is a {}: keep only `{}`",
                        if obs.is_curve() { "curve" } else { "scalar" },
                        if obs.is_curve() { "curve" } else { "value" }
                    ),
                ));
            }
            (None, None) => {
                return Err(if obs.is_curve() {
                    broken(
                        "curve",
                        format!(
                            "neither value nor curve is given; {obs} is a curve: give \
                             `curve: {{x: [...], y: [...], uncertainty: ...}}`"
                        ),
                    )
                } else {
                    broken(
                        "value",
                        format!(
                            "neither value nor curve is given; {obs} is a scalar: give `value` \
                             and `uncertainty`"
                        ),
                    )
                });
            }
            _ => {}
        }
        if obs.is_curve() {
            if self.value.is_some() {
                return Err(broken(
                    "value",
                    format!("{obs} is a curve: give `curve: {{x, y, uncertainty}}`, not `value`"),
                ));
            }
            if self.uncertainty.is_some() {
                return Err(broken(
                    "uncertainty",
                    format!("{obs} is a curve: its uncertainty goes inside `curve`"),
                ));
            }
            let c = self.curve.as_ref().expect("checked above");
            return validate_curve(c);
        }
        if self.curve.is_some() {
            return Err(broken(
                "curve",
                format!("{obs} is a scalar: give `value` and `uncertainty`, not `curve`"),
            ));
        }
        let v = self.value.expect("checked above");
        if !v.is_finite() {
            return Err(broken("value", format!("{v} is not a finite number")));
        }
        // What no measured angle can be (a unit slip, a lost sign). Fractions are not bounded:
        // a recorded fraction carries its measurement noise, which may cross 0 or 1.
        if obs == Observable::AngleOfRepose && !(v > 0.0 && v < 90.0) {
            return Err(broken(
                "value",
                format!("{v} is not an angle of repose in degrees: it must lie in (0, 90)"),
            ));
        }
        match self.uncertainty {
            None => Err(broken(
                "uncertainty",
                "is missing; give one standard deviation of the value (same unit, > 0)",
            )),
            Some(u) if !positive(u) => Err(broken(
                "uncertainty",
                format!(
                    "{u} must be a finite number > 0 (one standard deviation); if the source \
                     states none, give a documented, conservative value and say so in `source`"
                ),
            )),
            Some(_) => Ok(()),
        }
    }

    fn validate_conditions(&self) -> Result<(), Broken> {
        /// The largest diameter a recording may name [m]: a centimetre, two orders above any
        /// powder-bed powder, so a diameter given in µm instead of m is caught.
        const MAX_DIAMETER: f64 = 1e-2;
        let obs = self.observable;
        let c = &self.conditions;
        match (c.range, c.diameter) {
            (Some(_), Some(_)) => {
                return Err(broken(
                    "conditions.range",
                    "range and diameter are both given; keep `range` for a sieve range or \
                     `diameter` for monodisperse particles",
                ));
            }
            (None, None) => {
                return Err(broken(
                    "conditions.range",
                    "the particle size is missing; give `range: [min, max]` [m] or \
                     `diameter: d` [m]",
                ));
            }
            (Some([lo, hi]), None) => {
                if !positive(lo) || !positive(hi) {
                    return Err(broken(
                        "conditions.range",
                        format!("[{lo:e}, {hi:e}] must be positive diameters in metres"),
                    ));
                }
                if hi > MAX_DIAMETER {
                    return Err(broken(
                        "conditions.range",
                        format!(
                            "[{lo:e}, {hi:e}] m is not a powder's sieve range: diameters are in \
                             metres, e.g. [45.0e-6, 75.0e-6] for 45–75 µm"
                        ),
                    ));
                }
                if !(lo < hi) {
                    return Err(broken(
                        "conditions.range",
                        format!("[{lo:e}, {hi:e}]: min must be below max; write `[min, max]` [m]"),
                    ));
                }
            }
            (None, Some(d)) => {
                if !positive(d) {
                    return Err(broken(
                        "conditions.diameter",
                        format!("{d:e} must be a positive diameter in metres"),
                    ));
                }
                if d > MAX_DIAMETER {
                    return Err(broken(
                        "conditions.diameter",
                        format!(
                            "{d:e} m is not a powder particle's diameter: diameters are in \
                             metres, e.g. 80.0e-6 for 80 µm"
                        ),
                    ));
                }
            }
        }
        if let Some(g) = c.surface_energy
            && !(g >= 0.0 && g.is_finite())
        {
            return Err(broken(
                "conditions.surface_energy",
                format!("{g} must be a finite number >= 0 [J/m²]"),
            ));
        }
        for (key, v) in [("speed", c.speed), ("gap", c.gap)] {
            match (v, obs.is_raking()) {
                (Some(_), false) => {
                    return Err(broken(
                        &format!("conditions.{key}"),
                        format!(
                            "given for {obs}, which is not a raking observable; remove it \
                             (speed and gap belong to {RAKING_LIST})"
                        ),
                    ));
                }
                (None, true) => {
                    return Err(broken(
                        &format!("conditions.{key}"),
                        format!(
                            "is missing; {obs} is a raking observable: give the blade {} \
                             (`{key}:` [{}])",
                            key,
                            if key == "speed" { "m/s" } else { "m" }
                        ),
                    ));
                }
                (Some(x), true) if !positive(x) => {
                    return Err(broken(
                        &format!("conditions.{key}"),
                        format!("{x} must be a finite number > 0"),
                    ));
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn validate_setup(&self) -> Result<(), Broken> {
        let obs = self.observable;
        let s = &self.setup;
        let repose_keys = [
            ("method", s.method.is_some()),
            ("funnel_outlet", s.funnel_outlet.is_some()),
            ("funnel_height", s.funnel_height.is_some()),
            ("cylinder_radius_ratio", s.cylinder_radius_ratio.is_some()),
            ("lift_speed", s.lift_speed.is_some()),
            ("dish_radius", s.dish_radius.is_some()),
        ];
        if obs.is_raking() {
            if let Some((key, _)) = repose_keys.iter().find(|(_, given)| *given) {
                return Err(broken(
                    &format!("setup.{key}"),
                    format!(
                        "is a set-up of the angle-of-repose experiment, but {obs} is measured \
                         on a raked bed; remove it (raking set-up keys: box, count)"
                    ),
                ));
            }
        } else if s.box_size.is_some() {
            return Err(broken(
                "setup.box",
                format!(
                    "is a set-up of the raking experiment, but {obs} is measured on a pile; \
                     remove it (repose set-up keys: method, funnel_outlet, funnel_height, \
                     cylinder_radius_ratio, lift_speed, dish_radius, count)"
                ),
            ));
        }
        let method_keys = [
            ("funnel_outlet", s.funnel_outlet, PileMethod::Funnel),
            ("funnel_height", s.funnel_height, PileMethod::Funnel),
            (
                "cylinder_radius_ratio",
                s.cylinder_radius_ratio,
                PileMethod::Cylinder,
            ),
            ("lift_speed", s.lift_speed, PileMethod::Cylinder),
        ];
        for (key, v, method) in method_keys {
            let Some(v) = v else { continue };
            if s.method != Some(method) {
                let m = match method {
                    PileMethod::Funnel => "funnel",
                    PileMethod::Cylinder => "cylinder",
                };
                return Err(broken(
                    &format!("setup.{key}"),
                    format!("belongs to `method: {m}`; add `method: {m}` or remove the key"),
                ));
            }
            if !positive(v) {
                return Err(broken(
                    &format!("setup.{key}"),
                    format!("{v} must be a finite number > 0"),
                ));
            }
        }
        if let Some(r) = s.cylinder_radius_ratio
            && !(r > 0.0 && r < 1.0)
        {
            // As `PourMethod::check` asks of the pile the recording becomes.
            return Err(broken(
                "setup.cylinder_radius_ratio",
                format!("{r}: the cylinder must fit in the dish, standing on it (ratio in (0, 1))"),
            ));
        }
        if let Some(r) = s.dish_radius
            && !positive(r)
        {
            return Err(broken(
                "setup.dish_radius",
                format!("{r} must be a finite number > 0 [m]"),
            ));
        }
        if let Some([l, w]) = s.box_size
            && !(positive(l) && positive(w))
        {
            return Err(broken(
                "setup.box",
                format!("[{l}, {w}] must be a positive [length, width] in metres"),
            ));
        }
        if s.count == Some(0) {
            return Err(broken(
                "setup.count",
                "0: give the number of particles (>= 1) or remove the key",
            ));
        }
        Ok(())
    }
}

fn validate_curve(c: &Curve) -> Result<(), Broken> {
    let n = c.x.len();
    if n < 2 {
        return Err(broken(
            "curve.x",
            format!("has {n} point(s); a curve needs at least 2 (use `value` for one number)"),
        ));
    }
    if c.y.len() != n {
        return Err(broken(
            "curve.y",
            format!("has {} values for {n} x; give one y per x", c.y.len()),
        ));
    }
    if let Some(i) = c.x.iter().position(|x| !x.is_finite()) {
        return Err(broken(
            "curve.x",
            format!("x[{i}] = {} is not a finite number", c.x[i]),
        ));
    }
    if let Some(i) = (1..n).find(|&i| !(c.x[i] > c.x[i - 1])) {
        return Err(broken(
            "curve.x",
            format!(
                "x[{i}] = {} does not exceed x[{}] = {}; x must be strictly increasing",
                c.x[i],
                i - 1,
                c.x[i - 1]
            ),
        ));
    }
    if let Some(i) = c.y.iter().position(|y| !y.is_finite()) {
        return Err(broken(
            "curve.y",
            format!("y[{i}] = {} is not a finite number", c.y[i]),
        ));
    }
    match &c.uncertainty {
        CurveUncertainty::Same(u) if !positive(*u) => Err(broken(
            "curve.uncertainty",
            format!("{u} must be a finite number > 0 (one standard deviation)"),
        )),
        CurveUncertainty::PerPoint(u) if u.len() != n => Err(broken(
            "curve.uncertainty",
            format!(
                "has {} values for {n} points; give one per point or a single number",
                u.len()
            ),
        )),
        CurveUncertainty::PerPoint(u) => match u.iter().position(|u| !positive(*u)) {
            Some(i) => Err(broken(
                "curve.uncertainty",
                format!(
                    "uncertainty[{i}] = {} must be a finite number > 0 (one standard deviation)",
                    u[i]
                ),
            )),
            None => Ok(()),
        },
        CurveUncertainty::Same(_) => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn fixtures(kind: &str) -> Vec<PathBuf> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/recordings")
            .join(kind);
        let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
            .collect();
        v.sort();
        v
    }

    fn example(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples/recordings")
            .join(name)
    }

    /// Each bad fixture states on its first lines `# expect: <text>` (the message must contain
    /// it) and `# names: <id or observations[i]> | <key>`: the observation and the key the
    /// message must name.
    #[test]
    fn bad_fixtures_fail_naming_file_observation_and_key() {
        let bad = fixtures("bad");
        assert!(bad.len() >= 25, "{} bad fixtures", bad.len());
        for path in bad {
            let text = std::fs::read_to_string(&path).unwrap();
            let header = |prefix: &str| {
                text.lines()
                    .find_map(|l| l.strip_prefix(prefix))
                    .unwrap_or_else(|| panic!("{}: no `{prefix}` line", path.display()))
                    .to_string()
            };
            let expect = header("# expect: ");
            let names = header("# names: ");
            let (who, key) = names.split_once(" | ").expect("`# names: who | key`");
            let e = match load(&path) {
                Ok(_) => panic!("{} was accepted", path.display()),
                Err(e) => e.to_string(),
            };
            let file = path.display().to_string();
            assert!(e.starts_with(&file), "{file}: `{e}` does not name the file");
            assert!(
                e.contains(&expect),
                "{file}: `{e}` does not contain `{expect}`"
            );
            let who_named = if who == "-" {
                !e.contains("observations[")
            } else if who.starts_with("observations[") {
                e.contains(&format!("{who}: "))
            } else {
                e.contains(&format!("observation `{who}`"))
            };
            assert!(who_named, "{file}: `{e}` does not name observation `{who}`");
            assert!(
                e.contains(&format!(": {key}: ")),
                "{file}: `{e}` does not name key `{key}`"
            );
        }
    }

    /// An entry that does not fit the format is located by its line as well as its key.
    #[test]
    fn a_parse_error_names_its_line() {
        let text = "version: 1\nobservations:\n  - id: r1\n    observable: angle_of_repose\n    \
                    value: high\n";
        let e = parse(text, "r.yaml").unwrap_err();
        assert_eq!(
            (
                e.index,
                e.id.as_deref(),
                e.key.as_str(),
                e.line.map(|l| l.get())
            ),
            (Some(0), Some("r1"), "value", Some(5))
        );
        let shown = e.to_string();
        assert!(
            shown.starts_with("r.yaml:5: observation `r1` (observations[0]): value: "),
            "{shown}"
        );
        assert!(
            shown.ends_with("; give a value of the expected type"),
            "{shown}"
        );
    }

    #[test]
    fn good_fixtures_and_examples_load() {
        let mut paths = fixtures("good");
        assert!(!paths.is_empty());
        paths.push(example("paper-experiment.yaml"));
        paths.push(example("paper-table1.yaml"));
        for path in paths {
            let r = load(&path).unwrap_or_else(|e| panic!("{e:#}"));
            assert!(!r.observations.is_empty());
        }
    }

    #[test]
    fn examples_hold_the_papers_numbers() {
        let exp = load(&example("paper-experiment.yaml")).unwrap();
        let angles: Vec<(f64, f64)> = exp
            .observations
            .iter()
            .filter(|o| o.observable == Observable::AngleOfRepose)
            .map(|o| (o.value.unwrap(), o.uncertainty.unwrap()))
            .collect();
        assert_eq!(angles, vec![(25.6, 0.7), (26.2, 0.2), (25.7, 0.3)]);
        assert!(
            exp.observations
                .iter()
                .all(|o| o.conditions.surface_energy.is_none())
        );

        let t1 = load(&example("paper-table1.yaml")).unwrap();
        assert_eq!(t1.observations.len(), 11);
        let v = |g: f64, lo: f64| {
            t1.observations
                .iter()
                .find(|o| {
                    o.conditions.surface_energy == Some(g) && o.conditions.range.unwrap()[0] == lo
                })
                .map(|o| o.value.unwrap())
        };
        assert_eq!(v(0.0, 45e-6), Some(20.5));
        assert_eq!(v(1e-4, 75e-6), Some(25.3));
        assert_eq!(v(1e-3, 106e-6), Some(29.5));
        assert_eq!(v(1e-2, 45e-6), None);
        assert_eq!(v(1e-2, 106e-6), Some(36.1));
        assert!(
            t1.observations
                .iter()
                .all(|o| o.setup.method == Some(PileMethod::Funnel))
        );
    }

    #[test]
    fn to_yaml_round_trips() {
        for path in [
            example("paper-experiment.yaml"),
            example("paper-table1.yaml"),
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/fixtures/recordings/good/every_key.yaml"),
        ] {
            let r = load(&path).unwrap();
            let text = to_yaml(&r);
            let back = parse(&text, "round-trip").unwrap_or_else(|e| panic!("{e}\n{text}"));
            assert_eq!(back, r, "{}", path.display());
        }
        // Numbers that have no short decimal form survive exactly.
        let mut r = load(&example("paper-table1.yaml")).unwrap();
        r.observations[0].value = Some(0.1 + 0.2);
        r.observations[0].uncertainty = Some(1.0 / 3.0);
        r.observations[0].conditions.range = Some([45e-6 * (1.0 + f64::EPSILON), 75e-6]);
        r.description = Some("a: \"quoted\" description\nover two lines".into());
        let back = parse(&to_yaml(&r), "round-trip").unwrap();
        assert_eq!(back, r);
    }

    #[test]
    fn validate_catches_what_code_builds() {
        // Recordings built in code (as `replicate conceal` does) go through the same rules.
        let mut r = load(&example("paper-experiment.yaml")).unwrap();
        r.observations[1].conditions.speed = Some(0.04);
        let e = r.validate("built").unwrap_err();
        assert_eq!(e.index, Some(1));
        assert_eq!(e.key, "conditions.speed");
        assert!(e.to_string().starts_with("built: observation `"), "{e}");
    }

    #[test]
    fn observable_kinds() {
        use Observable::*;
        assert!(AngleOfRepose.is_repose() && !AngleOfRepose.is_curve());
        assert!(BalanceMass.is_repose() && BalanceMass.is_curve());
        assert_eq!(BalanceMass.unit(), "kg");
        assert!(HeightProfile.is_raking() && HeightProfile.is_curve());
        for o in Observable::ALL {
            assert_ne!(o.is_raking(), o.is_repose());
            let name: Observable = serde_yaml::from_str(o.name()).unwrap();
            assert_eq!(name, o);
        }
        let c = Conditions {
            range: Some([45e-6, 75e-6]),
            ..Default::default()
        };
        assert!((c.mean_diameter().unwrap() - 60e-6).abs() < 1e-18);
    }
}
