//! Recorded conditions as simulations: which runs a recordings file needs, their job
//! specifications under a model (the pipeline's materials and profile, a surface energy, an
//! optional catalog mechanism), running them through the pipeline's store, and reading the
//! observables off their results.
//!
//! Observations that one simulation measures together form a *group*: a raking run at given
//! size, speed and gap gives area ratio, its spread over cells, volume fraction and mean z/d; a
//! pile gives the angle of repose. Each group is simulated once per seed.
//!
//! Set-up keys are applied as the pipeline's scenarios understand them: the pile method and its
//! dimensionless sizes (a funnel's height over the dish diameter, a cylinder's radius over the
//! dish radius, the lift speed), and the particle count: a raking count scaled by the profile
//! like every count (unless the box is recorded too), a pile's count simulated as recorded
//! (its angle is that of a pile of that size). Absolute lab sizes (a 60 mm dish) are kept only as those ratios: a simulation of the whole
//! lab pile is what the profiles exist to avoid.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

use super::catalog::{CatalogError, Mechanism};
use super::recordings::{Conditions, Observable, Observation, PileMethod, Recordings, Setup};
use crate::dem::DiameterDistribution;
use crate::output::SnapshotError;
use crate::pipeline::config::{Pipeline, Profile, StageDef, UnknownProfile};
use crate::pipeline::job::{Job, JobResult, JobSpec, method_name};
use crate::pipeline::plan::{area_scale, drop_spec, mean_volume_uniform, rake_spec};
use crate::pipeline::store::{Store, StoreIoError};
use crate::pipeline::summary::PileSizeConvergence;
use crate::pipeline::{self, ExecuteError, Keyed, keyed_as};
use crate::scenario::{PourMethod, SpecError};

/// Why recorded conditions cannot be simulated, or a run's observables not read. The
/// transparent variants are the inner error unchanged.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// Observation `id` records the dish's mass over time, which no simulation records.
    #[error(
        "observation `{id}`: balance_mass is a curve the simulated drop does not record \
         (the funnel job keeps the final pile, not the dish's mass over time); record \
         the angle_of_repose instead"
    )]
    BalanceMass { id: String },
    /// `pipeline.yaml` has no 45–75 µm size range to scale counts from.
    #[error("pipeline.yaml has no size range `45-75` to scale counts from")]
    NoReferenceRange,
    /// `pipeline.yaml` has no 45–75 µm count for the experiment.
    #[error("no 45-75 µm count in pipeline.yaml to scale from")]
    NoReferenceCount,
    /// A stored result that cannot be read back.
    #[error("reading stored results: {0}")]
    StoredResult(ExecuteError),
    /// A measurement of a raking run asked of another run (`what`: the measurement).
    #[error("a {what} needs a raking run")]
    NeedsRaking { what: &'static str },
    /// A height-profile position `x` [m] off the platform [0, `length`] [m].
    #[error("height_profile: x = {x} m lies off the platform [0, {length}] m of the simulated bed")]
    OffPlatform { x: f64, length: f64 },
    /// Two height-profile observations (`first`, `second`) of the same condition.
    #[error(
        "observations `{first}` and `{second}`: two height profiles of the same condition; keep one"
    )]
    TwoCurves { first: String, second: String },
    #[error(transparent)]
    Profile(#[from] UnknownProfile),
    #[error(transparent)]
    Catalog(#[from] CatalogError),
    #[error(transparent)]
    Spec(#[from] SpecError),
    #[error(transparent)]
    Store(#[from] StoreIoError),
    #[error(transparent)]
    Snapshot(#[from] SnapshotError),
    #[error(transparent)]
    Cost(#[from] crate::pipeline::cost::CostError),
}

type Result<T, E = ModelError> = std::result::Result<T, E>;

/// The experiment a group of observations comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Group {
    /// `rake` or `repose`.
    pub experiment: String,
    pub conditions: Conditions,
    pub setup: Setup,
    /// Ids of the observations it measures.
    pub observations: Vec<String>,
}

impl Group {
    /// Whether the surface energy is a setting of this group (then γ is not fitted for it).
    pub fn gamma_is_set(&self) -> bool {
        self.conditions.surface_energy.is_some()
    }
}

/// Groups a file's observations by experiment, conditions and set-up (file order kept).
pub fn groups(rec: &Recordings) -> Result<Vec<Group>> {
    let mut out: Vec<Group> = Vec::new();
    for o in &rec.observations {
        if o.observable == Observable::BalanceMass {
            return Err(ModelError::BalanceMass { id: o.id.clone() });
        }
        let experiment = if o.observable.is_repose() {
            "repose"
        } else {
            "rake"
        };
        match out.iter_mut().find(|g| {
            g.experiment == experiment && g.conditions == o.conditions && g.setup == o.setup
        }) {
            Some(g) => g.observations.push(o.id.clone()),
            None => out.push(Group {
                experiment: experiment.into(),
                conditions: o.conditions.clone(),
                setup: o.setup.clone(),
                observations: vec![o.id.clone()],
            }),
        }
    }
    Ok(out)
}

/// A model: the pipeline's default model at a surface energy, plus an optional mechanism.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelPoint {
    /// Surface energy for groups where it is not a setting [J/m²].
    pub gamma: f64,
    /// A catalog mechanism and its parameter values.
    pub mechanism: Option<(Mechanism, Vec<f64>)>,
}

/// Numerics: which seeds and time-step fraction the simulations use.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Numerics {
    pub rayleigh_fraction: f64,
}

/// How a pile's least count follows the pile-size study (`Context::least_pile`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PileRule {
    /// The series' converged count.
    Converged,
    /// The series has not converged: its largest count at which every seed formed a pile.
    NotConverged,
    /// The study has no series for this size range: the largest count it asks of a range of
    /// the same pour method.
    OtherRange,
}

impl PileRule {
    pub fn describe(self) -> &'static str {
        match self {
            PileRule::Converged => "converged count",
            PileRule::NotConverged => {
                "not converged: the largest count at which every seed formed a pile"
            }
            PileRule::OtherRange => "the largest count the study asks of its ranges",
        }
    }
}

