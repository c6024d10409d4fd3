//! `replicate discover`: from recordings to a verdict on missing physics.
//!
//! 1. **Baseline.** Every recorded condition (a *group* of observations one run measures) is
//!    simulated with the current calibrated model on `replicates` seeds, so the simulation's own
//!    spread s is known.
//! 2. **Locate.** Standardised residuals z = (recorded − mean)/σ, σ² = u² + s²(1 + 1/n), flags
//!    for |z| > 3 and the pattern in words (`residuals::describe`). The fits below use
//!    σ² = u² + s²(3 + 1/n): a response-surface design point is one run shifted by the
//!    baseline's seed-1 offset, so its error is the difference of two realisations (2s² if
//!    uncorrelated; common random numbers only reduce it; a fines point, one unshifted
//!    realisation, has s², so its σ is conservative); the "before" misfit uses the same σ.
//! 3. **Hypothesise.** Each available catalog mechanism (`catalog`) is a candidate.
//! 4. **Fit.** Each candidate's parameter θ is fitted together with the surface energy γ (a new
//!    mechanism moves the angle of repose too, which is what γ was calibrated on). Simulations
//!    are expensive and noisy, so: a 3 × 3 design in (θ, ln γ) — θ at off, the middle and the
//!    top of its range, γ at ½, 1 and 2 × the calibrated value.
//!    - *Common random numbers* where the mechanism keeps the particles a seed draws
//!      (`Mechanism::keeps_particles`): every design point on seed 1, shifted onto the
//!      replicate mean at the baseline point, so differences between points are not
//!      realisation noise. A fines tail resamples every diameter, so its points with the
//!      tail on get seeds of their own (101, …) and are not shifted.
//!    - *Response surfaces*, one per observation: the γ-only surface [1, ℓ, ℓ²] through its 3
//!      points, plus [θ, θ², θℓ] fitted to what the candidate's points add, so that the
//!      families are nested.
//!    - *Minimum*: χ²(θ, ln γ) on a 61 × 61 grid inside the design box (no extrapolation).
//!    - *Intervals*: where the profile χ² rises by 1 × the fit's scale factor max(1, χ²/dof),
//!      widened by the surfaces' own error. A surrogate bootstrap (200 refits, re-minimised on
//!      the recordings) adds its 16th–84th percentile half-widths in quadrature. Each refit
//!      moves the design values by their error: √2·s·N(0, 1) for shifted points, one draw
//!      per observation shared by all of a candidate's points (they are one realisation, seed
//!      1); s·N(0, 1) per point where they have seeds of their own. That error is scaled by
//!      the candidate's *design scatter*, the RMS standardised residual of its points about
//!      its surface per observable (at least 1), so a mechanism that makes runs noisier than
//!      the baseline widens its own intervals.
//!
//!    The model without a new mechanism is refitted in γ alone the same way, so that every
//!    candidate is compared with the best the old physics can do. Budget: `replicates` ×
//!    groups + (2 + 6 × candidates) × groups simulations, all cached in the store (a second
//!    discovery on the same conditions reruns nothing).
//! 5. **Decide.** Δχ² = χ²(γ only) − χ²(candidate); AIC = χ² + 2k (k = 2 for a candidate, 1 for
//!    γ only) and BIC = χ² + k ln N; held-out error = RMS z of each group predicted by a fit
//!    without it. The threshold on the largest Δχ² is calibrated on the simulation's own noise:
//!    the 99th percentile of max Δχ² over candidates in 400 data sets drawn from the γ-only fit
//!    with the recordings' σ (parametric bootstrap; it includes the look-elsewhere effect of
//!    trying every candidate). Verdicts:
//!    - `found`: the best candidate exceeds the threshold and leaves an acceptable fit
//!      (Wilson–Hilferty z of χ² ≤ 3.09, p ≥ 0.001);
//!    - `nothing_missing`: the γ-only fit is acceptable and no candidate exceeds the threshold;
//!    - `not_explained`: the γ-only fit is not acceptable and no candidate both exceeds the
//!      threshold and fits acceptably.
//!
//!    Two candidates above the threshold whose AIC differ by less than 2 explain the data
//!    equally; the report then names the measurement (observable and condition, among those the
//!    simulated runs measure) where their fitted models differ most in units of the simulation's
//!    spread.
//! 6. **Report.** `DIR/report.md`, `DIR/report.json`, `DIR/fit.svg`.

use anyhow::{Result, bail};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

use super::catalog::Mechanism;
use super::model::{self, Context, Group, ModelPoint, Numerics, Run};
use super::recordings::{Observable, Recordings};
use super::residuals::{self, Simulated};

/// What a fit compares: (group, observable, point) — point 0 for a scalar, the index on the
/// recorded x for a curve.
type Key = (usize, Observable, usize);

/// Options of `replicate discover`.
pub struct DiscoverOptions<'a> {
    pub gamma: f64,
    pub replicates: u64,
    pub candidates: Vec<Mechanism>,
    pub results: &'a Path,
    pub workers: usize,
}

/// A fitted value with its interval.
#[derive(Debug, Clone, Serialize)]
pub struct Fitted {
    pub value: f64,
    pub lo: f64,
    pub hi: f64,
    pub unit: String,
}

