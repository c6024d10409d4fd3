//! Standardised residuals between recordings and replicate simulations, and the pattern they
//! form, in numbers and in words. Pure functions: nothing here runs a simulation.
//!
//! **The residual.** For a recording `y ± u` and `n` replicate simulations (seeds) with mean `m`
//! and sample standard deviation `s`,
//!
//! ```text
//! r = y − m,        σ² = u² + s²·(1 + 1/n),        z = r / σ
//! ```
//!
//! A recording is *one* realisation (one pile, one raked bed), so its scatter about the model's
//! expectation is that of one realisation, which the simulation estimates by `s`; `u` is the
//! measurement error on top of it. The simulated mean carries its own standard error `s/√n`.
//! Under "the model is right" the three are independent and `z` has unit variance; `s²(1 + 1/n)`
//! is that exact variance (the brief's `u² + s²` is its `n → ∞` limit; with 3 replicates the
//! difference is 15 % in σ, and leaving it out would flag a correct model too often). With one
//! replicate `s` is unknown: `s = 0` is used, the residual says `spread_known: false` and
//! [`describe`] says so. A sample `s` from few replicates is itself uncertain (with 3 replicates
//! z follows roughly a t distribution with 2 degrees of freedom, whose |t| > 3 is 10 %, not
//! 0.3 %); [`Options::pool_spread`] pools `s` over the conditions of one observable
//! (`s_p² = Σ(n_i − 1)s_i² / Σ(n_i − 1)`) where the spread can be taken as the same.
//!
//! **Flags.** A scalar is flagged when `|z| > threshold` (default 3). A curve is flagged on its
//! whole-curve statistic: `χ² = Σ z_i²` over its `N` points, `χ²/N`, turned into an equivalent
//! normal deviate by the Wilson–Hilferty transform
//! `z_χ = ((χ²/N)^{1/3} − (1 − 2/(9N))) / sqrt(2/(9N))` and flagged when `z_χ > threshold`;
//! flagging a curve on its worst point would flag most correct 100-point curves. The points are
//! treated as independent; neighbouring points of a real curve are correlated (a balance mass is
//! cumulative), so `χ²` overstates the evidence for a smooth offset, never understates it.
//!
//! **Where a curve's residuals concentrate.** The contiguous window of points that maximises
//! `Σ (z_i² − 1)`: each point adds its misfit in excess of the 1 a correct model gives on average,
//! so the window grows over misfitting points and stops where the curve agrees again
//! (Kadane's maximum-sum subarray; the shortest such window on ties). Reported with its x
//! interval, its share of `Σ z²`, its mean z and `χ²/N` inside it; none when no point has |z| > 1.
//!
//! **Trends.** The residual `r = y − m` (in the observable's unit, weights `1/σ²`) is regressed
//! on particle size (the diameter, or the middle of the sieve range), blade speed, gap and
//! log₁₀ γ. Each factor is regressed *within* groups of observations whose other conditions are
//! equal (a separate intercept per group, one common slope), so that the paper's 2 × 2 speed–gap
//! grid and its size series, both measured as `area_ratio`, do not confound each other. A slope
//! is given only when the factor takes at least [`Options::min_distinct`] distinct values
//! (default 3): two levels give a difference, not a trend. Its standard error is the
//! known-variance one, `1/sqrt(Σ w (x − x̄_g)²)`, scaled up by the Birge ratio
//! `sqrt(χ²_fit/dof)` when the points scatter about the line more than their σ say (never
//! scaled down); `t = slope / se`. Curves are left out of the trends (their points are
//! correlated; their whole-curve statistic and window describe them).
//!
//! **Total misfit**: `Σ z²` over every scalar and every curve point, and `χ²/dof` with dof the
//! number of terms (nothing fitted here).

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use super::recordings::{Conditions, Observable, Observation, Recordings};

/// What the simulation gave for one observation: one entry per replicate (seed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Simulated {
    /// Replicate values of a scalar observable, in its unit.
    Scalar(Vec<f64>),
    /// Replicate curves, each sampled on the recording's x (see [`Simulated::curves_onto`]).
    Curve(Vec<Vec<f64>>),
}

/// A simulated curve on its own grid (x strictly increasing).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampledCurve {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

impl Simulated {
    /// Replicate curves on their own grids, each interpolated linearly onto `x` (the recording's
    /// abscissae; see [`interpolate`]).
    pub fn curves_onto(x: &[f64], curves: &[SampledCurve]) -> Result<Simulated, ResidualError> {
        Ok(Simulated::Curve(
            curves
                .iter()
                .map(|c| interpolate(c, x))
                .collect::<Result<_, _>>()?,
        ))
    }
}

/// Linear interpolation of `curve` at `x`. Every `x` must lie within the curve's x range (up to
/// 1e-9 of its length): a simulated curve that does not cover the recording is an error, not
/// extrapolated.
pub fn interpolate(curve: &SampledCurve, x: &[f64]) -> Result<Vec<f64>, ResidualError> {
    let (cx, cy) = (&curve.x, &curve.y);
    let bad = |m: String| Err(ResidualError::Interpolation(m));
    if cx.len() < 2 || cx.len() != cy.len() {
        return bad(format!(
            "a simulated curve needs at least 2 points and one y per x (has {} x, {} y)",
            cx.len(),
            cy.len()
        ));
    }
    if cx.iter().chain(cy).any(|v| !v.is_finite()) || cx.windows(2).any(|w| !(w[1] > w[0])) {
        return bad("a simulated curve needs finite values and strictly increasing x".into());
    }
    let (lo, hi) = (cx[0], cx[cx.len() - 1]);
    let tol = 1e-9 * (hi - lo);
    x.iter()
        .map(|&xi| {
            if !(xi >= lo - tol && xi <= hi + tol) {
                return Err(ResidualError::Interpolation(format!(
                    "x = {xi} lies outside the simulated curve's range [{lo}, {hi}]"
                )));
            }
            // First grid point above xi, kept inside 1..len-1 so that [k-1, k] brackets xi.
            let k = cx.partition_point(|&c| c <= xi).clamp(1, cx.len() - 1);
            let f = (xi - cx[k - 1]) / (cx[k] - cx[k - 1]);
            Ok(cy[k - 1] + f * (cy[k] - cy[k - 1]))
        })
        .collect()
}

/// Choices of the analysis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Options {
    /// |z| above which a scalar is flagged, and `z_χ` above which a curve is (default: `3.0`).
    pub threshold: f64,
    /// Least number of distinct values of a factor for a trend (default: `3`).
    pub min_distinct: usize,
    /// |t| from which [`describe`] calls a trend a rise or a fall (default: `2.0`).
    pub trend_t: f64,
    /// Pool the simulation's spread over the scalar observations of one observable
    /// (default: `false`; module doc).
    pub pool_spread: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            threshold: 3.0,
            min_distinct: 3,
            trend_t: 2.0,
            pool_spread: false,
        }
    }
}