/// The least count of a pile under the pile-size study, the rule that gave it, and the
/// study's note on its series (why it has not converged, with the last change in angle).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StudyCount {
    pub count: usize,
    pub rule: PileRule,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// Builds job specifications for recorded conditions on one profile.
pub struct Context<'a> {
    pub pipe: &'a Pipeline,
    pub profile_name: String,
    pub profile: Profile,
    /// An oversize tail of this number fraction on every sieve range (`catalog::with_oversize`):
    /// an effect outside the catalog that only `replicate conceal` plants. `None` otherwise.
    pub oversize: Option<f64>,
    /// The smallest pile the pile-size study allows per (size range, pour method kind): its
    /// converged count, or where the series has not converged its largest count at which
    /// every seed formed a pile (`pipeline::pile_size_study`). A pile of that range and method
    /// is simulated with at least this many particles; empty: the profile's counts.
    /// A series in which no count formed a pile with every seed is kept as `None`.
    pub min_pile: BTreeMap<(String, String), Option<StudyCount>>,
    /// The model's stand-in for every recorded pile: simulated by this method instead of the
    /// recorded one (`None`: as recorded). Reports state it.
    pub pile_method: Option<PourMethod>,
    /// The profile whose pile-size study `min_pile` comes from (`None`: no study followed).
    pub pile_study: Option<String>,
}

impl<'a> Context<'a> {
    pub fn new(pipe: &'a Pipeline, profile_name: &str) -> Result<Self> {
        let profile = pipe.profile(profile_name)?.clone();
        Ok(Context {
            pipe,
            profile_name: profile_name.into(),
            profile,
            oversize: None,
            min_pile: BTreeMap::new(),
            pile_method: None,
            pile_study: None,
        })
    }

    /// Follow the pile-size study stored in `results` ([`crate::pipeline::pile_size_study`]),
    /// where there is one; otherwise leave the profile's pile sizes.
    pub fn with_stored_pile_study(self, results: &std::path::Path) -> Self {
        match crate::pipeline::pile_size_study(self.pipe, results) {
            Some((p, study)) => self.with_pile_study(&p, &study),
            None => self,
        }
    }

    /// Simulate every recorded pile by `method` instead of the recorded one (`None`: as
    /// recorded), the pipeline's own definition of that method.
    pub fn with_pile_method(mut self, method: Option<PileMethod>) -> Self {
        self.pile_method = method.map(|m| self.pour_method(m));
        self
    }

    /// Follow the pile-size rule: every pile at least the converged count of its size range
    /// and pour method; where that series has not converged, its largest count at which every
    /// seed formed a pile (the nearest to convergence the study has run; the report says the
    /// angle is a finite-size one). A series without any pile-forming count leaves the
    /// profile's count. `profile`: the profile the study ran in.
    pub fn with_pile_study(mut self, profile: &str, study: &PileSizeConvergence) -> Self {
        self.pile_study = Some(profile.to_string());
        self.min_pile = study
            .series
            .iter()
            .map(|x| {
                let v = &x.verdict;
                let c = match (v.converged_count, v.largest_all_piled) {
                    (Some(n), _) => StudyCount {
                        count: n,
                        rule: PileRule::Converged,
                        note: None,
                    },
                    (None, Some(n)) => StudyCount {
                        count: n,
                        rule: PileRule::NotConverged,
                        note: v.note.clone(),
                    },
                    (None, None) => return ((x.range.clone(), x.method.clone()), None),
                };
                ((x.range.clone(), x.method.clone()), Some(c))
            })
            .collect();
        self
    }

    /// The least count the pile-size study asks of a pile of size range `range` (the
    /// pipeline's name) poured by method kind `kind`: its series' count; for a range the study
    /// did not run (or a single diameter), the largest count it asks of any range of that
    /// method, since the study cannot say that a range between its own converges sooner.
    /// `None`: no study followed, none of this method, or a series of this range and method
    /// in which no count formed a pile with every seed.
    pub fn least_pile(&self, range: Option<&str>, kind: &str) -> Option<StudyCount> {
        if let Some(c) = range.and_then(|r| self.min_pile.get(&(r.to_string(), kind.to_string()))) {
            return c.clone();
        }
        self.min_pile
            .iter()
            .filter_map(|((r, m), c)| Some((r, m, c.as_ref()?)))
            .filter(|(_, m, _)| *m == kind)
            .max_by_key(|(_, _, c)| c.count)
            .map(|(r, _, c)| StudyCount {
                count: c.count,
                rule: PileRule::OtherRange,
                note: Some(format!(
                    "not in the pile-size study: the largest count it asks of a pile poured by \
                     {kind} ({r}, {})",
                    c.rule.describe()
                )),
            })
    }