/// One candidate's row of the ranked table.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateReport {
    pub name: String,
    /// χ² of the baseline (calibrated model, no refit) and after the fit.
    pub misfit_before: f64,
    pub misfit_after: f64,
    /// Δχ² against the γ-only refit.
    pub delta_chi2: f64,
    /// RMS standardised residual of each group predicted by a fit without it.
    pub heldout_error: f64,
    /// AIC = χ² + 2k.
    pub criterion: f64,
    pub bic: f64,
    pub parameters: BTreeMap<String, Fitted>,
    pub acceptable: bool,
    /// Design runs of this candidate that failed (the engine stopped them, e.g. a jam under
    /// the blade), as "parameter, γ, conditions: reason".
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub failed_design_runs: Vec<String>,
    /// Conditions where none of the candidate's runs with the mechanism on succeeded: there its
    /// surface is the γ-only one (the candidate is not tested there).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub untested_conditions: Vec<String>,
    /// Per observable: the RMS residual of the candidate's design points about its surface in
    /// units of their assumed error (at least 1). The surrogate bootstrap scales the points'
    /// errors by it, so a mechanism that makes runs noisier than the baseline's spread widens
    /// its own intervals.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub design_scatter: BTreeMap<String, f64>,
}

/// `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub verdict: String,
    pub mechanism: Option<String>,
    pub parameters: BTreeMap<String, Fitted>,
    pub candidates: Vec<CandidateReport>,
    /// The γ-only refit (the old physics at its best).
    pub gamma_only: CandidateReport,
    pub threshold_delta_chi2: f64,
    pub observations: usize,
    pub pattern: Vec<String>,
    pub summary: Vec<String>,
    pub separating_measurement: Option<String>,
    /// Recorded measurements the calibrated model cannot make (left out of the fit).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub not_reproduced: Vec<String>,
    pub simulations: usize,
    pub calibrated_gamma: f64,
    pub replicates: u64,
}

/// Response surfaces of every observation (and every observable of every group) over the
/// design box of one model family.
struct Surface {
    /// Per key (group index, observable): coefficients of [1, θ, ℓ, θ², ℓ², θℓ] (γ-only: θ
    /// terms zero).
    coef: BTreeMap<Key, [f64; 6]>,
    theta: Option<(f64, f64)>,
}

const ELL: f64 = std::f64::consts::LN_2;

/// A surrogate-bootstrap draw: the N(0, 1) stream and the candidate's design scatter factor
/// per observable.
type Jitter<'a> = (&'a mut dyn FnMut() -> f64, &'a BTreeMap<Observable, f64>);

impl Surface {
    fn eval(&self, key: &Key, theta: f64, ell: f64) -> f64 {
        let c = &self.coef[key];
        c[0] + c[1] * theta
            + c[2] * ell
            + c[3] * theta * theta
            + c[4] * ell * ell
            + c[5] * theta * ell
    }
}

/// Least squares on the basis columns `used` (nalgebra's SVD; rank-deficient designs get the
/// minimum-norm solution).
fn lstsq(rows: &[[f64; 6]], y: &[f64], used: &[usize]) -> [f64; 6] {
    let a = nalgebra::DMatrix::from_fn(rows.len(), used.len(), |i, j| rows[i][used[j]]);
    let b = nalgebra::DVector::from_column_slice(y);
    let x = a
        .svd(true, true)
        .solve(&b, 1e-12)
        .unwrap_or_else(|_| nalgebra::DVector::zeros(used.len()));
    let mut c = [0.0; 6];
    for (i, &u) in used.iter().enumerate() {
        c[u] = x[i];
    }
    c
}

fn basis(theta: f64, ell: f64) -> [f64; 6] {
    [1.0, theta, ell, theta * theta, ell * ell, theta * ell]
}

/// What the fit needs about each recorded observation.
struct Obs {
    id: String,
    key: Key,
    recorded: f64,
    sigma: f64,
    /// γ is a setting of its group: ℓ does not act.
    gamma_set: bool,
}

fn chi2(obs: &[Obs], s: &Surface, theta: f64, ell: f64, skip: Option<usize>) -> f64 {
    obs.iter()
        .filter(|o| Some(o.key.0) != skip)
        .map(|o| {
            let l = if o.gamma_set { 0.0 } else { ell };
            ((o.recorded - s.eval(&o.key, theta, l)) / o.sigma).powi(2)
        })
        .sum()
}

/// The grid minimum of χ² over the design box: (χ², θ, ℓ).
fn minimise(obs: &[Obs], s: &Surface, skip: Option<usize>) -> (f64, f64, f64) {
    let n = 61;
    let thetas: Vec<f64> = match s.theta {
        Some((a, b)) => (0..n)
            .map(|i| a + (b - a) * i as f64 / (n - 1) as f64)
            .collect(),
        None => vec![0.0],
    };
    let mut best = (f64::INFINITY, 0.0, 0.0);
    for &t in &thetas {
        for j in 0..n {
            let ell = -ELL + 2.0 * ELL * j as f64 / (n - 1) as f64;
            let c = chi2(obs, s, t, ell, skip);
            if c < best.0 {
                best = (c, t, ell);
            }
        }
    }
    best
}

/// Profile intervals of θ and ℓ where χ² ≤ min + scale.
fn intervals(obs: &[Obs], s: &Surface, min: f64, scale: f64) -> ((f64, f64), (f64, f64)) {
    let n = 61;
    let (a, b) = s.theta.unwrap_or((0.0, 0.0));
    let mut th = (f64::INFINITY, f64::NEG_INFINITY);
    let mut el = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..n {
        let t = if s.theta.is_some() {
            a + (b - a) * i as f64 / (n - 1) as f64
        } else {
            0.0
        };
        for j in 0..n {
            let ell = -ELL + 2.0 * ELL * j as f64 / (n - 1) as f64;
            if chi2(obs, s, t, ell, None) <= min + scale {
                th = (th.0.min(t), th.1.max(t));
                el = (el.0.min(ell), el.1.max(ell));
            }
        }
    }
    (th, el)
}