/// The residual of one observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Residual {
    pub id: String,
    pub observable: Observable,
    pub conditions: Conditions,
    /// Number of replicate simulations.
    pub replicates: usize,
    /// Whether the simulation's spread `s` is known (≥ 2 replicates, or pooled).
    pub spread_known: bool,
    pub detail: Detail,
}

/// Scalar or curve residual.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Detail {
    Scalar(ScalarResidual),
    /// Boxed: a curve's residual holds its points and is far larger than a scalar's.
    Curve(Box<CurveResidual>),
}

/// The residual of a scalar observation (units: the observable's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScalarResidual {
    /// Recorded value `y` and its uncertainty `u`.
    pub recorded: f64,
    pub uncertainty: f64,
    /// Mean `m`, sample standard deviation `s` (0 when unknown) and standard error `s/√n` of the
    /// replicates.
    pub sim_mean: f64,
    pub sim_std: f64,
    pub sim_sem: f64,
    /// `r = y − m`, `σ = sqrt(u² + s²(1 + 1/n))`, `z = r/σ`.
    pub residual: f64,
    pub sigma: f64,
    pub z: f64,
    /// `|z| > threshold`.
    pub flagged: bool,
}

/// The residual of a curve, point by point and as a whole.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveResidual {
    /// The recording's abscissae, values and uncertainties.
    pub x: Vec<f64>,
    pub recorded: Vec<f64>,
    pub uncertainty: Vec<f64>,
    /// Replicate mean and sample standard deviation (0 when unknown) per point.
    pub sim_mean: Vec<f64>,
    pub sim_std: Vec<f64>,
    /// Per point: `r`, `σ`, `z` as for a scalar.
    pub residual: Vec<f64>,
    pub sigma: Vec<f64>,
    pub z: Vec<f64>,
    /// `Σ z²`, its `N` points, `χ²/N` and the Wilson–Hilferty deviate `z_χ`.
    pub chi2: f64,
    pub points: usize,
    pub chi2_per_dof: f64,
    pub z_equivalent: f64,
    /// `z_χ > threshold`.
    pub flagged: bool,
    /// Where the residuals concentrate; `None` when no point has |z| > 1.
    pub window: Option<Window>,
}

/// The contiguous stretch of a curve holding its excess misfit (module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// First and last point (inclusive) and their x.
    pub start: usize,
    pub end: usize,
    pub x_start: f64,
    pub x_end: f64,
    /// Share of the curve's `Σ z²` inside the window.
    pub share: f64,
    /// Mean z and `Σ z² / points` inside the window.
    pub mean_z: f64,
    pub chi2_per_dof: f64,
}

/// A misfit: `Σ z²` over `dof` terms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Misfit {
    pub chi2: f64,
    pub dof: usize,
    pub chi2_per_dof: f64,
    /// Wilson–Hilferty normal deviate of `chi2` with `dof` degrees of freedom.
    pub z_equivalent: f64,
}

impl Misfit {
    fn new(chi2: f64, dof: usize) -> Misfit {
        Misfit {
            chi2,
            dof,
            chi2_per_dof: if dof > 0 { chi2 / dof as f64 } else { 0.0 },
            z_equivalent: wilson_hilferty(chi2, dof),
        }
    }
}

/// A condition the residual can trend with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Factor {
    /// Diameter, or the middle of the sieve range [m].
    ParticleSize,
    /// Blade speed [m/s].
    Speed,
    /// Blade gap [m].
    Gap,
    /// log₁₀ of the surface energy in J/m² (γ > 0 only); the slope is per decade.
    SurfaceEnergy,
}

impl Factor {
    /// Every factor.
    pub const ALL: [Factor; 4] = [
        Factor::ParticleSize,
        Factor::Speed,
        Factor::Gap,
        Factor::SurfaceEnergy,
    ];

    /// The factor's value in a condition (SI; log₁₀ γ), `None` where it does not apply.
    pub fn value(self, c: &Conditions) -> Option<f64> {
        match self {
            Factor::ParticleSize => c.mean_diameter(),
            Factor::Speed => c.speed,
            Factor::Gap => c.gap,
            Factor::SurfaceEnergy => c.surface_energy.filter(|g| *g > 0.0).map(f64::log10),
        }
    }

    /// Words (singular, plural), display scale (SI → display unit) and display unit.
    fn words(self) -> (&'static str, &'static str, f64, &'static str) {
        match self {
            Factor::ParticleSize => ("particle size", "particle sizes", 1e6, "µm"),
            Factor::Speed => ("blade speed", "blade speeds", 1e3, "(mm/s)"),
            Factor::Gap => ("gap", "gaps", 1e6, "µm"),
            Factor::SurfaceEnergy => ("surface energy", "surface energies", 1.0, "decade of γ"),
        }
    }
}

/// A least-squares slope of the residual against one factor (module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trend {
    pub observable: Observable,
    pub factor: Factor,
    /// d r / d factor, in the observable's unit per SI unit of the factor (per decade for γ).
    pub slope: f64,
    /// Its standard error and `t = slope / slope_se`.
    pub slope_se: f64,
    pub t: f64,
    /// Points used, distinct factor values among them, groups of equal other conditions.
    pub points: usize,
    pub distinct: usize,
    pub groups: usize,
}

/// One observable's residuals in brief.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObservableSummary {
    pub observable: Observable,
    /// Observations, flagged ones, and scalars whose simulation is below (z > 0) or above
    /// (z < 0) the recording.
    pub observations: usize,
    pub flagged: usize,
    pub sim_below: usize,
    pub sim_above: usize,
    /// Mean z over the scalar observations (0 without scalars).
    pub mean_z: f64,
    pub misfit: Misfit,
}

/// Everything [`analyse`] finds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Analysis {
    pub options: Options,
    /// One per observation, in the recordings' order.
    pub residuals: Vec<Residual>,
    /// Per observable, in [`Observable::ALL`] order (those recorded only).
    pub observables: Vec<ObservableSummary>,
    pub trends: Vec<Trend>,
    /// Over every scalar and curve point.
    pub misfit: Misfit,
}