    /// The pipeline's own pour method of kind `m` (calibrate_gamma's method, else one of the
    /// pile-size study's), else the recordings' defaults (a cylinder of half the dish radius
    /// lifted at 10 mm/s; the paper's funnel 50 mm over a 60 mm dish): the model's stand-in
    /// when every pile is simulated by `m` (`pile_method`).
    pub fn pour_method(&self, m: PileMethod) -> PourMethod {
        let kind = m.name();
        let mut defined = self.pipe.file.stages.values().flat_map(|d| match d {
            StageDef::CalibrateGamma { method, .. } => vec![*method],
            StageDef::PileSizeConvergence { methods, .. } => methods.clone(),
            _ => Vec::new(),
        });
        defined
            .find(|pm| method_name(pm) == kind)
            .unwrap_or(match m {
                PileMethod::Funnel => PourMethod::Funnel {
                    drop_ratio: 50.0 / 60.0,
                    outlet_diameters: crate::scenario::drop::DEFAULT_OUTLET_DIAMETERS,
                },
                PileMethod::Cylinder => PourMethod::Cylinder {
                    radius_ratio: 0.5,
                    lift_speed: 0.01,
                },
            })
    }

    /// The size range's name in the pipeline (`45-75`), where the conditions give one of its
    /// ranges.
    pub fn range_name(&self, c: &Conditions) -> Option<String> {
        self.size_range_name(c)
    }

    fn size_range_name(&self, c: &Conditions) -> Option<String> {
        let r = c.range?;
        self.pipe
            .file
            .size_ranges
            .iter()
            .find(|(_, s)| (s.min - r[0]).abs() < 1e-12 && (s.max - r[1]).abs() < 1e-12)
            .map(|(k, _)| k.clone())
    }

    fn diameter(&self, c: &Conditions) -> DiameterDistribution {
        match (c.range, c.diameter) {
            (Some([a, b]), _) => DiameterDistribution::UniformNumber { min: a, max: b },
            (None, Some(d)) => DiameterDistribution::Fixed { value: d },
            _ => unreachable!("validated: exactly one of range and diameter"),
        }
    }

    /// The paper-scale count for a group (the recorded count, else the pipeline's), before the
    /// profile's scaling.
    fn paper_count(&self, g: &Group) -> Result<usize> {
        if let Some(n) = g.setup.count {
            return Ok(n as usize);
        }
        let name = self.size_range_name(&g.conditions);
        for def in self.pipe.file.stages.values() {
            match (def, g.experiment.as_str(), &name) {
                (StageDef::CalibrateGamma { counts, .. }, "repose", Some(n))
                | (StageDef::RakeSizeRanges { counts, .. }, "rake", Some(n)) => {
                    if let Some(c) = counts.get(n) {
                        return Ok(*c);
                    }
                }
                _ => {}
            }
        }
        // A diameter or a range the pipeline does not list: the powder volume of the
        // pipeline's 45-75 µm bed or pile, as the monodisperse sweep does.
        let d = self.diameter(&g.conditions);
        let (a, b) = (d.min_diameter(), d.max_diameter());
        let reference = self
            .pipe
            .file
            .size_ranges
            .get("45-75")
            .ok_or(ModelError::NoReferenceRange)?;
        let n_ref = self
            .pipe
            .file
            .stages
            .values()
            .find_map(|def| match (def, g.experiment.as_str()) {
                (StageDef::CalibrateGamma { counts, .. }, "repose")
                | (StageDef::RakeSizeRanges { counts, .. }, "rake") => counts.get("45-75").copied(),
                _ => None,
            })
            .ok_or(ModelError::NoReferenceCount)?;
        let volume = n_ref as f64 * mean_volume_uniform(reference.min, reference.max);
        Ok(((volume / mean_volume_uniform(a, b)).round() as usize).max(1))
    }