/// Runs discovery on a recordings file; writes the report into `out`.
pub fn discover(
    ctx: &Context,
    rec: &Recordings,
    o: &DiscoverOptions,
    out: &Path,
) -> Result<Report> {
    let groups: Vec<Group> = model::groups(rec)?;
    let numerics = Numerics {
        rayleigh_fraction: ctx.pipe.file.rayleigh_fraction,
    };
    if o.replicates < 2 {
        bail!("--replicates must be at least 2: the simulation's own spread must be known");
    }
    let candidates: Vec<Mechanism> = o
        .candidates
        .iter()
        .copied()
        .filter(|m| m.entry().available)
        .collect();
    // ---------------------------------------------------------------- the runs
    let base = ModelPoint {
        gamma: o.gamma,
        mechanism: None,
    };
    let mut runs: Vec<Run> = Vec::new();
    for g in 0..groups.len() {
        for seed in 1..=o.replicates {
            runs.push(Run {
                group: g,
                model: base.clone(),
                seed,
            });
        }
    }
    // Design points: (family, θ, ℓ). Family None = γ only.
    let mut points: Vec<(Option<Mechanism>, f64, f64)> = vec![];
    for l in [-ELL, 0.0, ELL] {
        points.push((None, 0.0, l));
    }
    for &m in &candidates {
        let p = &m.entry().parameters[0];
        for t in [p.off, 0.5 * (p.off + p.max), p.max] {
            for l in [-ELL, 0.0, ELL] {
                points.push((Some(m), t, l));
            }
        }
    }
    let point_model = |m: Option<Mechanism>, t: f64, l: f64| ModelPoint {
        gamma: o.gamma * l.exp(),
        // θ = off is the default model itself: no mechanism, the same job.
        mechanism: m
            .filter(|mm| t != mm.entry().parameters[0].off)
            .map(|mm| (mm, vec![t])),
    };
    // Seeds: 1 for every point of a family that keeps the particles (common random numbers).
    // A family that draws other particles gains nothing from sharing seed 1 and would carry
    // that one realisation's error into every point, so its points with the mechanism on get
    // seeds of their own, 101, 102, …, and the surface averages their errors out.
    let seeds: Vec<u64> = {
        let mut k = BTreeMap::<Mechanism, u64>::new();
        points
            .iter()
            .map(|&(m, t, _)| match m {
                Some(mm) if !mm.keeps_particles() && t != mm.entry().parameters[0].off => {
                    let n = k.entry(mm).or_insert(100);
                    *n += 1;
                    *n
                }
                _ => 1,
            })
            .collect()
    };
    let first_design_run = runs.len();
    for (&(m, t, l), &seed) in points.iter().zip(&seeds) {
        for g in 0..groups.len() {
            runs.push(Run {
                group: g,
                model: point_model(m, t, l),
                seed,
            });
        }
    }
    let results = model::simulate(
        ctx, "discover", &groups, &runs, &numerics, o.results, o.workers,
    )?;
    // What each run measures: scalars, and the height profile on its recorded x.
    let values: Vec<BTreeMap<(Observable, usize), f64>> = runs
        .iter()
        .zip(&results)
        .map(|(r, out)| model::run_values(rec, &groups[r.group], out))
        .collect::<Result<_>>()?;
    let rep_n = o.replicates as usize;
    // Distinct jobs: where a group sets γ, the model's γ does not enter its job.
    let unique: std::collections::BTreeSet<String> = runs
        .iter()
        .map(|r| {
            let gamma = if groups[r.group].gamma_is_set() {
                0.0
            } else {
                r.model.gamma
            };
            format!("{}|{gamma:e}|{:?}|{}", r.group, r.model.mechanism, r.seed)
        })
        .collect();

    // ---------------------------------------------------------------- baseline and locate
    let mut sims: BTreeMap<String, Simulated> = BTreeMap::new();
    let mut spread: BTreeMap<Key, (f64, f64, f64)> = BTreeMap::new(); // mean, sd, seed-1 value
    let mut not_reproduced: Vec<String> = Vec::new();
    let mut dropped: std::collections::BTreeSet<String> = std::collections::BTreeSet::new();
    for (gi, g) in groups.iter().enumerate() {
        let measured: std::collections::BTreeSet<(Observable, usize)> = (0..rep_n)
            .flat_map(|s| values[gi * rep_n + s].keys().copied())
            .collect();
        for (obs, j) in measured {
            let vals: Vec<f64> = (0..rep_n)
                .filter_map(|s| values[gi * rep_n + s].get(&(obs, j)).copied())
                .collect();
            if vals.len() < 2 {
                continue;
            }
            let m = vals.iter().sum::<f64>() / vals.len() as f64;
            let sd = (vals.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (vals.len() - 1) as f64)
                .sqrt();
            spread.insert((gi, obs, j), (m, sd, vals[0]));
        }
        for id in &g.observations {
            let ob = model::observation(rec, id);
            if let Some(c) = &ob.curve {
                let curves: Vec<Vec<f64>> = (0..rep_n)
                    .filter_map(|s| {
                        let v = &values[gi * rep_n + s];
                        (0..c.x.len())
                            .map(|j| v.get(&(ob.observable, j)).copied())
                            .collect::<Option<Vec<f64>>>()
                    })
                    .collect();
                if curves.len() < 2 {
                    bail!(
                        "observation `{id}`: the calibrated model gives no {} in {} of {} \
                         replicates; it cannot be compared",
                        ob.observable.name(),
                        rep_n - curves.len(),
                        rep_n
                    );
                }
                sims.insert(id.clone(), Simulated::Curve(curves));
                continue;
            }
            let vals: Vec<f64> = (0..rep_n)
                .filter_map(|s| values[gi * rep_n + s].get(&(ob.observable, 0)).copied())
                .collect();
            if vals.len() < 2 {
                // The model cannot make this measurement (e.g. the funnel arches and no pile
                // forms): left out of the fit, reported, and never "nothing missing".
                not_reproduced.push(format!(
                    "`{id}` ({}, {}): the calibrated model gives none in {} of {} replicates",
                    ob.observable.name(),
                    residuals::conditions_in_words(&g.conditions),
                    rep_n - vals.len(),
                    rep_n
                ));
                dropped.insert(id.clone());
                continue;
            }
            sims.insert(id.clone(), Simulated::Scalar(vals));
        }
    }
    if dropped.len() == rec.observations.len() {
        bail!(
            "the calibrated model reproduces none of the recorded measurements: {}",
            not_reproduced.join("; ")
        );
    }
    let mut kept = rec.clone();
    kept.observations.retain(|x| !dropped.contains(&x.id));
    let analysis = residuals::analyse(&kept, &sims, &residuals::Options::default())?;
    let pattern = residuals::describe(&analysis);

    // ---------------------------------------------------------------- surfaces
    let n_rep = o.replicates as f64;
    let mut obs: Vec<Obs> = Vec::new();
    for (gi, g) in groups.iter().enumerate() {
        for id in g.observations.iter().filter(|id| !dropped.contains(*id)) {
            let ob = model::observation(rec, id);
            // A scalar is one point; a curve is one point per recorded x.
            let points: Vec<(usize, String, f64, f64)> = match &ob.curve {
                Some(c) => (0..c.x.len())
                    .map(|j| {
                        (
                            j,
                            format!("{id}@x={:e}", c.x[j]),
                            c.y[j],
                            c.uncertainty_at(j),
                        )
                    })
                    .collect(),
                None => vec![(
                    0,
                    id.clone(),
                    ob.value.unwrap_or(f64::NAN),
                    ob.uncertainty.unwrap_or(0.0),
                )],
            };
            for (j, pid, recorded, u) in points {
                let (_, sd, _) = spread[&(gi, ob.observable, j)];
                // The recording's uncertainty, one realisation's spread and the replicate
                // mean's, and the response surface's own error: a design point is one run,
                // shifted by the baseline's seed-1 offset, so its error is the difference of
                // two realisations, 2s² when they are uncorrelated (common random numbers only
                // make it smaller).
                obs.push(Obs {
                    id: pid,
                    key: (gi, ob.observable, j),
                    recorded,
                    sigma: (u * u + sd * sd * (3.0 + 1.0 / n_rep)).sqrt(),
                    gamma_set: g.gamma_is_set(),
                });
            }
        }
    }
    let design_value = |pi: usize, key: &Key| -> Option<f64> {
        values[first_design_run + pi * groups.len() + key.0]
            .get(&(key.1, key.2))
            .copied()
    };
    // Response surfaces. γ only: [1, ℓ, ℓ²] through its 3 points. A candidate: the γ-only
    // surface plus [θ, θ², θℓ] fitted to what its points add, so that the families are nested
    // (θ = off is exactly the γ-only model, and Δχ² ≥ 0).
    let fit_surface = |family: Option<Mechanism>,
                       null: Option<&Surface>,
                       jitter: Option<Jitter>|
     -> Result<(Surface, BTreeMap<Observable, f64>)> {
        let mut jitter = jitter;
        let idx: Vec<usize> = points
            .iter()
            .enumerate()
            .filter(|(_, p)| p.0 == family)
            .map(|(i, _)| i)
            .collect();
        let mut coef = BTreeMap::new();
        // Per observable: Σ (residual / assumed error)² and the residual degrees of freedom of
        // the candidate's points with the mechanism on (a θ = off point adds nothing to the θ
        // terms).
        let mut scatter: BTreeMap<Observable, (f64, usize)> = BTreeMap::new();
        let crn = family.is_none_or(|m| m.keeps_particles());
        for &key in spread.keys() {
            let (mean, sd, seed1) = spread[&key];
            let mut rows = Vec::new();
            let mut ys = Vec::new();
            let mut errs = Vec::new();
            let mut ons = Vec::new();
            // One draw per observation for a candidate that keeps the particles: its points
            // share seed 1, so their errors against the baseline's seed-1 runs are one
            // realisation's, common to all of them (independent draws would let the
            // surface average out an error it cannot).
            let common = match (&mut jitter, family) {
                (Some((j, _)), Some(_)) if crn => j(),
                _ => 0.0,
            };
            for &pi in &idx {
                let (_, t, l) = points[pi];
                if let Some(v) = design_value(pi, &key) {
                    rows.push(basis(t, l));
                    // Common random numbers: where the family draws the same particles for a
                    // seed, shift onto the replicate mean at the baseline; the point's error is
                    // then the difference of two realisations, √2·s. A family that draws other
                    // particles (a fines tail resamples every diameter) is one independent
                    // realisation per point (seeds 101, …), error s, and is not shifted: the
                    // baseline's seed-1 offset would only add its own error to every point.
                    // With `jitter`, a surrogate bootstrap replicate: the point's error drawn
                    // as that, times the family's measured scatter factor, times N(0, 1) —
                    // the common draw where the points share their particles, and none at
                    // θ = off, which is the γ-only run itself.
                    let (shift, err) = if crn {
                        (mean - seed1, std::f64::consts::SQRT_2 * sd)
                    } else {
                        (0.0, sd)
                    };
                    let on = family.is_some_and(|m| t != m.entry().parameters[0].off);
                    let e = match &mut jitter {
                        None => 0.0,
                        Some(_) if family.is_some() && !on => 0.0,
                        Some((_, factor)) if family.is_some() && crn => {
                            err * factor.get(&key.1).copied().unwrap_or(1.0) * common
                        }
                        Some((j, factor)) => err * factor.get(&key.1).copied().unwrap_or(1.0) * j(),
                    };
                    let y = v + shift + e;
                    ys.push(match null {
                        Some(n) => y - n.eval(&key, 0.0, l),
                        None => y,
                    });
                    errs.push(err);
                    ons.push(on);
                }
            }
            let used: Vec<usize> = if null.is_some() {
                vec![1, 3, 5]
            } else {
                vec![0, 2, 4]
            };
            if rows.len() < used.len() {
                bail!(
                    "{}: too few design runs gave {} for group {} (e.g. no pile formed)",
                    family.map(|m| m.name()).unwrap_or("gamma only"),
                    key.1.name(),
                    key.0
                );
            }
            let mut c = lstsq(&rows, &ys, &used);
            if null.is_some() {
                let on: Vec<usize> = (0..rows.len()).filter(|&i| ons[i]).collect();
                if on.len() > used.len() {
                    let e = scatter.entry(key.1).or_insert((0.0, 0));
                    for &i in &on {
                        let fit: f64 = used.iter().map(|&u| rows[i][u] * c[u]).sum();
                        if errs[i] > 0.0 {
                            e.0 += ((ys[i] - fit) / errs[i]).powi(2);
                        }
                    }
                    e.1 += on.len() - used.len();
                }
            }
            if let Some(n) = null {
                for (ci, ni) in c.iter_mut().zip(&n.coef[&key]) {
                    *ci += ni;
                }
            }
            coef.insert(key, c);
        }
        // The scatter factor: the design points' RMS standardised residual about the surface,
        // never below 1 (the assumed error is a floor: it holds when the mechanism leaves the
        // run-to-run spread as the baseline's).
        let factor = scatter
            .into_iter()
            .filter(|(_, (_, dof))| *dof > 0)
            .map(|(o, (ss, dof))| (o, (ss / dof as f64).sqrt().max(1.0)))
            .collect();
        Ok((
            Surface {
                coef,
                theta: family.map(|m| {
                    let p = &m.entry().parameters[0];
                    (p.off.min(p.min), p.max)
                }),
            },
            factor,
        ))
    };
    let (null_surface, _) = fit_surface(None, None, None)?;
    // The baseline's misfit with the same σ as every fit (the γ-only surface at ℓ = 0 is the
    // replicate mean).
    let chi2_before = chi2(&obs, &null_surface, 0.0, 0.0, None);
    let nobs = obs.len();
    let fit_family = |fam: Option<Mechanism>, s: &Surface| -> CandidateReport {
        // γ is a parameter only where some observation leaves it free (not a setting).
        let gamma_free = obs.iter().any(|ob| !ob.gamma_set);
        let k = usize::from(fam.is_some()) + usize::from(gamma_free);
        let (c, t, l) = minimise(&obs, s, None);
        let dof = nobs.saturating_sub(k).max(1);
        let scale = (c / dof as f64).max(1.0);
        let ((tlo, thi), (llo, lhi)) = intervals(&obs, s, c, scale);
        // Held out: each group predicted by a fit without it.
        let mut z2 = 0.0;
        let mut nz = 0usize;
        for gi in 0..groups.len() {
            let (_, tt, ll) = minimise(&obs, s, Some(gi));
            for ob in obs.iter().filter(|ob| ob.key.0 == gi) {
                let l2 = if ob.gamma_set { 0.0 } else { ll };
                z2 += ((ob.recorded - s.eval(&ob.key, tt, l2)) / ob.sigma).powi(2);
                nz += 1;
            }
        }
        let mut parameters = BTreeMap::new();
        if gamma_free {
            parameters.insert(
                "surface_energy".to_string(),
                Fitted {
                    value: o.gamma * l.exp(),
                    lo: o.gamma * llo.exp(),
                    hi: o.gamma * lhi.exp(),
                    unit: "J/m^2".into(),
                },
            );
        }
        if let Some(m) = fam {
            let p = &m.entry().parameters[0];
            parameters.insert(
                p.name.to_string(),
                Fitted {
                    value: t,
                    lo: tlo,
                    hi: thi,
                    unit: p.unit.into(),
                },
            );
        }
        CandidateReport {
            name: fam
                .map(|m| m.name().to_string())
                .unwrap_or("gamma_only".into()),
            misfit_before: chi2_before,
            misfit_after: c,
            delta_chi2: 0.0,
            heldout_error: (z2 / nz.max(1) as f64).sqrt(),
            criterion: c + 2.0 * k as f64,
            bic: c + k as f64 * (nobs as f64).ln(),
            parameters,
            acceptable: residuals::wilson_hilferty(c, dof) <= 3.09,
            failed_design_runs: Vec::new(),
            untested_conditions: Vec::new(),
            design_scatter: BTreeMap::new(),
        }
    };
    let mut gamma_only = fit_family(None, &null_surface);
    let mut cand_surfaces = Vec::new();
    let mut factors = Vec::new();
    let mut reports = Vec::new();
    for &m in &candidates {
        let (s, factor) = fit_surface(Some(m), Some(&null_surface), None)?;
        let mut r = fit_family(Some(m), &s);
        r.design_scatter = factor
            .iter()
            .map(|(o, f)| (o.name().to_string(), *f))
            .collect();
        factors.push(factor);
        r.delta_chi2 = gamma_only.misfit_after - r.misfit_after;
        let p = &m.entry().parameters[0];
        for (gi, g) in groups.iter().enumerate() {
            let mut on_ok = 0;
            for (pi, &(fam, t, l)) in points.iter().enumerate() {
                if fam != Some(m) {
                    continue;
                }
                let ok = results[first_design_run + pi * groups.len() + gi].is_some();
                if !ok {
                    let gamma = if g.gamma_is_set() {
                        String::new()
                    } else {
                        format!("γ = {:.3e} J/m², ", o.gamma * l.exp())
                    };
                    let line = format!(
                        "{} = {t}, {gamma}{}",
                        p.name,
                        residuals::conditions_in_words(&g.conditions)
                    );
                    if !r.failed_design_runs.contains(&line) {
                        r.failed_design_runs.push(line);
                    }
                } else if t != p.off {
                    on_ok += 1;
                }
            }
            if on_ok == 0 {
                r.untested_conditions
                    .push(residuals::conditions_in_words(&g.conditions));
            }
        }
        reports.push(r);
        cand_surfaces.push((m, s));
    }
    gamma_only.delta_chi2 = 0.0;

    // ---------------------------------------------------------------- threshold (bootstrap)
    let (_, _, l0) = minimise(&obs, &null_surface, None);
    let mut gauss = super::normal_stream(20261215);
    let mut maxima = Vec::new();
    let boots = 400;
    for _ in 0..boots {
        let fake: Vec<Obs> = obs
            .iter()
            .map(|ob| Obs {
                id: ob.id.clone(),
                key: ob.key,
                recorded: null_surface.eval(&ob.key, 0.0, if ob.gamma_set { 0.0 } else { l0 })
                    + ob.sigma * gauss(),
                sigma: ob.sigma,
                gamma_set: ob.gamma_set,
            })
            .collect();
        let c0 = minimise(&fake, &null_surface, None).0;
        let best = cand_surfaces
            .iter()
            .map(|(_, s)| c0 - minimise(&fake, s, None).0)
            .fold(0.0, f64::max);
        maxima.push(best);
    }
    maxima.sort_by(f64::total_cmp);
    let threshold = maxima[(0.99 * (boots - 1) as f64).round() as usize].max(1.0);

    // ---------------------------------------------------------------- surrogate error
    // The response surfaces rest on one run per design point, so the fitted values carry the
    // surfaces' own error besides the recordings'. Surrogate bootstrap: refit every surface
    // with the design values moved by their error (see `fit_surface` and the module doc),
    // re-minimise on the recordings,
    // and widen each interval by the 16th–84th percentile spread of the refitted optimum
    // (half-widths added in quadrature, clipped to the design box).
    let mut normal = super::normal_stream(20261216);
    let n_sur = 200;
    let mut optima: Vec<Vec<(f64, f64)>> = vec![Vec::new(); candidates.len() + 1];
    for _ in 0..n_sur {
        let none = BTreeMap::new();
        let (null_b, _) = fit_surface(None, None, Some((&mut normal, &none)))?;
        let (_, _, l) = minimise(&obs, &null_b, None);
        optima[0].push((0.0, l));
        for (ci, &m) in candidates.iter().enumerate() {
            let (s_b, _) = fit_surface(Some(m), Some(&null_b), Some((&mut normal, &factors[ci])))?;
            let (_, t, l) = minimise(&obs, &s_b, None);
            optima[ci + 1].push((t, l));
        }
    }
    let widen = |r: &mut CandidateReport, fam: Option<Mechanism>, opt: &[(f64, f64)]| {
        let pct = |mut v: Vec<f64>, q: f64| {
            v.sort_by(f64::total_cmp);
            v[(q * (v.len() - 1) as f64).round() as usize]
        };
        let mut apply = |name: &str, vals: Vec<f64>, to: &dyn Fn(f64) -> f64, box_: (f64, f64)| {
            let Some(f) = r.parameters.get_mut(name) else {
                return;
            };
            let (p16, p84) = (pct(vals.clone(), 0.16), pct(vals, 0.84));
            let (v, lo, hi) = (to(f.value), to(f.lo), to(f.hi));
            let wl = ((v - lo).powi(2) + (v - p16).max(0.0).powi(2)).sqrt();
            let wh = ((hi - v).powi(2) + (p84 - v).max(0.0).powi(2)).sqrt();
            let from = |x: f64| {
                if name == "surface_energy" {
                    o.gamma * x.exp()
                } else {
                    x
                }
            };
            f.lo = from((v - wl).max(box_.0));
            f.hi = from((v + wh).min(box_.1));
        };
        apply(
            "surface_energy",
            opt.iter().map(|x| x.1).collect(),
            &|g: f64| (g / o.gamma).ln(),
            (-ELL, ELL),
        );
        if let Some(m) = fam {
            let p = &m.entry().parameters[0];
            apply(
                p.name,
                opt.iter().map(|x| x.0).collect(),
                &|t: f64| t,
                (p.off.min(p.min), p.max),
            );
        }
    };
    widen(&mut gamma_only, None, &optima[0]);
    for r in reports.iter_mut() {
        let ci = candidates.iter().position(|m| m.name() == r.name).unwrap();
        widen(r, Some(candidates[ci]), &optima[ci + 1]);
    }

    // ---------------------------------------------------------------- decide
    reports.sort_by(|a, b| a.criterion.total_cmp(&b.criterion));
    let above: Vec<&CandidateReport> = reports
        .iter()
        .filter(|r| r.delta_chi2 > threshold)
        .collect();
    let mut summary = Vec::new();
    let (verdict, mechanism, parameters, separating) = match above.first() {
        Some(best) if best.acceptable => {
            let rivals: Vec<&&CandidateReport> = above[1..]
                .iter()
                .filter(|r| r.acceptable && r.criterion - best.criterion < 2.0)
                .collect();
            let sep = rivals.first().map(|rival| {
                separating_measurement(rec, &groups, &spread, &cand_surfaces, best, rival, o.gamma)
            });
            if let Some(r) = rivals.first() {
                summary.push(format!(
                    "{} and {} explain the recordings equally (AIC {:.1} vs {:.1}).",
                    best.name, r.name, best.criterion, r.criterion
                ));
            }
            summary.push(format!(
                "Found: {} (Δχ² = {:.1} against the γ-only refit, threshold {:.1} from the \
                 simulation's own noise); χ² {:.1} → {:.1} for {} observations.",
                best.name, best.delta_chi2, threshold, chi2_before, best.misfit_after, nobs
            ));
            (
                "found",
                Some(best.name.clone()),
                best.parameters.clone(),
                sep,
            )
        }
        _ if gamma_only.acceptable && not_reproduced.is_empty() => {
            summary.push(format!(
                "No missing physics detected: the old physics with γ refitted fits (χ² {:.1} for \
                 {} observations), and no candidate improves it by more than the threshold {:.1}.",
                gamma_only.misfit_after, nobs, threshold
            ));
            ("nothing_missing", None, gamma_only.parameters.clone(), None)
        }
        _ => {
            summary.push(format!(
                "The mismatch is not explained by any candidate: the γ-only refit leaves χ² {:.1} \
                 for {} observations{}.",
                gamma_only.misfit_after,
                nobs,
                match reports.first() {
                    Some(b) => format!(
                        ", and the best candidate, {}, reaches χ² {:.1} (Δχ² {:.1}, threshold {:.1}){}",
                        b.name,
                        b.misfit_after,
                        b.delta_chi2,
                        threshold,
                        if b.acceptable { "" } else { ", still not an acceptable fit" }
                    ),
                    None => String::new(),
                }
            ));
            ("not_explained", None, BTreeMap::new(), None)
        }
    };
    if let Some(s) = &separating {
        summary.push(s.clone());
    }
    if !not_reproduced.is_empty() {
        summary.push(format!(
            "Left out of the fit, because the model cannot make the measurement at all (itself \
             a mismatch, so the verdict is never `nothing_missing`): {}.",
            not_reproduced.join("; ")
        ));
    }
    for r in &reports {
        if !r.untested_conditions.is_empty() {
            summary.push(format!(
                "{} is not tested at {}: every run there with the mechanism on failed (see the \
                 failed design runs below), so its model there is the γ-only one.",
                r.name,
                r.untested_conditions.join("; ")
            ));
        }
    }
    let report = Report {
        verdict: verdict.into(),
        mechanism,
        parameters,
        candidates: reports,
        gamma_only,
        threshold_delta_chi2: threshold,
        observations: nobs,
        pattern,
        summary,
        separating_measurement: separating,
        not_reproduced,
        simulations: unique.len(),
        calibrated_gamma: o.gamma,
        replicates: o.replicates,
    };
    write_report(&report, &obs, &null_surface, &cand_surfaces, out)?;
    Ok(report)
}