/// Why residuals cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ResidualError {
    #[error("observation `{id}`: no simulation was given for it")]
    MissingSimulation { id: String },
    #[error("observation `{id}`: {observable} is a {expected}, but the simulation gave a {got}")]
    WrongKind {
        id: String,
        observable: Observable,
        expected: &'static str,
        got: &'static str,
    },
    #[error("observation `{id}`: no replicate simulations")]
    NoReplicates { id: String },
    #[error("observation `{id}`: replicate {replicate} has {got} points, the recording {expected}")]
    Length {
        id: String,
        replicate: usize,
        expected: usize,
        got: usize,
    },
    #[error("observation `{id}`: replicate {replicate} is not a finite number ({value})")]
    NonFinite {
        id: String,
        replicate: usize,
        value: f64,
    },
    #[error("observation `{id}`: {message} (validate the recordings first)")]
    Recording { id: String, message: String },
    #[error("interpolating a simulated curve: {0}")]
    Interpolation(String),
}

/// Mean and sample standard deviation (`None` for one value).
fn mean_std(v: &[f64]) -> (f64, Option<f64>) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, None);
    }
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, Some(var.sqrt()))
}

/// Wilson–Hilferty normal deviate of `chi2` with `k` degrees of freedom (0 for k = 0).
pub fn wilson_hilferty(chi2: f64, k: usize) -> f64 {
    if k == 0 {
        return 0.0;
    }
    let k = k as f64;
    let a = 2.0 / (9.0 * k);
    ((chi2 / k).cbrt() - (1.0 - a)) / a.sqrt()
}

/// The window maximising `Σ (z_i² − 1)` (module doc), `None` when no point has |z| > 1.
fn concentration(x: &[f64], z: &[f64]) -> Option<Window> {
    let mut best: Option<(f64, usize, usize)> = None;
    let (mut cur, mut start) = (0.0, 0);
    for (i, zi) in z.iter().enumerate() {
        if cur <= 0.0 {
            cur = 0.0;
            start = i;
        }
        cur += zi * zi - 1.0;
        if cur > 0.0 && best.is_none_or(|(b, _, _)| cur > b) {
            best = Some((cur, start, i));
        }
    }
    let (_, s, e) = best?;
    let total: f64 = z.iter().map(|v| v * v).sum();
    let inside: f64 = z[s..=e].iter().map(|v| v * v).sum();
    let n = (e - s + 1) as f64;
    Some(Window {
        start: s,
        end: e,
        x_start: x[s],
        x_end: x[e],
        share: inside / total,
        mean_z: z[s..=e].iter().sum::<f64>() / n,
        chi2_per_dof: inside / n,
    })
}

fn check_finite(id: &str, values: &[f64]) -> Result<(), ResidualError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(replicate) => Err(ResidualError::NonFinite {
            id: id.to_string(),
            replicate,
            value: values[replicate],
        }),
        None => Ok(()),
    }
}

fn recording_error(obs: &Observation, message: &str) -> ResidualError {
    ResidualError::Recording {
        id: obs.id.clone(),
        message: message.to_string(),
    }
}

/// The residual of a scalar observation; `spread` overrides the replicates' own `s` (pooling).
fn scalar_residual(
    obs: &Observation,
    values: &[f64],
    spread: Option<f64>,
    opts: &Options,
) -> Result<Residual, ResidualError> {
    let (Some(y), Some(u)) = (obs.value, obs.uncertainty) else {
        return Err(recording_error(
            obs,
            "a scalar recording needs value and uncertainty",
        ));
    };
    if !(u > 0.0 && u.is_finite() && y.is_finite()) {
        return Err(recording_error(
            obs,
            "the recording's value or uncertainty is not valid",
        ));
    }
    if values.is_empty() {
        return Err(ResidualError::NoReplicates { id: obs.id.clone() });
    }
    check_finite(&obs.id, values)?;
    let n = values.len() as f64;
    let (m, own) = mean_std(values);
    let s = spread.or(own);
    let s0 = s.unwrap_or(0.0);
    let sigma = (u * u + s0 * s0 * (1.0 + 1.0 / n)).sqrt();
    let z = (y - m) / sigma;
    Ok(Residual {
        id: obs.id.clone(),
        observable: obs.observable,
        conditions: obs.conditions.clone(),
        replicates: values.len(),
        spread_known: s.is_some(),
        detail: Detail::Scalar(ScalarResidual {
            recorded: y,
            uncertainty: u,
            sim_mean: m,
            sim_std: s0,
            sim_sem: s0 / n.sqrt(),
            residual: y - m,
            sigma,
            z,
            flagged: z.abs() > opts.threshold,
        }),
    })
}

fn curve_residual(
    obs: &Observation,
    curves: &[Vec<f64>],
    opts: &Options,
) -> Result<Residual, ResidualError> {
    let Some(c) = &obs.curve else {
        return Err(recording_error(obs, "a curve recording needs `curve`"));
    };
    let npts = c.x.len();
    if npts == 0 || c.y.len() != npts {
        return Err(recording_error(obs, "the recorded curve is not valid"));
    }
    if curves.is_empty() {
        return Err(ResidualError::NoReplicates { id: obs.id.clone() });
    }
    for (k, sim) in curves.iter().enumerate() {
        if sim.len() != npts {
            return Err(ResidualError::Length {
                id: obs.id.clone(),
                replicate: k,
                expected: npts,
                got: sim.len(),
            });
        }
        if let Some(v) = sim.iter().find(|v| !v.is_finite()) {
            return Err(ResidualError::NonFinite {
                id: obs.id.clone(),
                replicate: k,
                value: *v,
            });
        }
    }
    let n = curves.len() as f64;
    let mut out = CurveResidual {
        x: c.x.clone(),
        recorded: c.y.clone(),
        uncertainty: Vec::with_capacity(npts),
        sim_mean: Vec::with_capacity(npts),
        sim_std: Vec::with_capacity(npts),
        residual: Vec::with_capacity(npts),
        sigma: Vec::with_capacity(npts),
        z: Vec::with_capacity(npts),
        chi2: 0.0,
        points: npts,
        chi2_per_dof: 0.0,
        z_equivalent: 0.0,
        flagged: false,
        window: None,
    };
    let mut spread_known = true;
    for i in 0..npts {
        let u = c.uncertainty_at(i);
        if !(u > 0.0 && u.is_finite()) {
            return Err(recording_error(obs, "a curve uncertainty is not > 0"));
        }
        let column: Vec<f64> = curves.iter().map(|s| s[i]).collect();
        let (m, s) = mean_std(&column);
        spread_known &= s.is_some();
        let s = s.unwrap_or(0.0);
        let sigma = (u * u + s * s * (1.0 + 1.0 / n)).sqrt();
        let r = c.y[i] - m;
        out.uncertainty.push(u);
        out.sim_mean.push(m);
        out.sim_std.push(s);
        out.residual.push(r);
        out.sigma.push(sigma);
        out.z.push(r / sigma);
    }
    out.chi2 = out.z.iter().map(|z| z * z).sum();
    out.chi2_per_dof = out.chi2 / npts as f64;
    out.z_equivalent = wilson_hilferty(out.chi2, npts);
    out.flagged = out.z_equivalent > opts.threshold;
    out.window = concentration(&out.x, &out.z);
    Ok(Residual {
        id: obs.id.clone(),
        observable: obs.observable,
        conditions: obs.conditions.clone(),
        replicates: curves.len(),
        spread_known,
        detail: Detail::Curve(Box::new(out)),
    })
}