    /// The job specification of a group under a model, for one seed.
    pub fn spec(
        &self,
        g: &Group,
        model: &ModelPoint,
        numerics: &Numerics,
        seed: u64,
    ) -> Result<JobSpec> {
        let f = &self.pipe.file;
        let gamma = g.conditions.surface_energy.unwrap_or(model.gamma);
        let n = self.paper_count(g)?;
        let mut diameter = self.diameter(&g.conditions);
        if let Some(f) = self.oversize {
            diameter = super::catalog::with_oversize(&diameter, f)?;
        }
        let mut spec = if g.experiment == "repose" {
            let default_method = f
                .stages
                .values()
                .find_map(|d| match d {
                    StageDef::CalibrateGamma { method, .. } => Some(*method),
                    _ => None,
                })
                .unwrap_or(PourMethod::Cylinder {
                    radius_ratio: 0.5,
                    lift_speed: 0.01,
                });
            let s = &g.setup;
            let recorded = match s.method {
                None => default_method,
                // The height scales with the dish; the outlet is kept at its recorded width
                // in particle diameters (arching depends on that ratio, not on the dish).
                Some(PileMethod::Funnel) => PourMethod::Funnel {
                    drop_ratio: match (s.funnel_height, s.dish_radius) {
                        (Some(h), Some(r)) => h / (2.0 * r),
                        _ => 50.0 / 60.0,
                    },
                    outlet_diameters: s
                        .funnel_outlet
                        .map_or(crate::scenario::drop::DEFAULT_OUTLET_DIAMETERS, |w| {
                            w / diameter.max_diameter()
                        }),
                },
                Some(PileMethod::Cylinder) => PourMethod::Cylinder {
                    radius_ratio: s.cylinder_radius_ratio.unwrap_or(0.5),
                    lift_speed: s.lift_speed.unwrap_or(0.01),
                },
            };
            let method = self.pile_method.unwrap_or(recorded);
            // A recorded count (a simulation's pile: the paper's Table 1) is simulated as
            // recorded, at every profile: an angle of repose depends on the pile's size (the
            // pile-size study), so the recorded angle is that of a pile of this count, and a
            // pile scaled by the profile or raised by the study would be another experiment.
            // Otherwise the pipeline's count, scaled by the profile and raised to the least
            // the pile-size study asks (`least_pile`).
            let count = match g.setup.count {
                Some(recorded) => recorded as usize,
                None => {
                    let scaled =
                        ((n as f64 * self.profile.drop.count_scale).round() as usize).max(1);
                    let least = self
                        .least_pile(
                            self.size_range_name(&g.conditions).as_deref(),
                            method_name(&method),
                        )
                        .map_or(0, |c| c.count);
                    scaled.max(least)
                }
            };
            let mut d = drop_spec(f, &self.profile, diameter, count, method, gamma, seed);
            d.rayleigh_fraction = numerics.rayleigh_fraction;
            JobSpec::Drop(Box::new(d))
        } else {
            let (speed, gap) = match (g.conditions.speed, g.conditions.gap) {
                (Some(v), Some(d)) => (v, d),
                _ => unreachable!("validated: raking observables carry speed and gap"),
            };
            // A recorded box is simulated as it was; otherwise the profile's, counts scaled.
            let scale = if g.setup.box_size.is_some() {
                1.0
            } else {
                area_scale(&self.profile)
            };
            let count = ((n as f64 * scale).round() as usize).max(1);
            let mut r = rake_spec(f, &self.profile, diameter, count, speed, gap, gamma, seed);
            if let Some([l, w]) = g.setup.box_size {
                (r.length, r.width) = (l, w);
            }
            r.rayleigh_fraction = numerics.rayleigh_fraction;
            JobSpec::Rake(Box::new(r))
        };
        if let Some((m, values)) = &model.mechanism {
            match &mut spec {
                JobSpec::Drop(d) => m.apply_drop(values, d),
                JobSpec::Rake(r) => m.apply_rake(values, r),
            }?;
        }
        Ok(spec)
    }
}

/// One simulation to run: a group under a model with a seed.
#[derive(Debug, Clone)]
pub struct Run {
    pub group: usize,
    pub model: ModelPoint,
    pub seed: u64,
}

/// Keys and runs simulations through the store (`results/<profile>/<stage>/<key>/`), reusing
/// stored ones; returns each run's result, in order, `None` for a run that failed (reported on
/// stderr with its error; a failed run is not stored, so it is tried again next time). Jobs run
/// `workers` at a time.
pub fn simulate(
    ctx: &Context,
    stage: &str,
    groups: &[Group],
    runs: &[Run],
    numerics: &Numerics,
    results: &Path,
    workers: usize,
) -> Result<Vec<Option<RunOutput>>> {
    let keyed = keyed_runs(ctx, stage, groups, runs, numerics)?;
    run_keyed(&ctx.profile_name, &keyed, results, workers)
}

/// What `simulate` would run and cost, without running it: the distinct jobs of `runs`, the
/// stored ones marked cached, costed as a pipeline dry run is (`pipeline::cost::estimate`).
pub fn estimate(
    ctx: &Context,
    stage: &str,
    groups: &[Group],
    runs: &[Run],
    numerics: &Numerics,
    results: &Path,
    workers: usize,
) -> Result<crate::pipeline::cost::Estimate> {
    let store = Store::open_read(results);
    let mut planned: Vec<crate::pipeline::cost::Planned> = Vec::new();
    for k in keyed_runs(ctx, stage, groups, runs, numerics)? {
        if planned.iter().any(|p| p.keyed.key == k.key) {
            continue;
        }
        planned.push(crate::pipeline::cost::Planned {
            cached: matches!(store.verify(&ctx.profile_name, stage, &k.key), Ok(true)),
            keyed: k,
            twin_of: None,
            waits_for: Vec::new(),
            wave: 0,
        });
    }
    Ok(crate::pipeline::cost::estimate(
        results,
        &ctx.profile_name,
        &[stage.to_string()],
        workers,
        &planned,
    )?)
}

