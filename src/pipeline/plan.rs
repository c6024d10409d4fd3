//! Expanding stages into jobs (one simulation each) for a profile, given the summaries of the
//! stages they read. The job builders ([`rake_spec`], [`drop_spec`]) and the scalings they use
//! ([`area_scale`], [`mean_volume_uniform`]) are public on purpose: discovery
//! (`discrepancy::model`) builds a recorded condition's job with them, so it runs exactly as the
//! pipeline's job of that condition would.

use std::collections::BTreeMap;
use std::f64::consts::PI;

use super::config::{ConfigError, Gamma, PAPER_BOX, Pipeline, PipelineFile, Profile, StageDef};
use super::job::{Job, JobSpec, method_name, params_match};
use super::summary::Summary;
use crate::dem::{DiameterDistribution, PairOverride};
use crate::scenario::{DropSpec, PourMethod, RakeSpec};

/// Why a stage cannot be expanded into jobs.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// Its surface energy is not a valid choice (`pipeline.yaml`).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// It uses the calibrated surface energy without needing a stage that calibrates it.
    #[error(
        "stage `{stage}` uses the calibrated surface energy but needs no calibrate_gamma stage"
    )]
    NoCalibration { stage: String },
    /// A representative job of `timestep_convergence` matches no job of its stage.
    #[error(transparent)]
    NoSuchJob(Box<NoSuchJob>),
}

/// A representative job of `timestep_convergence` that matches no job of its stage.
#[derive(Debug, thiserror::Error)]
#[error(
    "{file}:{line}: stages.{stage}.jobs[{index}]: no job of `{of}` has the params {params}; give the params of one of its jobs (`replicate status` lists their conditions)"
)]
pub struct NoSuchJob {
    /// The pipeline file and the line of the entry (`-` where it cannot be found).
    pub file: String,
    pub line: String,
    pub stage: String,
    pub index: usize,
    pub of: String,
    pub params: String,
}

/// Mean particle volume of diameters uniform by number in [a, b]: (π/6)(b⁴ − a⁴)/(4(b − a)) [m³].
pub fn mean_volume_uniform(a: f64, b: f64) -> f64 {
    if (b - a).abs() < 1e-15 {
        PI / 6.0 * a.powi(3)
    } else {
        PI / 6.0 * (b.powi(4) - a.powi(4)) / (4.0 * (b - a))
    }
}

/// The platform-area scale of a profile relative to the paper's 60 mm × 2 mm.
pub fn area_scale(p: &Profile) -> f64 {
    p.rake.length * p.rake.width / (PAPER_BOX[0] * PAPER_BOX[1])
}

/// A count scaled by a factor, at least 1.
fn scaled(n: usize, f: f64) -> usize {
    ((n as f64 * f).round() as usize).max(1)
}

/// The pipeline's powder at surface energy γ, and the powder–steel contacts at the same γ.
fn cohesive_powder(f: &PipelineFile, gamma: f64) -> (crate::dem::Material, PairOverride) {
    let mut powder = f.materials.powder.clone();
    powder.surface_energy = gamma;
    let wall = PairOverride {
        surface_energy: Some(gamma),
        ..Default::default()
    };
    (powder, wall)
}

/// The pipeline's raking job for one condition: its materials, contact law and time step, the
/// profile's box, the blade of the paper (200 µm thick, rounded edge), surface energy `gamma`
/// for the powder and its contacts with steel.
#[allow(clippy::too_many_arguments)]
pub fn rake_spec(
    f: &PipelineFile,
    profile: &Profile,
    diameter: DiameterDistribution,
    count: usize,
    speed: f64,
    gap: f64,
    gamma: f64,
    seed: u64,
) -> RakeSpec {
    let (powder, wall_contact) = cohesive_powder(f, gamma);
    RakeSpec {
        powder,
        steel: f.materials.steel.clone(),
        wall_contact,
        diameter,
        satellites: None,
        count,
        length: profile.rake.length,
        width: profile.rake.width,
        height: profile.rake.height,
        speed,
        gap,
        blade_thickness: 2.0e-4,
        blade_edge_radius: None,
        blade_mount: f.blade_mount.clone(),
        heap_height: (0.75 * profile.rake.height).min(1.5e-3),
        settle_time: 0.04,
        seed,
        rayleigh_fraction: f.rayleigh_fraction,
        contact: f.contact,
        sample_interval: 2.0e-3,
        angle_window_diameters: 5.0,
    }
}