/// The residual of one observation against its replicate simulations.
pub fn residual(
    obs: &Observation,
    sim: &Simulated,
    opts: &Options,
) -> Result<Residual, ResidualError> {
    match (obs.observable.is_curve(), sim) {
        (false, Simulated::Scalar(v)) => scalar_residual(obs, v, None, opts),
        (true, Simulated::Curve(c)) => curve_residual(obs, c, opts),
        (is_curve, _) => Err(ResidualError::WrongKind {
            id: obs.id.clone(),
            observable: obs.observable,
            expected: if is_curve { "curve" } else { "scalar" },
            got: if is_curve { "scalar" } else { "curve" },
        }),
    }
}

/// Residuals of every recording (`simulated` keyed by observation id; entries without a
/// recording are ignored), the per-observable summaries, the trends and the total misfit.
pub fn analyse(
    recordings: &Recordings,
    simulated: &BTreeMap<String, Simulated>,
    opts: &Options,
) -> Result<Analysis, ResidualError> {
    let sim_of = |o: &Observation| {
        simulated
            .get(&o.id)
            .ok_or_else(|| ResidualError::MissingSimulation { id: o.id.clone() })
    };
    // Pooled spread per observable: Σ(n_i − 1)s_i² / Σ(n_i − 1) over its scalar observations.
    let mut pooled: BTreeMap<Observable, Option<f64>> = BTreeMap::new();
    if opts.pool_spread {
        let mut acc: BTreeMap<Observable, (f64, f64)> = BTreeMap::new();
        for o in &recordings.observations {
            if let Simulated::Scalar(v) = sim_of(o)?
                && let (_, Some(s)) = mean_std(v)
                && v.iter().all(|x| x.is_finite())
            {
                let e = acc.entry(o.observable).or_default();
                e.0 += (v.len() - 1) as f64 * s * s;
                e.1 += (v.len() - 1) as f64;
            }
        }
        for (obs, (ss, dof)) in acc {
            pooled.insert(obs, Some((ss / dof).sqrt()));
        }
    }
    let mut residuals = Vec::with_capacity(recordings.observations.len());
    for o in &recordings.observations {
        let sim = sim_of(o)?;
        let r = match (sim, pooled.get(&o.observable)) {
            (Simulated::Scalar(v), Some(&s)) if !o.observable.is_curve() => {
                scalar_residual(o, v, s, opts)?
            }
            _ => residual(o, sim, opts)?,
        };
        residuals.push(r);
    }
    let observables = Observable::ALL
        .iter()
        .filter_map(|&ob| summarise(ob, &residuals))
        .collect();
    Ok(Analysis {
        options: *opts,
        trends: trends(&residuals, opts),
        misfit: misfit(&residuals),
        observables,
        residuals,
    })
}

/// `Σ z²` over every scalar and every curve point of `residuals`.
pub fn misfit(residuals: &[Residual]) -> Misfit {
    misfit_of(residuals)
}

fn misfit_of<'a>(residuals: impl IntoIterator<Item = &'a Residual>) -> Misfit {
    let (mut chi2, mut dof) = (0.0, 0);
    for r in residuals {
        match &r.detail {
            Detail::Scalar(s) => {
                chi2 += s.z * s.z;
                dof += 1;
            }
            Detail::Curve(c) => {
                chi2 += c.chi2;
                dof += c.points;
            }
        }
    }
    Misfit::new(chi2, dof)
}

fn summarise(observable: Observable, residuals: &[Residual]) -> Option<ObservableSummary> {
    let mine: Vec<&Residual> = residuals
        .iter()
        .filter(|r| r.observable == observable)
        .collect();
    if mine.is_empty() {
        return None;
    }
    let zs: Vec<f64> = mine
        .iter()
        .filter_map(|r| match &r.detail {
            Detail::Scalar(s) => Some(s.z),
            Detail::Curve(_) => None,
        })
        .collect();
    let flagged = mine
        .iter()
        .filter(|r| match &r.detail {
            Detail::Scalar(s) => s.flagged,
            Detail::Curve(c) => c.flagged,
        })
        .count();
    Some(ObservableSummary {
        observable,
        observations: mine.len(),
        flagged,
        sim_below: zs.iter().filter(|z| **z > 0.0).count(),
        sim_above: zs.iter().filter(|z| **z < 0.0).count(),
        mean_z: if zs.is_empty() {
            0.0
        } else {
            zs.iter().sum::<f64>() / zs.len() as f64
        },
        misfit: misfit_of(mine.iter().copied()),
    })
}

/// The within-group weighted least-squares slopes of the scalar residuals of each observable
/// against each factor (module doc); only where the factor has `opts.min_distinct` values.
pub fn trends(residuals: &[Residual], opts: &Options) -> Vec<Trend> {
    let mut out = Vec::new();
    for observable in Observable::ALL {
        for factor in Factor::ALL {
            if let Some(t) = trend(residuals, observable, factor, opts.min_distinct) {
                out.push(t);
            }
        }
    }
    out
}

/// The other factors' values (as bits) that define a group of a trend.
type GroupKey = Vec<Option<u64>>;