/// The observable and condition where two fitted candidates differ most, in units of the
/// simulation's replicate spread.
fn separating_measurement(
    rec: &Recordings,
    groups: &[Group],
    spread: &BTreeMap<Key, (f64, f64, f64)>,
    surfaces: &[(Mechanism, Surface)],
    a: &CandidateReport,
    b: &CandidateReport,
    g0: f64,
) -> String {
    let get = |r: &CandidateReport| {
        let (m, s) = surfaces.iter().find(|(m, _)| m.name() == r.name).unwrap();
        let p = m.entry().parameters[0].name;
        let t = r.parameters[p].value;
        let g = r.parameters.get("surface_energy").map_or(g0, |f| f.value);
        (s, t, g)
    };
    let (sa, ta, ga) = get(a);
    let (sb, tb, gb) = get(b);
    let mut best: Option<(f64, String)> = None;
    for (&(gi, obs, j), &(_, sd, _)) in spread {
        let floor = super::conceal::noise(obs);
        let s = sd.max(floor);
        let set = groups[gi].gamma_is_set();
        let la = if set { 0.0 } else { (ga / g0).ln() };
        let lb = if set { 0.0 } else { (gb / g0).ln() };
        let ya = sa.eval(&(gi, obs, j), ta, la);
        let yb = sb.eval(&(gi, obs, j), tb, lb);
        let d = (ya - yb).abs() / s;
        if best.as_ref().is_none_or(|(x, _)| d > *x) {
            best = Some((
                d,
                format!(
                    "To separate {} from {}: measure {} at {} ({} predicts {ya:.4}, {} {yb:.4}; \
                     {d:.1} simulation spreads apart).",
                    a.name,
                    b.name,
                    match model::curve_x(rec, &groups[gi]).ok().flatten() {
                        Some(x) if obs.is_curve() =>
                            format!("{} at x = {:.3e} m", obs.name(), x[j]),
                        _ => obs.name().to_string(),
                    },
                    residuals::conditions_in_words(&groups[gi].conditions),
                    a.name,
                    b.name
                ),
            ));
        }
    }
    best.map(|b| b.1).unwrap_or_default()
}