/// The runs as pipeline jobs, keyed with the command (`conceal`, `discover`) as the stage kind.
fn keyed_runs(
    ctx: &Context,
    stage: &str,
    groups: &[Group],
    runs: &[Run],
    numerics: &Numerics,
) -> Result<Vec<Keyed>> {
    let mut keyed = Vec::with_capacity(runs.len());
    for r in runs {
        let g = &groups[r.group];
        let spec = ctx.spec(g, &r.model, numerics, r.seed)?;
        let mut params = BTreeMap::new();
        params.insert("experiment".to_string(), g.experiment.clone().into());
        params.insert(
            "conditions".to_string(),
            super::residuals::conditions_in_words(&g.conditions).into(),
        );
        if !g.gamma_is_set() {
            params.insert("gamma".to_string(), r.model.gamma.into());
        }
        if let Some((m, v)) = &r.model.mechanism {
            params.insert(m.name().to_string(), serde_json::json!(v));
        }
        if let Some(f) = ctx.oversize {
            params.insert("oversize".to_string(), f.into());
        }
        let job = Job {
            stage: stage.to_string(),
            params,
            seed: r.seed,
            spec,
            reads: BTreeMap::new(),
        };
        keyed.push(job);
    }
    // Keyed like pipeline jobs, with the command (`conceal`, `discover`) as the stage kind.
    Ok(keyed
        .into_iter()
        .map(|job| keyed_as(stage, &ctx.profile_name, job))
        .collect())
}

/// Runs keyed jobs (those not in the store) and loads every result.
fn run_keyed(
    profile: &str,
    jobs: &[Keyed],
    results: &Path,
    workers: usize,
) -> Result<Vec<Option<RunOutput>>> {
    let store = Store::open_write(results)?;
    let mut todo: Vec<&Keyed> = Vec::new();
    for k in jobs {
        if !matches!(store.verify(profile, &k.job.stage, &k.key), Ok(true))
            && !todo.iter().any(|t| t.key == k.key)
        {
            todo.push(k);
        }
    }
    let total = todo.len();
    let mut distinct: Vec<&str> = jobs.iter().map(|k| k.key.as_str()).collect();
    distinct.sort();
    distinct.dedup();
    if total > 0 {
        eprintln!(
            "{} simulations to run ({} of {} distinct ones stored)",
            total,
            distinct.len() - total,
            distinct.len()
        );
    }
    let errors = std::sync::Mutex::new(Vec::<String>::new());
    let done = std::sync::atomic::AtomicUsize::new(0);
    let threads = crate::parallel::threads_per_worker(workers);
    crate::parallel::for_each_queued(todo, workers, |k| {
        match pipeline::execute(&store, profile, k, threads) {
            Ok(_) => {
                let n = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
                eprintln!("[{n}/{total}] {} {}", k.job.stage, k.job.label());
            }
            Err(e) => {
                errors
                    .lock()
                    .unwrap()
                    .push(format!("{} {}: {e}", k.job.stage, k.job.label()))
            }
        }
    });
    let errors = errors.into_inner().unwrap();
    for e in &errors {
        eprintln!("warning: simulation failed: {e}");
    }
    jobs.iter()
        .map(|k| match store.verify(profile, &k.job.stage, &k.key) {
            Ok(true) => {
                let result =
                    pipeline::load_result(&store, profile, k).map_err(ModelError::StoredResult)?;
                Ok(Some(RunOutput {
                    result,
                    seconds: store
                        .manifest(profile, &k.job.stage, &k.key)
                        .map_or(0.0, |m| m.seconds),
                    dir: store.job_dir(profile, &k.job.stage, &k.key),
                    bed: match &k.job.spec {
                        JobSpec::Rake(r) => Some((r.length, r.width)),
                        JobSpec::Drop(_) => None,
                    },
                    clumps: clumps_of(&k.job.spec)?,
                }))
            }
            _ => Ok(None),
        })
        .collect()
}

/// A finished run: its result, the directory its files are stored in, and for a raking run
/// the platform's length and width [m].
#[derive(Debug, Clone)]
pub struct RunOutput {
    pub result: JobResult,
    /// The job's wall time when it ran [s] (its manifest's), whenever that was.
    pub seconds: f64,
    pub dir: std::path::PathBuf,
    pub bed: Option<(f64, f64)>,
    /// The run's rigid clumps (particle ids), regenerated from its spec: the particle
    /// generator is deterministic, so the stored files need no clump column.
    pub clumps: Vec<Vec<usize>>,
}

/// The bed's height profile of a raking run at positions `x` [m] along the raking direction,
/// from its stored final state (`final.csv`). Definition: the platform's width is cut into
/// strips one mean diameter wide; in each strip, the surface height is the top (z + r) of the
/// highest particle whose centre lies within half the smallest spacing of `x` (one 400 µm cell
/// for a single point) of the position, and 0 where there is none; the profile is the mean over
/// the strips [m]. Positions must lie on the platform, [0, length].
pub fn height_profile(run: &RunOutput, x: &[f64]) -> Result<Vec<f64>> {
    let needs_raking = || ModelError::NeedsRaking {
        what: "height profile",
    };
    let (length, width) = run.bed.ok_or_else(needs_raking)?;
    let JobResult::Rake(r) = &run.result else {
        return Err(needs_raking());
    };
    let rows = crate::output::read_particles(&run.dir.join("final.csv"))?;
    let particles: Vec<([f64; 3], f64)> = rows.iter().map(|p| (p.position, p.radius)).collect();
    profile_of(&particles, x, length, width, r.mean_diameter)
}