fn trend(
    residuals: &[Residual],
    observable: Observable,
    factor: Factor,
    min_distinct: usize,
) -> Option<Trend> {
    // (x, r, w) grouped by the other conditions (their bit patterns).
    let mut groups: BTreeMap<GroupKey, Vec<(f64, f64, f64)>> = BTreeMap::new();
    for r in residuals.iter().filter(|r| r.observable == observable) {
        let Detail::Scalar(s) = &r.detail else {
            continue;
        };
        let Some(x) = factor.value(&r.conditions) else {
            continue;
        };
        let key: Vec<Option<u64>> = Factor::ALL
            .iter()
            .filter(|f| **f != factor)
            .map(|f| f.value(&r.conditions).map(f64::to_bits))
            .collect();
        groups
            .entry(key)
            .or_default()
            .push((x, s.residual, 1.0 / (s.sigma * s.sigma)));
    }
    // A group says something about the slope only with two different x.
    groups.retain(|_, g| g.iter().any(|p| p.0 != g[0].0));
    let mut xs: Vec<f64> = groups.values().flatten().map(|p| p.0).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    if xs.len() < min_distinct.max(2) {
        return None;
    }
    let centred: Vec<Vec<(f64, f64, f64)>> = groups
        .values()
        .map(|g| {
            let sw: f64 = g.iter().map(|p| p.2).sum();
            let xm = g.iter().map(|p| p.2 * p.0).sum::<f64>() / sw;
            let rm = g.iter().map(|p| p.2 * p.1).sum::<f64>() / sw;
            g.iter().map(|p| (p.0 - xm, p.1 - rm, p.2)).collect()
        })
        .collect();
    let pts = centred.iter().flatten();
    let sxx: f64 = pts.clone().map(|p| p.2 * p.0 * p.0).sum();
    let sxr: f64 = pts.clone().map(|p| p.2 * p.0 * p.1).sum();
    let slope = sxr / sxx;
    let chi2_fit: f64 = pts.clone().map(|p| p.2 * (p.1 - slope * p.0).powi(2)).sum();
    let points = pts.count();
    let dof = points as isize - groups.len() as isize - 1;
    let birge = if dof > 0 {
        (chi2_fit / dof as f64).sqrt().max(1.0)
    } else {
        1.0
    };
    let slope_se = birge / sxx.sqrt();
    Some(Trend {
        observable,
        factor,
        slope,
        slope_se,
        t: slope / slope_se,
        points,
        distinct: xs.len(),
        groups: groups.len(),
    })
}

