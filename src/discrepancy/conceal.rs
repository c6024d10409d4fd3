//! `replicate conceal`: recordings from a truth model with a concealed mechanism, to prove that
//! discovery finds what is there and nothing else.
//!
//! The truth model is the pipeline's default model at surface energy γ plus mechanism M at
//! strength S (the value of M's parameter; `none` for a null). Its recordings differ from what
//! discovery simulates in every numerical respect, so that a pass is not the inverse crime:
//! other seeds (10,000 + 100·K + replicate), hence other particle realisations, a different
//! time step (0.15 of the Rayleigh time against the pipeline's fraction), and Gaussian
//! measurement noise of stated size added to each value (seeded by K). `DIR/recordings.yaml`
//! holds the values and their uncertainties and says nothing about M; `DIR/truth.yaml` holds the
//! truth apart.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

use super::catalog::{CatalogError, Mechanism};
use super::model::{self, Context, Group, ModelError, ModelPoint, Numerics, Run};
use super::recordings::{
    Conditions, Curve, CurveUncertainty, Observable, Observation, Recordings, RecordingsError,
    Setup, VERSION,
};

/// Why a design cannot be loaded or a concealed data set not made. A variant that wraps
/// another error says its text in its own message and does not also give it as its `source`;
/// a transparent variant is the inner error unchanged.
#[derive(Debug, thiserror::Error)]
pub enum ConcealError {
    /// The design file cannot be read, or does not fit the design format.
    #[error(transparent)]
    Design(#[from] crate::yaml::FileError),
    /// A mechanism that is neither in the catalog nor one of the effects outside it.
    #[error(
        "{0}, `none`, `{OUTSIDE_RESTITUTION}` or `{OUTSIDE_OVERSIZE}` (effects outside \
         the catalog)"
    )]
    UnknownMechanism(CatalogError),
    /// A `restitution` strength outside (0, 1].
    #[error("--strength for `{OUTSIDE_RESTITUTION}` is the coefficient of restitution, in (0, 1]")]
    Restitution,
    /// An `oversize` strength outside (0, 1).
    #[error(
        "--strength for `{OUTSIDE_OVERSIZE}` is the number fraction above the sieve, in (0, 1)"
    )]
    Oversize,
    /// A mechanism with `count` parameters (conceal sets exactly one).
    #[error("`{name}` has {count} parameters; conceal sets one")]
    Parameters { name: &'static str, count: usize },
    /// A design entry with `x` for a scalar observable, or without it for a curve.
    #[error("design entry `{id}`: {} {}", .observable.name(), x_fix(*.observable))]
    DesignEntry { id: String, observable: Observable },
    /// The truth run of a group (its `conditions`) failed.
    #[error(
        "the truth run of {} failed (see the warning above); a concealed data set needs \
         every run",
        super::residuals::conditions_in_words(.conditions)
    )]
    TruthFailed { conditions: Conditions },
    /// A truth run LAMMPS was to make failed (`--engine lammps`).
    #[error(transparent)]
    LammpsTruth(#[from] super::lammps_truth::LammpsTruthError),
    /// The truth model gave no value for any observation of the design.
    #[error("the truth model gave no observable at all")]
    NoObservable,
    /// The output directory cannot be created.
    #[error("creating {}: {error}", .path.display())]
    Create {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The recordings made do not validate.
    #[error(transparent)]
    Invalid(#[from] RecordingsError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Yaml(#[from] serde_yaml::Error),
}

type Result<T, E = ConcealError> = std::result::Result<T, E>;

/// What a design entry of `observable` must do about `x`.
fn x_fix(observable: Observable) -> &'static str {
    if observable.is_curve() {
        "is a curve: give `x`, where along it to record"
    } else {
        "is a scalar: remove `x`"
    }
}

/// An effect outside the catalog that conceal can plant: every contact's coefficient of
/// restitution set to the strength (the default model has 0.5).
pub const OUTSIDE_RESTITUTION: &str = "restitution";

/// An effect outside the catalog that conceal can plant: an oversize tail holding number
/// fraction `strength` above each sieve range's upper bound (`catalog::with_oversize`). The
/// catalog's `fines` can only add small particles.
pub const OUTSIDE_OVERSIZE: &str = "oversize";

/// The time-step fraction of truth runs (discovery uses the pipeline's).
pub const TRUTH_RAYLEIGH_FRACTION: f64 = 0.15;

/// One designed observation: what to record under which conditions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DesignEntry {
    pub id: String,
    pub observable: Observable,
    pub conditions: Conditions,
    #[serde(default)]
    pub setup: Setup,
    /// For a curve (`height_profile`): where along it to record [m].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x: Option<Vec<f64>>,
}

/// A design: the observations a concealed data set records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Design {
    pub observations: Vec<DesignEntry>,
}