/// [`height_profile`] of particles (centre, radius) on a platform `length` × `width` [m], in
/// strips `strip` wide.
pub fn profile_of(
    particles: &[([f64; 3], f64)],
    x: &[f64],
    length: f64,
    width: f64,
    strip: f64,
) -> Result<Vec<f64>> {
    if let Some(&bad) = x.iter().find(|v| !(0.0..=length).contains(*v)) {
        return Err(ModelError::OffPlatform { x: bad, length });
    }
    let half = 0.5
        * x.windows(2)
            .map(|w| w[1] - w[0])
            .fold(if x.len() < 2 { 4.0e-4 } else { f64::INFINITY }, f64::min);
    let strips = ((width / strip).floor() as usize).max(1);
    let mut top = vec![vec![0.0f64; strips]; x.len()];
    for &([px, py, pz], radius) in particles {
        let s = (((py / width).rem_euclid(1.0) * strips as f64) as usize).min(strips - 1);
        for (i, xi) in x.iter().enumerate() {
            if (px - xi).abs() <= half {
                top[i][s] = top[i][s].max(pz + radius);
            }
        }
    }
    Ok(top
        .iter()
        .map(|t| t.iter().sum::<f64>() / strips as f64)
        .collect())
}

/// The clumps of a raking job (none without satellites, and then nothing is regenerated; no
/// pile observable needs them).
fn clumps_of(spec: &JobSpec) -> Result<Vec<Vec<usize>>> {
    Ok(match spec {
        JobSpec::Rake(r) if r.satellites.is_some() => r.simulation_spec()?.clumps,
        _ => Vec::new(),
    })
}

/// The layer's mean diameter of a raking run (`layer_mean_diameter`), from its stored final
/// state: the number mean over the particles whose centre lies over the platform, [0, length]
/// in x — the particles the bed measures count — with each clump taken as one particle of
/// its volume-equivalent diameter 2(Σ r³)^(1/3) at its volume-weighted centre [m]. `None`
/// when no particle is left on the platform.
pub fn layer_mean_diameter(run: &RunOutput) -> Result<Option<f64>> {
    let (length, _) = run.bed.ok_or(ModelError::NeedsRaking {
        what: "layer's mean diameter",
    })?;
    let rows = crate::output::read_particles(&run.dir.join("final.csv"))?;
    let particles: Vec<(usize, f64, f64)> = rows
        .iter()
        .map(|p| (p.id, p.position[0], p.radius))
        .collect();
    Ok(mean_body_diameter(&particles, &run.clumps, 0.0, length))
}

/// [`layer_mean_diameter`] of particles (id, x, radius), grouped into `clumps` (ids; members
/// missing from `particles` were removed with their clump), over x ∈ [x0, x1].
pub fn mean_body_diameter(
    particles: &[(usize, f64, f64)],
    clumps: &[Vec<usize>],
    x0: f64,
    x1: f64,
) -> Option<f64> {
    let mut body: BTreeMap<usize, usize> = BTreeMap::new();
    for (b, c) in clumps.iter().enumerate() {
        for &i in c {
            body.insert(i, b);
        }
    }
    // Per body: Σ r³ and Σ r³ x. Spheres outside every clump are bodies of their own, keyed
    // after the clumps.
    let mut sums: BTreeMap<usize, (f64, f64)> = BTreeMap::new();
    for &(id, x, r) in particles {
        let b = body.get(&id).copied().unwrap_or(clumps.len() + id);
        let e = sums.entry(b).or_insert((0.0, 0.0));
        e.0 += r.powi(3);
        e.1 += r.powi(3) * x;
    }
    let d: Vec<f64> = sums
        .values()
        .filter(|(v, vx)| (x0..=x1).contains(&(vx / v)))
        .map(|(v, _)| 2.0 * v.cbrt())
        .collect();
    (!d.is_empty()).then(|| d.iter().sum::<f64>() / d.len() as f64)
}

/// The value of an observable in a run's result; `None` when the run gives none (no pile).
pub fn observe(obs: Observable, r: &Option<RunOutput>) -> Option<f64> {
    match (obs, &r.as_ref()?.result) {
        (Observable::AngleOfRepose, JobResult::Drop(d)) => d.angle_deg,
        (Observable::AreaRatio, JobResult::Rake(x)) => Some(x.area_ratio_mean),
        (Observable::AreaRatioSpread, JobResult::Rake(x)) => Some(x.area_ratio_std),
        (Observable::VolumeFraction, JobResult::Rake(x)) => Some(x.volume_fraction_mean),
        (Observable::MeanZOverD, JobResult::Rake(x)) => x.mean_z_over_d,
        _ => None,
    }
}

/// Everything a run measures for its group: each scalar observable at point 0, and each point
/// j of the group's curve observation (the height profile on its recorded x) at point j.
/// Empty for a failed run.
pub fn run_values(
    rec: &Recordings,
    g: &Group,
    r: &Option<RunOutput>,
) -> Result<BTreeMap<(Observable, usize), f64>> {
    let mut out = BTreeMap::new();
    let Some(run) = r else {
        return Ok(out);
    };
    for obs in observables_of(g) {
        if let Some(v) = observe(obs, r) {
            out.insert((obs, 0), v);
        }
    }
    let records = |o: Observable| {
        g.observations
            .iter()
            .any(|id| observation(rec, id).observable == o)
    };
    // Read from the stored final state, so only where the group records it.
    if records(Observable::LayerMeanDiameter)
        && let Some(v) = layer_mean_diameter(run)?
    {
        out.insert((Observable::LayerMeanDiameter, 0), v);
    }
    if let Some(x) = curve_x(rec, g)? {
        for (j, v) in height_profile(run, &x)?.into_iter().enumerate() {
            out.insert((Observable::HeightProfile, j), v);
        }
    }
    Ok(out)
}