fn write_report(
    r: &Report,
    obs: &[Obs],
    null: &Surface,
    cands: &[(Mechanism, Surface)],
    out: &Path,
) -> Result<()> {
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("report.json"), serde_json::to_vec_pretty(r)?)?;
    let mut md = String::new();
    md.push_str("# Discovery report\n\n");
    for s in &r.summary {
        md.push_str(&format!("{s}\n\n"));
    }
    md.push_str(&format!(
        "Verdict: **{}**. {} observations; calibrated γ = {:.3e} J/m²; {} replicate seeds; {} simulations.\n\n## Where the baseline misses\n\n",
        r.verdict, r.observations, r.calibrated_gamma, r.replicates, r.simulations
    ));
    for p in &r.pattern {
        md.push_str(&format!("- {p}\n"));
    }
    md.push_str("\n## Candidates, ranked by AIC\n\n| candidate | fitted values (interval) | χ² before | χ² after | Δχ² | held-out RMS z | AIC | BIC | acceptable |\n|---|---|---|---|---|---|---|---|---|\n");
    for c in r.candidates.iter().chain(std::iter::once(&r.gamma_only)) {
        let vals: Vec<String> = c
            .parameters
            .iter()
            .map(|(k, f)| {
                format!(
                    "{k} = {:.3e} [{:.3e}, {:.3e}] {}",
                    f.value, f.lo, f.hi, f.unit
                )
            })
            .collect();
        md.push_str(&format!(
            "| {} | {} | {:.1} | {:.1} | {:.1} | {:.2} | {:.1} | {:.1} | {} |\n",
            c.name,
            vals.join("; "),
            c.misfit_before,
            c.misfit_after,
            c.delta_chi2,
            c.heldout_error,
            c.criterion,
            c.bic,
            if c.acceptable { "yes" } else { "no" }
        ));
    }
    md.push_str(&format!(
        "\nThreshold on Δχ²: {:.2} (99th percentile of the largest Δχ² over candidates in 400 data sets drawn from the γ-only fit).\n",
        r.threshold_delta_chi2
    ));
    let failed: Vec<&CandidateReport> = r
        .candidates
        .iter()
        .filter(|c| !c.failed_design_runs.is_empty())
        .collect();
    if !failed.is_empty() {
        md.push_str("\n## Design runs that failed\n\n");
        for c in failed {
            for f in &c.failed_design_runs {
                md.push_str(&format!("- {}: {f}\n", c.name));
            }
        }
    }
    std::fs::write(out.join("report.md"), md)?;
    // The figure: recordings, baseline and the best model, per observation in units of σ.
    let best = r
        .mechanism
        .as_ref()
        .and_then(|n| cands.iter().find(|(m, _)| m.name() == n));
    let pred = |s: &Surface, c: &CandidateReport, mech: Option<Mechanism>, ob: &Obs| {
        let t = mech
            .map(|m| c.parameters[m.entry().parameters[0].name].value)
            .unwrap_or(0.0);
        let g = c
            .parameters
            .get("surface_energy")
            .map_or(r.calibrated_gamma, |f| f.value);
        let l = if ob.gamma_set {
            0.0
        } else {
            (g / r.calibrated_gamma).ln()
        };
        s.eval(&ob.key, t, l)
    };
    let mut rows = Vec::new();
    for ob in obs {
        let base = null.eval(&ob.key, 0.0, 0.0);
        let improved = match best {
            Some((m, s)) => {
                let c = r.candidates.iter().find(|c| c.name == m.name()).unwrap();
                pred(s, c, Some(*m), ob)
            }
            None => pred(null, &r.gamma_only, None, ob),
        };
        rows.push((
            ob.id.clone(),
            (base - ob.recorded) / ob.sigma,
            (improved - ob.recorded) / ob.sigma,
        ));
    }
    super::plot::discovery_svg(
        &out.join("fit.svg"),
        &rows,
        &format!(
            "recordings (0 ± 1) vs baseline and {} — verdict {}",
            r.mechanism.as_deref().unwrap_or("γ-only refit"),
            r.verdict
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn least_squares_recovers_an_exact_quadratic_surface() {
        let truth = [0.3, -1.2, 0.5, 2.0, -0.7, 0.25];
        let mut rows = Vec::new();
        let mut y = Vec::new();
        for t in [0.0, 0.15, 0.3] {
            for l in [-ELL, 0.0, ELL] {
                let b = basis(t, l);
                y.push(b.iter().zip(&truth).map(|(x, c)| x * c).sum());
                rows.push(b);
            }
        }
        let c = lstsq(&rows, &y, &[0, 1, 2, 3, 4, 5]);
        for (a, b) in c.iter().zip(&truth) {
            assert!((a - b).abs() < 1e-9, "{c:?}");
        }
        // Only the γ terms: the θ columns stay zero.
        let c = lstsq(&rows[..3], &y[..3], &[0, 2, 4]);
        assert_eq!((c[1], c[3], c[5]), (0.0, 0.0, 0.0));
    }

    #[test]
    fn the_grid_minimum_and_interval_of_a_known_chi2() {
        // One observation y = θ recorded at 0.1 with σ = 0.0101: minimum at θ = 0.1, and
        // χ² ≤ 1 for |θ − 0.1| ≤ 0.0101, i.e. the grid points 0.09 … 0.11 (step 0.005).
        let key = (0usize, Observable::AreaRatio, 0usize);
        let mut coef = BTreeMap::new();
        coef.insert(key, [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        let s = Surface {
            coef,
            theta: Some((0.0, 0.3)),
        };
        let obs = vec![Obs {
            id: "a".into(),
            key,
            recorded: 0.1,
            sigma: 0.0101,
            gamma_set: true,
        }];
        let (c, t, _) = minimise(&obs, &s, None);
        assert!(c < 1e-20 && (t - 0.1).abs() < 1e-12);
        let ((lo, hi), _) = intervals(&obs, &s, c, 1.0);
        assert!(
            (lo - 0.09).abs() < 1e-9 && (hi - 0.11).abs() < 1e-9,
            "{lo} {hi}"
        );
    }
}