/// The default design, mirroring the paper's observables: angles of repose of the three sieve
/// ranges; area ratio, its spread and mean z/d of the three ranges raked at 40 mm/s and 150 µm;
/// the area ratio of 45-75 µm at the other three speed × gap conditions of Fig. 10.
pub fn default_design() -> Design {
    let ranges = [
        ("45-75", [45e-6, 75e-6]),
        ("75-106", [75e-6, 106e-6]),
        ("106-150", [106e-6, 150e-6]),
    ];
    let mut obs = Vec::new();
    let cond = |r: [f64; 2], v: Option<f64>, g: Option<f64>| Conditions {
        range: Some(r),
        diameter: None,
        surface_energy: None,
        speed: v,
        gap: g,
    };
    for (name, r) in ranges {
        obs.push(DesignEntry {
            id: format!("repose-{name}"),
            observable: Observable::AngleOfRepose,
            conditions: cond(r, None, None),
            setup: Setup::default(),
            x: None,
        });
    }
    for (name, r) in ranges {
        for (o, tag) in [
            (Observable::AreaRatio, "area"),
            (Observable::AreaRatioSpread, "spread"),
            (Observable::MeanZOverD, "zd"),
        ] {
            obs.push(DesignEntry {
                id: format!("rake-{name}-{tag}"),
                observable: o,
                conditions: cond(r, Some(0.04), Some(150e-6)),
                setup: Setup::default(),
                x: None,
            });
        }
    }
    for (v, g) in [(0.15, 150e-6), (0.04, 80e-6), (0.15, 80e-6)] {
        obs.push(DesignEntry {
            id: format!("grid-v{}-g{}-area", v * 1e3, g * 1e6),
            observable: Observable::AreaRatio,
            conditions: cond(ranges[0].1, Some(v), Some(g)),
            setup: Setup::default(),
            x: None,
        });
    }
    Design { observations: obs }
}

/// Loads a design file (YAML `observations: [{id, observable, conditions, setup, x}]`; `x`, the
/// positions to record, for a curve only).
pub fn load_design(path: &Path) -> Result<Design> {
    Ok(crate::yaml::load(path)?)
}

/// What `truth.yaml` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Catalog name, `none`, or a name outside the catalog.
    pub mechanism: String,
    pub strength: f64,
    /// Parameter name → value of the truth model.
    pub parameters: std::collections::BTreeMap<String, f64>,
    pub gamma: f64,
    pub seed: u64,
    pub rayleigh_fraction: f64,
    pub seeds_used: Vec<u64>,
    /// Noise standard deviation per observable.
    pub noise: std::collections::BTreeMap<String, f64>,
    pub profile: String,
    /// The engine that made the truth runs: `rakedem` or `lammps`.
    pub engine: String,
}

/// Options of `replicate conceal`.
pub struct ConcealOptions<'a> {
    /// Catalog name or `none`.
    pub mechanism: &'a str,
    pub strength: f64,
    pub seed: u64,
    pub gamma: f64,
    pub design: Design,
    pub results: &'a Path,
    pub workers: usize,
    /// The `lmp` binary when LAMMPS makes the truth runs (`--engine lammps`), else rakedem.
    pub lammps: Option<&'a Path>,
}