/// The x of a group's height-profile observation, if it has one (at most one per condition).
pub fn curve_x(rec: &Recordings, g: &Group) -> Result<Option<Vec<f64>>> {
    let curves: Vec<&Observation> = g
        .observations
        .iter()
        .map(|id| observation(rec, id))
        .filter(|o| o.observable == Observable::HeightProfile)
        .collect();
    match curves.as_slice() {
        [] => Ok(None),
        [o] => Ok(o.curve.as_ref().map(|c| c.x.clone())),
        [a, b, ..] => Err(ModelError::TwoCurves {
            first: a.id.clone(),
            second: b.id.clone(),
        }),
    }
}

/// The scalar observables a group's simulation measures.
pub fn observables_of(g: &Group) -> Vec<Observable> {
    if g.experiment == "repose" {
        vec![Observable::AngleOfRepose]
    } else {
        vec![
            Observable::AreaRatio,
            Observable::AreaRatioSpread,
            Observable::VolumeFraction,
            Observable::MeanZOverD,
        ]
    }
}

/// The observation of `rec` with a given id.
pub fn observation<'r>(rec: &'r Recordings, id: &str) -> &'r Observation {
    rec.observations
        .iter()
        .find(|o| o.id == id)
        .expect("group ids come from the file")
}

#[cfg(test)]
mod tests {
    use super::{mean_body_diameter, profile_of};