/// The pipeline's angle-of-repose job for one condition (see [`rake_spec`]).
pub fn drop_spec(
    f: &PipelineFile,
    profile: &Profile,
    diameter: DiameterDistribution,
    count: usize,
    method: PourMethod,
    gamma: f64,
    seed: u64,
) -> DropSpec {
    let (powder, wall_contact) = cohesive_powder(f, gamma);
    DropSpec {
        powder,
        steel: f.materials.steel.clone(),
        wall_contact,
        diameter,
        satellites: None,
        count,
        method,
        dish_radius: None,
        fill_time: 0.05,
        max_time: profile.drop.max_time,
        seed,
        rayleigh_fraction: f.rayleigh_fraction,
        contact: f.contact,
    }
}

/// Expands a stage into its jobs. `upstream` holds the summaries of the stages it needs;
/// `Ok(None)` when one of them is not available yet.
pub fn expand(
    pipe: &Pipeline,
    stage: &str,
    profile: &Profile,
    upstream: &BTreeMap<String, Summary>,
) -> Result<Option<Vec<Job>>, PlanError> {
    let f = &pipe.file;
    let def = &f.stages[stage];
    let mut reads = BTreeMap::new();
    for n in def.needs() {
        match upstream.get(n) {
            Some(s) => {
                reads.insert(n.clone(), s.hash.clone());
            }
            None => return Ok(None),
        }
    }
    let gamma = |v: &serde_yaml::Value| -> Result<f64, PlanError> {
        match pipe.gamma_of(stage, v)? {
            Gamma::Pinned(g) => Ok(g),
            Gamma::Calibrated => def
                .needs()
                .iter()
                .filter_map(|n| upstream.get(n))
                .find_map(|s| s.calibrated_gamma)
                .ok_or_else(|| PlanError::NoCalibration {
                    stage: stage.to_string(),
                }),
        }
    };
    let rake = |d: DiameterDistribution, count: usize, speed: f64, gap: f64, g: f64, seed: u64| {
        rake_spec(f, profile, d, count, speed, gap, g, seed)
    };
    let uni = |r: &str| {
        let s = &f.size_ranges[r];
        DiameterDistribution::UniformNumber {
            min: s.min,
            max: s.max,
        }
    };
    let mut jobs = Vec::new();
    let push =
        |jobs: &mut Vec<Job>, params: Vec<(&str, serde_json::Value)>, seed: u64, spec: JobSpec| {
            jobs.push(Job {
                stage: stage.to_string(),
                params: params
                    .into_iter()
                    .map(|(k, v)| (k.to_string(), v))
                    .collect(),
                seed,
                spec,
                reads: reads.clone(),
            })
        };
    match def {
        StageDef::CalibrateGamma {
            surface_energies,
            ranges,
            counts,
            method,
            fill_time,
            ..
        } => {
            for r in ranges {
                for &g in surface_energies {
                    for &seed in &profile.seeds {
                        let mut spec = drop_spec(
                            f,
                            profile,
                            uni(r),
                            scaled(counts[r], profile.drop.count_scale),
                            *method,
                            g,
                            seed,
                        );
                        if let Some(t) = fill_time {
                            spec.fill_time = *t;
                        }
                        push(
                            &mut jobs,
                            vec![("range", r.as_str().into()), ("gamma", g.into())],
                            seed,
                            JobSpec::Drop(Box::new(spec)),
                        );
                    }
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
            let g = gamma(surface_energy)?;
            for r in ranges {
                for &seed in &profile.seeds {
                    let spec = rake(
                        uni(r),
                        scaled(counts[r], area_scale(profile)),
                        *speed,
                        *gap,
                        g,
                        seed,
                    );
                    push(
                        &mut jobs,
                        vec![("range", r.as_str().into())],
                        seed,
                        JobSpec::Rake(Box::new(spec)),
                    );
                }
            }
        }
        StageDef::RakeSpeedGap {
            surface_energy,
            range,
            count,
            speeds,
            gaps,
            ..
        } => {
            let g = gamma(surface_energy)?;
            for &v in speeds {
                for &d in gaps {
                    for &seed in &profile.seeds {
                        let spec = rake(
                            uni(range),
                            scaled(*count, area_scale(profile)),
                            v,
                            d,
                            g,
                            seed,
                        );
                        push(
                            &mut jobs,
                            vec![("speed", v.into()), ("gap", d.into())],
                            seed,
                            JobSpec::Rake(Box::new(spec)),
                        );
                    }
                }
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
            let g = gamma(surface_energy)?;
            let r = &f.size_ranges[&volume_of.range];
            let volume = scaled(volume_of.count, area_scale(profile)) as f64
                * mean_volume_uniform(r.min, r.max);
            for &d in diameters {
                let n = ((volume / (PI / 6.0 * d.powi(3))).round() as usize).max(1);
                for &seed in &profile.seeds {
                    let spec = rake(
                        DiameterDistribution::Fixed { value: d },
                        n,
                        *speed,
                        *gap,
                        g,
                        seed,
                    );
                    push(
                        &mut jobs,
                        vec![("diameter", d.into())],
                        seed,
                        JobSpec::Rake(Box::new(spec)),
                    );
                }
            }
        }
        StageDef::TimestepConvergence {
            refinements,
            jobs: refs,
            profiles,
            ..
        } => {
            let here = profiles.is_empty() || profiles.contains(&profile.name);
            for (index, r) in refs.iter().enumerate().filter(|_| here) {
                let Some(theirs) = expand(pipe, &r.stage, profile, upstream)? else {
                    return Ok(None);
                };
                let chosen: Vec<Job> = theirs
                    .into_iter()
                    .filter(|j| params_match(&j.params, &r.params))
                    .collect();
                if chosen.is_empty() {
                    return Err(PlanError::NoSuchJob(Box::new(NoSuchJob {
                        file: pipe.path.display().to_string(),
                        line: super::config::line_of(
                            &pipe.text,
                            &format!("stages.{stage}.jobs[{index}]"),
                        )
                        .map_or("-".into(), |l| l.to_string()),
                        stage: stage.to_string(),
                        index,
                        of: r.stage.clone(),
                        params: serde_json::to_string(&r.params).unwrap_or_default(),
                    })));
                }
                for j in &chosen {
                    for &by in refinements {
                        let mut spec = j.spec.clone();
                        let fr = spec.rayleigh_fraction() / by;
                        spec.set_rayleigh_fraction(fr);
                        let mut params = j.params.clone();
                        params.insert("of".into(), r.stage.as_str().into());
                        params.insert("rayleigh_fraction".into(), fr.into());
                        jobs.push(Job {
                            stage: stage.to_string(),
                            params,
                            seed: j.seed,
                            spec,
                            // What the job depends on is what the job it repeats reads (the
                            // calibration), not the summaries this stage compares with.
                            reads: j.reads.clone(),
                        });
                    }
                }
            }
        }
        StageDef::PileSizeConvergence {
            ranges,
            surface_energy,
            counts,
            methods,
            profiles,
            seeds,
            ..
        } => {
            // The counts are the study's variable: used as given, not scaled by the profile.
            let here = profiles.is_empty() || profiles.contains(&profile.name);
            let seeds = if seeds.is_empty() {
                &profile.seeds
            } else {
                seeds
            };
            for r in ranges.iter().filter(|_| here) {
                for m in methods {
                    for &n in counts {
                        for &seed in seeds {
                            let spec = drop_spec(f, profile, uni(r), n, *m, *surface_energy, seed);
                            push(
                                &mut jobs,
                                vec![
                                    ("range", r.as_str().into()),
                                    ("method", method_name(m).into()),
                                    ("count", n.into()),
                                ],
                                seed,
                                JobSpec::Drop(Box::new(spec)),
                            );
                        }
                    }
                }
            }
        }
        StageDef::ContactAngles { .. } | StageDef::GapAnalysis { .. } => {}
    }
    // A stage that sets its own step, for all its jobs or by size range (the convergence rule
    // in pipeline.yaml).
    for j in &mut jobs {
        if let Some(fr) = def.rayleigh_fraction_for(&j.params) {
            j.spec.set_rayleigh_fraction(fr);
        }
    }
    Ok(Some(jobs))
}