/// Simulates the truth model, adds noise and writes `recordings.yaml` and `truth.yaml`.
pub fn conceal(ctx: &Context, o: &ConcealOptions, out: &Path) -> Result<Truth> {
    // `restitution` and `oversize` are effects outside the catalog (the right verdict is "not
    // explained" or, if the data cannot tell, "nothing missing"; never a catalog name).
    let restitution = o.mechanism == OUTSIDE_RESTITUTION;
    let oversize = o.mechanism == OUTSIDE_OVERSIZE;
    let mechanism = match o.mechanism {
        "none" | OUTSIDE_RESTITUTION | OUTSIDE_OVERSIZE => None,
        name => Some(Mechanism::from_name(name).map_err(ConcealError::UnknownMechanism)?),
    };
    if restitution && !(o.strength > 0.0 && o.strength <= 1.0) {
        return Err(ConcealError::Restitution);
    }
    if oversize && !(o.strength > 0.0 && o.strength < 1.0) {
        return Err(ConcealError::Oversize);
    }
    let model_point = ModelPoint {
        gamma: o.gamma,
        mechanism: mechanism.map(|m| (m, vec![o.strength])),
    };
    if let Some(m) = mechanism {
        let e = m.entry();
        if e.parameters.len() != 1 {
            return Err(ConcealError::Parameters {
                name: e.name,
                count: e.parameters.len(),
            });
        }
    }
    // Observations as a recordings file (values filled in below), grouped into runs.
    let mut rec = Recordings {
        version: VERSION,
        description: None,
        observations: o
            .design
            .observations
            .iter()
            .map(|d| {
                let curve = d.observable.is_curve();
                if curve != d.x.is_some() {
                    return Err(ConcealError::DesignEntry {
                        id: d.id.clone(),
                        observable: d.observable,
                    });
                }
                Ok(Observation {
                    id: d.id.clone(),
                    observable: d.observable,
                    conditions: d.conditions.clone(),
                    setup: d.setup.clone(),
                    value: (!curve).then_some(0.0),
                    uncertainty: (!curve).then_some(d.observable.measurement_noise()),
                    curve: d.x.as_ref().map(|x| Curve {
                        x: x.clone(),
                        y: vec![0.0; x.len()],
                        uncertainty: CurveUncertainty::Same(d.observable.measurement_noise()),
                    }),
                    unit: d.observable.unit().to_string(),
                    source: String::new(),
                })
            })
            .collect::<Result<_>>()?,
    };
    let groups: Vec<Group> = model::groups(&rec)?;
    let seed = 10_000 + 100 * o.seed;
    let runs: Vec<Run> = (0..groups.len())
        .map(|g| Run {
            group: g,
            model: model_point.clone(),
            seed,
        })
        .collect();
    let numerics = Numerics {
        rayleigh_fraction: TRUTH_RAYLEIGH_FRACTION,
    };
    // The truth's own pipeline: the restitution changed, or an oversize tail on every sieve
    // range, or the pipeline as it is.
    let mut pipe = ctx.pipe.clone();
    if restitution {
        pipe.file.materials.powder.restitution = o.strength;
        pipe.file.materials.steel.restitution = o.strength;
    }
    let mut truth_ctx = Context::new(&pipe, &ctx.profile_name)?;
    if oversize {
        truth_ctx.oversize = Some(o.strength);
    }
    let results = match o.lammps {
        None => model::simulate(
            &truth_ctx, "conceal", &groups, &runs, &numerics, o.results, o.workers,
        )?,
        Some(lmp) => super::lammps_truth::simulate(
            &truth_ctx, &groups, &runs, &numerics, o.results, lmp, o.workers,
        )?
        .into_iter()
        .map(Some)
        .collect(),
    };
    let engine_note = match o.lammps {
        None => String::new(),
        Some(_) => format!("; {}", super::lammps_truth::SOURCE_NOTE),
    };
    if let Some(gi) = results.iter().position(|r| r.is_none()) {
        return Err(ConcealError::TruthFailed {
            conditions: groups[gi].conditions.clone(),
        });
    }
    let mut gauss = super::noise::normal_stream(o.seed);
    let mut kept = Vec::new();
    for (gi, g) in groups.iter().enumerate() {
        // What the run measures, as discovery reads it (scalars at point 0, curve points).
        let values = model::run_values(&rec, g, &results[gi])?;
        for id in &g.observations {
            let obs = rec.observations.iter_mut().find(|x| &x.id == id).unwrap();
            let sigma = obs.observable.measurement_noise();
            if let Some(c) = obs.curve.as_mut() {
                for (j, y) in c.y.iter_mut().enumerate() {
                    *y = values[&(obs.observable, j)] + sigma * gauss();
                }
                obs.source = format!(
                    "`replicate conceal` data set, seed {}: one run per condition, Gaussian noise \
                     of {sigma} {} added at each point{engine_note}",
                    o.seed, obs.unit
                );
                kept.push(obs.id.clone());
                continue;
            }
            let Some(&v) = values.get(&(obs.observable, 0)) else {
                eprintln!(
                    "warning: the truth model gives no {} for `{id}` (e.g. no pile); not recorded",
                    obs.observable.name()
                );
                continue;
            };
            obs.value = Some(v + sigma * gauss());
            obs.source = format!(
                "`replicate conceal` data set, seed {}: one run per condition, Gaussian noise of \
                 {sigma} {} added{engine_note}",
                o.seed, obs.unit
            );
            kept.push(obs.id.clone());
        }
    }
    rec.observations.retain(|x| kept.contains(&x.id));
    if rec.observations.is_empty() {
        return Err(ConcealError::NoObservable);
    }
    rec.description = Some(format!(
        "Recordings generated by `replicate conceal` (profile {}); the model that made them is in \
         truth.yaml beside this file.",
        ctx.profile_name
    ));
    std::fs::create_dir_all(out).map_err(|error| ConcealError::Create {
        path: out.to_path_buf(),
        error,
    })?;
    rec.validate(&out.join("recordings.yaml").display().to_string())?;
    std::fs::write(
        out.join("recordings.yaml"),
        super::recordings::to_yaml(&rec),
    )?;
    let truth = Truth {
        mechanism: o.mechanism.to_string(),
        strength: o.strength,
        parameters: if restitution {
            [("restitution".to_string(), o.strength)].into()
        } else if oversize {
            [("oversize_fraction".to_string(), o.strength)].into()
        } else {
            mechanism
                .map(|m| {
                    m.entry()
                        .parameters
                        .iter()
                        .map(|p| (p.name.to_string(), o.strength))
                        .collect()
                })
                .unwrap_or_default()
        },
        gamma: o.gamma,
        seed: o.seed,
        rayleigh_fraction: TRUTH_RAYLEIGH_FRACTION,
        seeds_used: vec![seed],
        noise: Observable::ALL
            .iter()
            .filter(|x| x.measurement_noise().is_finite())
            .map(|x| (x.name().to_string(), x.measurement_noise()))
            .collect(),
        profile: ctx.profile_name.clone(),
        engine: if o.lammps.is_some() {
            "lammps"
        } else {
            "rakedem"
        }
        .into(),
    };
    std::fs::write(out.join("truth.yaml"), serde_yaml::to_string(&truth)?)?;
    Ok(truth)
}