    #[test]
    fn piles_follow_the_pile_size_rule_and_the_stand_in() {
        use super::{Context, Group, ModelPoint, Numerics, PileRule};
        use crate::discrepancy::recordings::{Conditions, PileMethod, Setup};
        use crate::pipeline::config::Pipeline;
        use crate::pipeline::summary::{PileSizeConvergence, PileSizeSeries, SizeVerdict};
        let pipe =
            Pipeline::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("pipeline.yaml"))
                .unwrap();
        let series =
            |range: &str, method: &str, converged: Option<usize>, largest| PileSizeSeries {
                range: range.into(),
                method: method.into(),
                points: Vec::new(),
                verdict: SizeVerdict {
                    converged_count: converged,
                    first_all_piled: None,
                    largest_all_piled: largest,
                    comparisons: Vec::new(),
                    note: converged.is_none().then(|| "still rising".to_string()),
                    extrapolations: Vec::new(),
                },
            };
        let study = PileSizeConvergence {
            rule: String::new(),
            surface_energy: 1e-4,
            series: vec![
                series("45-75", "cylinder", Some(5000), Some(10000)),
                series("45-75", "funnel", None, Some(4000)),
                series("106-150", "funnel", None, None),
                series("106-150", "cylinder", Some(500), Some(5000)),
            ],
        };
        let pile = |range: [f64; 2], method: Option<PileMethod>| Group {
            experiment: "repose".into(),
            conditions: Conditions {
                range: Some(range),
                ..Conditions::default()
            },
            setup: Setup {
                method,
                ..Setup::default()
            },
            observations: Vec::new(),
        };
        let model = ModelPoint {
            gamma: 1e-4,
            mechanism: None,
        };
        let numerics = Numerics {
            rayleigh_fraction: 0.2,
        };
        let fine = [45e-6, 75e-6];
        let coarse = [106e-6, 150e-6];
        let n = |ctx: &Context, g: &Group| ctx.spec(g, &model, &numerics, 1).unwrap().particles();
        // The default profile: the paper's 10,000 / 4,000 drop particles × 0.25.
        let plain = Context::new(&pipe, "default").unwrap();
        assert_eq!(n(&plain, &pile(fine, None)), 2500);
        let ruled = Context::new(&pipe, "default")
            .unwrap()
            .with_pile_study("paper", &study);
        // The cylinder converged at 5,000: the pile grows to it.
        assert_eq!(n(&ruled, &pile(fine, Some(PileMethod::Cylinder))), 5000);
        // The funnel has not converged: its largest count at which every seed piled.
        assert_eq!(n(&ruled, &pile(fine, Some(PileMethod::Funnel))), 4000);
        let c = ruled.least_pile(Some("45-75"), "funnel").unwrap();
        assert_eq!(
            (c.rule, c.note.as_deref()),
            (PileRule::NotConverged, Some("still rising"))
        );
        // No pile-forming count at all: the profile's count (1,000 at 106–150 µm).
        assert_eq!(n(&ruled, &pile(coarse, Some(PileMethod::Funnel))), 1000);
        assert_eq!(ruled.least_pile(Some("106-150"), "funnel"), None);
        // A converged count below the profile's never shrinks a pile.
        assert_eq!(n(&ruled, &pile(coarse, None)), 1000);
        // A range the study did not run takes the largest count it asks of the method: the
        // 75–106 µm funnel the 45–75 µm funnel's 4,000 (the profile's is 1,500).
        let mid = [75e-6, 106e-6];
        assert_eq!(n(&plain, &pile(mid, Some(PileMethod::Funnel))), 1500);
        assert_eq!(n(&ruled, &pile(mid, Some(PileMethod::Funnel))), 4000);
        let c = ruled.least_pile(Some("75-106"), "cylinder").unwrap();
        assert_eq!((c.count, c.rule), (5000, PileRule::OtherRange));
        assert!(c.note.unwrap().contains("(45-75, converged count)"));
        // A recorded count (a simulation's pile, as the paper's Table 1) is simulated as
        // recorded: not scaled by the profile (10,000 × 0.25), not raised to the study's 4,000
        // (3,000 at 45–75 µm), not capped by it (10,000 at 106–150 µm), at every profile.
        let counted = |range, count| Group {
            setup: Setup {
                method: Some(PileMethod::Funnel),
                count: Some(count),
                ..Setup::default()
            },
            ..pile(range, None)
        };
        for ctx in [&plain, &ruled, &Context::new(&pipe, "ci").unwrap()] {
            assert_eq!(n(ctx, &counted(fine, 10000)), 10000);
            assert_eq!(n(ctx, &counted(fine, 3000)), 3000);
            assert_eq!(n(ctx, &counted(coarse, 10000)), 10000);
        }
        // A recorded outlet keeps its width in largest diameters (1.2 mm over 75 µm: 16); the
        // model's funnel is 8 largest diameters wide without one.
        let outlet = |ctx: &Context, w: Option<f64>| {
            let g = Group {
                setup: Setup {
                    method: Some(PileMethod::Funnel),
                    funnel_outlet: w,
                    ..Setup::default()
                },
                ..pile(fine, None)
            };
            match ctx.spec(&g, &model, &numerics, 1).unwrap() {
                crate::pipeline::job::JobSpec::Drop(d) => match d.method {
                    crate::scenario::PourMethod::Funnel {
                        outlet_diameters, ..
                    } => outlet_diameters,
                    m => panic!("{m:?}"),
                },
                j => panic!("{j:?}"),
            }
        };
        assert!((outlet(&ruled, Some(1.2e-3)) - 16.0).abs() < 1e-12);
        assert_eq!(outlet(&ruled, None), 8.0);
        // The cylinder as the stand-in for a recorded funnel follows the cylinder's rule.
        let mut stand_in = ruled;
        stand_in.pile_method = Some(stand_in.pour_method(PileMethod::Cylinder));
        assert_eq!(n(&stand_in, &pile(fine, Some(PileMethod::Funnel))), 5000);
    }

    /// Three spheres of 40, 60 and 80 µm on the platform, one of 100 µm off it, and a host of
    /// 60 µm carrying a satellite of 0.3 × its radius: the clump is one particle of diameter
    /// 60·(1 + 0.3³)^(1/3) µm, and the mean is over four particles.
    #[test]
    fn the_layer_mean_diameter_counts_a_clump_as_one_particle() {
        let r = |d: f64| 0.5 * d * 1e-6;
        let ps = [
            (0, 0.1e-3, r(40.0)),
            (1, 0.5e-3, r(60.0)),
            (2, 0.9e-3, r(80.0)),
            (3, 1.5e-3, r(100.0)),
            (4, 0.3e-3, r(60.0)),
            (5, 0.3e-3 + r(60.0), 0.3 * r(60.0)),
        ];
        let clumps = vec![vec![4, 5]];
        let eq = 60.0 * (1.0f64 + 0.027).cbrt();
        let expect = (40.0 + 60.0 + 80.0 + eq) / 4.0 * 1e-6;
        let got = mean_body_diameter(&ps, &clumps, 0.0, 1.2e-3).unwrap();
        assert!((got - expect).abs() < 1e-15, "{got} vs {expect}");
        // Without the clump, the satellite is a particle of its own.
        let spheres = mean_body_diameter(&ps, &[], 0.0, 1.2e-3).unwrap();
        let expect = (40.0 + 60.0 + 80.0 + 60.0 + 18.0) / 5.0 * 1e-6;
        assert!((spheres - expect).abs() < 1e-15);
        assert_eq!(mean_body_diameter(&ps, &clumps, 2.0e-3, 3.0e-3), None);
    }

    /// A square monolayer of spheres (diameter d) on the first half of the platform and a
    /// double layer on the second quarter of it: the profile is d over the monolayer, 2d over
    /// the double layer and 0 on the bare platform.
    #[test]
    fn the_height_profile_of_known_layers() {
        let (d, length, width) = (50e-6, 2.0e-3, 0.5e-3);
        let mut ps = Vec::new();
        let (nx, ny) = ((length / d) as usize, (width / d) as usize);
        for i in 0..nx / 2 {
            for j in 0..ny {
                let (x, y) = ((i as f64 + 0.5) * d, (j as f64 + 0.5) * d);
                ps.push(([x, y, 0.5 * d], 0.5 * d));
                if i >= nx / 4 {
                    ps.push(([x, y, 1.5 * d], 0.5 * d));
                }
            }
        }
        let x = [0.2e-3, 0.4e-3, 0.7e-3, 1.4e-3, 1.8e-3];
        let h = profile_of(&ps, &x, length, width, d).unwrap();
        let expect = [d, d, 2.0 * d, 0.0, 0.0];
        for (a, b) in h.iter().zip(expect) {
            assert!((a - b).abs() < 1e-12, "{h:?}");
        }
        assert!(
            profile_of(&ps, &[2.5e-3], length, width, d)
                .unwrap_err()
                .to_string()
                .contains("off the platform")
        );
    }
}