/// A number in at most `sig` significant digits, plain where readable, trailing zeros trimmed.
fn num(x: f64, sig: usize) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let mag = x.abs().log10().floor() as i32;
    if !(-3..5).contains(&mag) {
        return format!("{:.*e}", sig.saturating_sub(1), x);
    }
    let decimals = (sig as i32 - 1 - mag).max(0) as usize;
    let s = format!("{x:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// A signed number (`+0.05`, `-3.2`).
fn signed(x: f64, sig: usize) -> String {
    if x > 0.0 {
        format!("+{}", num(x, sig))
    } else {
        num(x, sig)
    }
}

/// Display scale and unit of an observable's values (SI unit → display unit).
fn value_unit(o: Observable) -> (f64, &'static str) {
    match o.unit() {
        "deg" => (1.0, "deg"),
        "kg" => (1e3, "g"),
        "m" => (1e6, "µm"),
        _ => (1.0, ""),
    }
}

/// The conditions in words: `45–75 µm, γ = 0.1 mJ/m², v = 40 mm/s, δ = 150 µm`.
pub fn conditions_in_words(c: &Conditions) -> String {
    let mut parts = Vec::new();
    match (c.range, c.diameter) {
        (Some([lo, hi]), _) => parts.push(format!("{}–{} µm", num(lo * 1e6, 4), num(hi * 1e6, 4))),
        (None, Some(d)) => parts.push(format!("d = {} µm", num(d * 1e6, 4))),
        _ => {}
    }
    if let Some(g) = c.surface_energy {
        parts.push(format!("γ = {} mJ/m²", num(g * 1e3, 3)));
    }
    if let Some(v) = c.speed {
        parts.push(format!("v = {} mm/s", num(v * 1e3, 4)));
    }
    if let Some(g) = c.gap {
        parts.push(format!("δ = {} µm", num(g * 1e6, 4)));
    }
    parts.join(", ")
}

/// The pattern in words, one line per finding: the total misfit, each observable's direction and
/// flagged conditions, each trend, each curve's whole-curve misfit and where it concentrates,
/// and observations whose simulated spread is unknown. Residual means recording − simulation.
pub fn describe(a: &Analysis) -> Vec<String> {
    let o = &a.options;
    let mut lines = Vec::new();
    let flagged: usize = a.observables.iter().map(|s| s.flagged).sum();
    lines.push(format!(
        "total misfit: Σz² = {} over {} values (χ²/dof = {}); {} of {} observations flagged \
         (|z| > {}); z = (recording − simulation)/σ",
        num(a.misfit.chi2, 3),
        a.misfit.dof,
        num(a.misfit.chi2_per_dof, 3),
        flagged,
        a.residuals.len(),
        num(o.threshold, 3)
    ));
    for s in &a.observables {
        let scalars: Vec<(&Residual, &ScalarResidual)> = a
            .residuals
            .iter()
            .filter(|r| r.observable == s.observable)
            .filter_map(|r| match &r.detail {
                Detail::Scalar(d) => Some((r, d)),
                Detail::Curve(_) => None,
            })
            .collect();
        if scalars.is_empty() {
            continue;
        }
        let n = scalars.len();
        let max_abs = scalars.iter().map(|(_, d)| d.z.abs()).fold(0.0, f64::max);
        let nflag = scalars.iter().filter(|(_, d)| d.flagged).count();
        let cond = if n == 1 { "condition" } else { "conditions" };
        if nflag == 0 {
            lines.push(format!(
                "{}: consistent with the recordings in {n} {cond} (mean z = {}, largest |z| = {})",
                s.observable,
                signed(s.mean_z, 2),
                num(max_abs, 2)
            ));
            continue;
        }
        let direction = match (s.sim_below, s.sim_above) {
            (b, 0) => format!("simulation below the recordings in {b} of {n} {cond}"),
            (0, ab) => format!("simulation above the recordings in {ab} of {n} {cond}"),
            (b, ab) => {
                format!("simulation below the recordings in {b} of {n} {cond}, above in {ab}")
            }
        };
        let mut flagged_list: Vec<String> = scalars
            .iter()
            .filter(|(_, d)| d.flagged)
            .take(6)
            .map(|(r, d)| {
                format!(
                    "{} ({}, z = {})",
                    r.id,
                    conditions_in_words(&r.conditions),
                    signed(d.z, 2)
                )
            })
            .collect();
        if nflag > 6 {
            flagged_list.push(format!("and {} more", nflag - 6));
        }
        lines.push(format!(
            "{}: {direction} (mean z = {}); {nflag} flagged: {}",
            s.observable,
            signed(s.mean_z, 2),
            flagged_list.join("; ")
        ));
    }
    for t in &a.trends {
        let (fname, fplural, fscale, funit) = t.factor.words();
        let (vscale, vunit) = value_unit(t.observable);
        let slope = t.slope * vscale / fscale;
        let unit = if vunit.is_empty() {
            format!("per {funit}")
        } else {
            format!("{vunit}/{funit}")
        };
        let what = if t.t.abs() >= o.trend_t {
            format!(
                "residual {} with {fname}",
                if t.slope > 0.0 { "rises" } else { "falls" }
            )
        } else {
            format!("no clear trend of the residual with {fname}")
        };
        lines.push(format!(
            "{}: {what} (slope {} {unit}, t = {}, over {} {fplural}{})",
            t.observable,
            signed(slope, 2),
            signed(t.t, 2),
            t.distinct,
            if t.groups > 1 {
                format!(" in {} groups of equal other conditions", t.groups)
            } else {
                String::new()
            }
        ));
    }
    for r in &a.residuals {
        let Detail::Curve(c) = &r.detail else {
            continue;
        };
        let xu = r.observable.x_unit().unwrap_or("");
        let head = format!(
            "{} `{}` ({}): χ²/dof = {} over {} points",
            r.observable,
            r.id,
            conditions_in_words(&r.conditions),
            num(c.chi2_per_dof, 3),
            c.points
        );
        if !c.flagged {
            lines.push(format!("{head}, consistent with the recording"));
            continue;
        }
        let place = match &c.window {
            Some(w) if w.start == 0 && w.end + 1 == c.points => format!(
                "residuals spread along the whole curve (mean z = {})",
                signed(w.mean_z, 2)
            ),
            Some(w) => format!(
                "residuals concentrate in x ∈ [{}, {}] {xu} ({} % of Σz²; simulation {} the \
                 recording there, mean z = {})",
                num(w.x_start, 3),
                num(w.x_end, 3),
                num(100.0 * w.share, 2),
                if w.mean_z > 0.0 { "below" } else { "above" },
                signed(w.mean_z, 2)
            ),
            None => "no point off by more than 1 σ".to_string(),
        };
        lines.push(format!("{head} (flagged); {place}"));
    }
    let unknown: Vec<&str> = a
        .residuals
        .iter()
        .filter(|r| !r.spread_known)
        .map(|r| r.id.as_str())
        .collect();
    if !unknown.is_empty() {
        lines.push(format!(
            "{} observation(s) with one replicate ({}): the simulation's spread is unknown there \
             and z counts only the recording's uncertainty",
            unknown.len(),
            unknown.join(", ")
        ));
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discrepancy::recordings::{Curve, CurveUncertainty, Setup};

    fn scalar(id: &str, obs: Observable, c: Conditions, y: f64, u: f64) -> Observation {
        Observation {
            id: id.into(),
            observable: obs,
            conditions: c,
            setup: Setup::default(),
            value: Some(y),
            uncertainty: Some(u),
            curve: None,
            unit: obs.unit().into(),
            source: "test".into(),
        }
    }

    fn range(lo: f64, hi: f64) -> Conditions {
        Conditions {
            range: Some([lo * 1e-6, hi * 1e-6]),
            ..Default::default()
        }
    }

    fn rake(d_um: f64, speed: f64, gap_um: f64) -> Conditions {
        Conditions {
            diameter: Some(d_um * 1e-6),
            speed: Some(speed),
            gap: Some(gap_um * 1e-6),
            ..Default::default()
        }
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + b.abs())
    }

    fn scalar_of(r: &Residual) -> &ScalarResidual {
        match &r.detail {
            Detail::Scalar(s) => s,
            Detail::Curve(_) => panic!("not a scalar"),
        }
    }

    #[test]
    fn exact_z_with_replicate_spread_and_mean_error() {
        // y = 26 ± 1; replicates 24, 25, 26: m = 25, s = 1, n = 3.
        // σ² = 1 + 1·(1 + 1/3) = 7/3, z = 1/sqrt(7/3).
        let o = scalar("a", Observable::AngleOfRepose, range(45.0, 75.0), 26.0, 1.0);
        let r = residual(
            &o,
            &Simulated::Scalar(vec![24.0, 25.0, 26.0]),
            &Options::default(),
        )
        .unwrap();
        let s = scalar_of(&r);
        assert_eq!((s.sim_mean, s.sim_std, s.residual), (25.0, 1.0, 1.0));
        assert!(close(s.sim_sem, 1.0 / 3f64.sqrt(), 1e-15));
        assert!(close(s.sigma, (7.0f64 / 3.0).sqrt(), 1e-15));
        assert!(close(s.z, 1.0 / (7.0f64 / 3.0).sqrt(), 1e-15));
        assert!(!s.flagged && r.spread_known);
        // Far off: 26 against 20.5 ± 0: z = 5.5 / 1 > 3.
        let r = residual(
            &o,
            &Simulated::Scalar(vec![20.5, 20.5]),
            &Options::default(),
        )
        .unwrap();
        assert!(close(scalar_of(&r).z, 5.5, 1e-15) && scalar_of(&r).flagged);
        let strict = Options {
            threshold: 6.0,
            ..Options::default()
        };
        let r = residual(&o, &Simulated::Scalar(vec![20.5, 20.5]), &strict).unwrap();
        assert!(!scalar_of(&r).flagged);
    }

    #[test]
    fn one_replicate_has_unknown_spread() {
        let o = scalar("a", Observable::AngleOfRepose, range(45.0, 75.0), 26.0, 0.5);
        let r = residual(&o, &Simulated::Scalar(vec![25.0]), &Options::default()).unwrap();
        assert!(!r.spread_known);
        assert_eq!(scalar_of(&r).z, 2.0);
        let rec = Recordings {
            version: 1,
            description: None,
            observations: vec![o],
        };
        let sims = BTreeMap::from([("a".to_string(), Simulated::Scalar(vec![25.0]))]);
        let lines = describe(&analyse(&rec, &sims, &Options::default()).unwrap());
        assert!(
            lines.iter().any(|l| l.contains("one replicate (a)")),
            "{lines:?}"
        );
    }

    #[test]
    fn pooled_spread() {
        // a: 1, 3 (s² = 2, 1 dof); b: 10, 10, 10, 14 (s² = 4, 3 dof); pooled s² = 14/4.
        let obs = vec![
            scalar("a", Observable::AngleOfRepose, range(45.0, 75.0), 2.0, 1.0),
            scalar(
                "b",
                Observable::AngleOfRepose,
                range(75.0, 106.0),
                11.0,
                1.0,
            ),
            scalar(
                "c",
                Observable::AngleOfRepose,
                range(106.0, 150.0),
                30.0,
                1.0,
            ),
        ];
        let rec = Recordings {
            version: 1,
            description: None,
            observations: obs,
        };
        let sims = BTreeMap::from([
            ("a".to_string(), Simulated::Scalar(vec![1.0, 3.0])),
            (
                "b".to_string(),
                Simulated::Scalar(vec![10.0, 10.0, 10.0, 14.0]),
            ),
            ("c".to_string(), Simulated::Scalar(vec![29.0])),
        ]);
        let opts = Options {
            pool_spread: true,
            ..Options::default()
        };
        let a = analyse(&rec, &sims, &opts).unwrap();
        let sp = 3.5f64.sqrt();
        for r in &a.residuals {
            assert!(r.spread_known);
            assert!(close(scalar_of(r).sim_std, sp, 1e-15));
        }
        // c: one replicate, but the pooled spread applies: σ² = 1 + 3.5·2.
        assert!(close(
            scalar_of(&a.residuals[2]).z,
            1.0 / 8f64.sqrt(),
            1e-15
        ));
    }

    #[test]
    fn known_slope_with_size_and_t() {
        // area_ratio at d = 50, 60, 70, 80 µm (v, δ fixed): simulation 0.5 exactly (n = 2, s = 0),
        // recordings 0.5 + 0.1 + 2000·d: r = 0.1 + 2000 d, slope 2000 per m exactly.
        // u = 0.01 ⇒ w = 1e4; Σw(d − d̄)² = 1e4 · 5e-10 = 5e-6; se = 1/sqrt(5e-6); no scatter.
        let mut obs = Vec::new();
        let mut sims = BTreeMap::new();
        // Two groups: the one above, and a second (another gap) with another offset and the
        // same slope; then a third condition (another speed) of one point, which says nothing
        // about the size slope.
        let groups: [(&str, &[f64], f64, f64); 2] = [
            ("ar", &[50.0, 60.0, 70.0, 80.0], 0.1, 150.0),
            ("g", &[50.0, 80.0], -0.3, 80.0),
        ];
        for (prefix, diameters, offset, gap) in groups {
            for (i, d) in diameters.iter().enumerate() {
                let id = format!("{prefix}{i}");
                let y = 0.5 + offset + 2000.0 * d * 1e-6;
                obs.push(scalar(
                    &id,
                    Observable::AreaRatio,
                    rake(*d, 0.04, gap),
                    y,
                    0.01,
                ));
                sims.insert(id, Simulated::Scalar(vec![0.5, 0.5]));
            }
        }
        obs.push(scalar(
            "v",
            Observable::AreaRatio,
            rake(60.0, 0.15, 150.0),
            0.9,
            0.01,
        ));
        sims.insert("v".into(), Simulated::Scalar(vec![0.5, 0.5]));
        let rec = Recordings {
            version: 1,
            description: None,
            observations: obs,
        };
        let a = analyse(&rec, &sims, &Options::default()).unwrap();
        let t = a
            .trends
            .iter()
            .find(|t| t.factor == Factor::ParticleSize)
            .expect("size trend");
        assert!(close(t.slope, 2000.0, 1e-9), "{t:?}");
        // Σw(d − d̄_g)²: group 1 5e-10·1e4, group 2 (50, 80 µm) 4.5e-10·1e4.
        let se = 1.0 / (9.5e-6f64).sqrt();
        assert!(close(t.slope_se, se, 1e-9), "{t:?}");
        assert!(close(t.t, 2000.0 / se, 1e-9));
        assert_eq!((t.points, t.distinct, t.groups), (6, 4, 2));
        // Two speeds, two gaps: no trend with either.
        assert!(a.trends.iter().all(|t| t.factor == Factor::ParticleSize));
        let lines = describe(&a);
        assert!(
            lines.iter().any(|l| l
                .contains("area_ratio: residual rises with particle size (slope +0.002 per µm")),
            "{lines:?}"
        );
        // With min_distinct 2 the speed contrast is a slope too.
        let two = Options {
            min_distinct: 2,
            ..Options::default()
        };
        assert!(
            trends(&a.residuals, &two)
                .iter()
                .any(|t| t.factor == Factor::Gap)
        );
    }

    #[test]
    fn scatter_inflates_the_slope_error() {
        // r = 0, 3, 0 at 1, 2, 3 µm with u = 1: slope 0, χ²_fit = 6 on 1 dof ⇒ se × sqrt(6).
        let mut obs = Vec::new();
        let mut sims = BTreeMap::new();
        for (i, (d, y)) in [(1.0, 0.0), (2.0, 3.0), (3.0, 0.0)].iter().enumerate() {
            let id = format!("z{i}");
            obs.push(scalar(
                &id,
                Observable::MeanZOverD,
                rake(*d, 0.04, 150.0),
                *y,
                1.0,
            ));
            sims.insert(id, Simulated::Scalar(vec![0.0]));
        }
        let rec = Recordings {
            version: 1,
            description: None,
            observations: obs,
        };
        let a = analyse(&rec, &sims, &Options::default()).unwrap();
        let t = &a.trends[0];
        assert!(t.slope.abs() < 1e-6);
        // Σw(d − d̄)² = 2e-12.
        assert!(
            close(t.slope_se, 6f64.sqrt() / 2e-12f64.sqrt(), 1e-9),
            "{t:?}"
        );
    }

    #[test]
    fn paper_like_pattern_in_words() {
        // Three ranges, simulation 4-6 deg below the recordings, less so for larger particles.
        let mut obs = Vec::new();
        let mut sims = BTreeMap::new();
        for (id, lo, hi, sim) in [
            ("s", 45.0, 75.0, 20.0),
            ("m", 75.0, 106.0, 21.0),
            ("l", 106.0, 150.0, 22.0),
        ] {
            obs.push(scalar(
                id,
                Observable::AngleOfRepose,
                range(lo, hi),
                26.0,
                0.1,
            ));
            sims.insert(
                id.to_string(),
                Simulated::Scalar(vec![sim - 0.1, sim, sim + 0.1]),
            );
        }
        let rec = Recordings {
            version: 1,
            description: None,
            observations: obs,
        };
        let a = analyse(&rec, &sims, &Options::default()).unwrap();
        // σ² = 0.01 + 0.01·(4/3) = 0.07/3.
        let sigma = (0.07f64 / 3.0).sqrt();
        let zs: Vec<f64> = a.residuals.iter().map(|r| scalar_of(r).z).collect();
        for (z, r) in zs.iter().zip([6.0, 5.0, 4.0]) {
            assert!(close(*z, r / sigma, 1e-12));
        }
        assert!(close(
            a.misfit.chi2,
            (36.0 + 25.0 + 16.0) / (0.07 / 3.0),
            1e-12
        ));
        assert_eq!(a.misfit.dof, 3);
        let lines = describe(&a);
        let text = lines.join("\n");
        assert!(
            text.contains("angle_of_repose: simulation below the recordings in 3 of 3 conditions"),
            "{text}"
        );
        assert!(text.contains("3 flagged: s (45–75 µm, z = +39)"), "{text}");
        // Mean sizes 60, 90.5, 128 µm; r = 6, 5, 4: slope −68/2320.17 deg/µm, Σw(x − x̄)² =
        // 2320.17 µm² / σ², t = slope·sqrt(Σw(x − x̄)²) = −9.24 (the line fits within σ).
        assert!(
            text.contains(
                "angle_of_repose: residual falls with particle size (slope -0.029 deg/µm, t = -9.2, over 3 particle sizes)"
            ),
            "{text}"
        );
    }

    fn curve_obs(x: Vec<f64>, y: Vec<f64>, u: f64) -> Observation {
        Observation {
            id: "bal".into(),
            observable: Observable::BalanceMass,
            conditions: range(45.0, 75.0),
            setup: Setup::default(),
            value: None,
            uncertainty: None,
            curve: Some(Curve {
                x,
                y,
                uncertainty: CurveUncertainty::Same(u),
            }),
            unit: "kg".into(),
            source: "test".into(),
        }
    }

    #[test]
    fn curve_residual_confined_to_a_window() {
        // x = 0, 0.25, ..., 5; the recording is 1 kg above the simulation for x in [2, 3] only.
        let x: Vec<f64> = (0..=20).map(|i| i as f64 * 0.25).collect();
        let sim: Vec<f64> = x.iter().map(|x| 0.1 * x).collect();
        let y: Vec<f64> = x
            .iter()
            .zip(&sim)
            .map(|(x, s)| if (2.0..=3.0).contains(x) { s + 1.0 } else { *s })
            .collect();
        let o = curve_obs(x.clone(), y, 0.2);
        let r = residual(
            &o,
            &Simulated::Curve(vec![sim.clone(), sim]),
            &Options::default(),
        )
        .unwrap();
        let Detail::Curve(c) = &r.detail else {
            panic!()
        };
        // Five points at z = 5 (s = 0): χ² = 125 over 21 points.
        assert!(close(c.chi2, 125.0, 1e-9));
        assert!(close(c.chi2_per_dof, 125.0 / 21.0, 1e-9));
        assert!(c.flagged);
        let w = c.window.as_ref().unwrap();
        assert_eq!((w.x_start, w.x_end, w.start, w.end), (2.0, 3.0, 8, 12));
        assert!(close(w.share, 1.0, 1e-12) && close(w.mean_z, 5.0, 1e-9));
        let rec = Recordings {
            version: 1,
            description: None,
            observations: vec![o],
        };
        let sims = BTreeMap::from([(
            "bal".to_string(),
            Simulated::Curve(vec![x.iter().map(|x| 0.1 * x).collect(); 2]),
        )]);
        let a = analyse(&rec, &sims, &Options::default()).unwrap();
        assert_eq!(a.misfit.dof, 21);
        let text = describe(&a).join("\n");
        assert!(
            text.contains("residuals concentrate in x ∈ [2, 3] s (100 % of Σz²; simulation below"),
            "{text}"
        );
    }

    #[test]
    fn curve_with_noise_at_its_level_is_not_flagged() {
        // z alternating ±1: χ² = N, z_χ ≈ 0; no point beyond 1σ, so no window.
        let x: Vec<f64> = (0..40).map(f64::from).collect();
        let y: Vec<f64> = (0..40)
            .map(|i| if i % 2 == 0 { 0.1 } else { -0.1 })
            .collect();
        let o = curve_obs(x, y, 0.1);
        let r = residual(
            &o,
            &Simulated::Curve(vec![vec![0.0; 40]]),
            &Options::default(),
        )
        .unwrap();
        let Detail::Curve(c) = &r.detail else {
            panic!()
        };
        assert!(close(c.chi2, 40.0, 1e-9) && !c.flagged && c.window.is_none());
        assert!(c.z_equivalent.abs() < 0.1, "{}", c.z_equivalent);
        assert!(!r.spread_known);
    }

    #[test]
    fn wilson_hilferty_matches_chi2_quantiles() {
        // χ²(10) upper 1 % point 23.209 ⇔ z = 2.326; χ²(100) upper 0.135 % point ≈ 145.6 ⇔ z = 3.
        assert!((wilson_hilferty(23.209, 10) - 2.326).abs() < 0.02);
        assert!((wilson_hilferty(100.0, 100) - 0.0471).abs() < 0.001);
        assert_eq!(wilson_hilferty(1.0, 0), 0.0);
    }

    #[test]
    fn interpolation_onto_the_recordings_grid() {
        let c = SampledCurve {
            x: vec![0.0, 1.0, 3.0],
            y: vec![0.0, 2.0, 6.0],
        };
        assert_eq!(
            interpolate(&c, &[0.0, 0.5, 2.0, 3.0]).unwrap(),
            vec![0.0, 1.0, 4.0, 6.0]
        );
        assert!(interpolate(&c, &[3.5]).is_err());
        let s = Simulated::curves_onto(&[0.5, 1.5], &[c.clone(), c]).unwrap();
        assert_eq!(s, Simulated::Curve(vec![vec![1.0, 3.0], vec![1.0, 3.0]]));
    }

    #[test]
    fn bad_simulations_are_errors() {
        let o = scalar("a", Observable::AngleOfRepose, range(45.0, 75.0), 26.0, 1.0);
        let opts = Options::default();
        assert!(matches!(
            residual(&o, &Simulated::Curve(vec![vec![1.0]]), &opts),
            Err(ResidualError::WrongKind { .. })
        ));
        assert!(matches!(
            residual(&o, &Simulated::Scalar(vec![]), &opts),
            Err(ResidualError::NoReplicates { .. })
        ));
        let e = residual(&o, &Simulated::Scalar(vec![1.0, f64::NAN]), &opts).unwrap_err();
        assert!(
            e.to_string().contains("observation `a`: replicate 1"),
            "{e}"
        );
        let c = curve_obs(vec![0.0, 1.0], vec![0.0, 1.0], 0.1);
        assert!(matches!(
            residual(
                &c,
                &Simulated::Curve(vec![vec![0.0, 1.0], vec![0.0]]),
                &opts
            ),
            Err(ResidualError::Length { replicate: 1, .. })
        ));
        let rec = Recordings {
            version: 1,
            description: None,
            observations: vec![o],
        };
        assert!(matches!(
            analyse(&rec, &BTreeMap::new(), &opts),
            Err(ResidualError::MissingSimulation { .. })
        ));
    }

    #[test]
    fn numbers_in_words() {
        assert_eq!(num(0.0291, 2), "0.029");
        assert_eq!(num(2000.0, 2), "2000");
        assert_eq!(num(7.857, 2), "7.9");
        assert_eq!(signed(-3.21, 2), "-3.2");
        assert_eq!(num(1.2e-7, 2), "1.2e-7");
        let c = Conditions {
            range: Some([45e-6, 75e-6]),
            surface_energy: Some(1e-4),
            speed: Some(0.04),
            gap: Some(150e-6),
            ..Default::default()
        };
        assert_eq!(
            conditions_in_words(&c),
            "45–75 µm, γ = 0.1 mJ/m², v = 40 mm/s, δ = 150 µm"
        );
    }
}
