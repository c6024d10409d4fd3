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
//!    candidate is compared with the best the old physics can do.
//!
//!    *The budgeted search.* The full design costs `replicates` × groups + (2 + 6 ×
//!    candidates) × groups simulations, most of them on candidates that lose by far. So every
//!    candidate is first *screened*: one run per group with its mechanism at the top of its
//!    range at the calibrated γ (its θ = off points are the γ-only runs), a surface linear in θ
//!    on top of the γ-only one (`surface::basis_terms`), fitted like the others. Then the
//!    search refines to the full 3 × 3 design (five more runs per group; every point keeps the
//!    seed it has in the full design, so refining only adds runs) the best screen, and then
//!    every candidate whose screened AIC is less than a slack above the best refined one's
//!    (`next_to_refine`). The slack is 10 in AIC (`SLACK_AIC`: "essentially no support"
//!    for the worse model, Burnham & Anderson) plus the largest AIC any refined candidate
//!    gained over its own screen (`search_slack`). A screen that failed at some group (a run
//!    the engine stopped, or one that measured nothing: a funnel that jams at the top of the
//!    range forms no pile) says nothing about the mechanism there, so before anything is
//!    decided the candidate's range is cut to its lower half and screened at its new top
//!    (`DesignStage::LowScreen`; at most `MAX_LOWERINGS` times, `budget.lowered` in the
//!    report). From then on the candidate is explored on the cut range only: its full design
//!    is the 3 × 3 design on it and its fit never reaches into the part that failed, so a
//!    value pinned at the cut top is reported as such. It stops when every candidate left at its
//!    screen trails a refined one by at least the slack, so the named candidate and every
//!    rival within 2 in AIC have their full design (a screen is never named); or as soon as
//!    no candidate could become an acceptable fit (`reach_of_screens`): a refined one by its
//!    fit, a screened one by the least χ² its surface could reach if each observable responds
//!    monotonically across the range and refining found the effect anywhere up to
//!    `REACH_ALLOWANCE` × its screen's (`surface::reach_chi2`). Without an acceptable
//!    candidate the verdict rests on the γ-only fit alone, which the screens have in full, so
//!    no refinement could change it (`budget.settled_at_screens`; `--full-design` makes no
//!    such assumption). The threshold's bootstrap uses each candidate's surface as far as it
//!    was run. `report.json` records what
//!    was refined, the slack and the full design's cost (`budget`). *Widening*: when the
//!    leading candidate (lowest AIC), refined, is pinned at the top of its range (below) with
//!    Δχ² ≥ `WIDEN_MIN_DELTA_CHI2` against γ only, the search doubles the span from off and
//!    runs its full design there (uncapped, the old top is the new mid, already run), capped at the
//!    parameter's limit (`catalog::Parameter::limit`, the largest value the model allows), at
//!    most `MAX_WIDENINGS` times, before anything is decided (`widen_pinned`,
//!    `budget.widened`); a range cut where runs failed is not widened. `--full-design` runs the
//!    full design of every candidate at once. Every run is cached in the store, so a discovery
//!    killed mid-way reruns nothing it finished, and a second one on the same conditions
//!    reruns nothing.
//! 5. **Decide.** Δχ² = χ²(γ only) − χ²(candidate); AIC = χ² + 2k (k = 2 for a candidate, 1 for
//!    γ only) and BIC = χ² + k ln N; held-out error = RMS z of each group predicted by a fit
//!    without it. The threshold on the largest Δχ² is calibrated on the simulation's own noise:
//!    the 99th percentile of max Δχ² over candidates in 400 data sets drawn from the γ-only fit
//!    with the recordings' σ (parametric bootstrap; it includes the look-elsewhere effect of
//!    trying every candidate). Verdicts:
//!    - `found`: the best candidate (by AIC) above the threshold leaves an acceptable fit
//!      (Wilson–Hilferty z of χ² ≤ 3.09, p ≥ 0.001) and its θ is not at the edge (below);
//!    - `nothing_missing`: no candidate above the threshold fits acceptably, the γ-only fit is
//!      acceptable, every recorded measurement is one the model makes, the fitted γ is not at
//!      the edge of its box, and, with a calibration prior, it lies within 2 σ of the
//!      calibrated γ;
//!    - `not_explained`: otherwise (in particular when the best candidate above the threshold
//!      fits acceptably but is at the edge in θ: it is not named); the summary then names the
//!      simulated measurement where the two leading candidates differ most (`separation`).
//!
//!    *Edge of the range.* A fitted value is at the edge when its grid minimum is an end point
//!    of the range explored (χ² still falls towards it; one of the 61 grid points inside, χ²
//!    rises at the end and the minimum is interior): θ
//!    at the top of its range, `max`, or at the bottom where that is not `off` (θ = off is the
//!    mechanism switched off, an answer inside the range); ℓ at ±ln 2, where γ is free and its
//!    profile interval excludes the calibrated value ℓ = 0 (where it includes it, χ² is flat
//!    in γ and the edge is where a flat minimum happened to fall). Such a
//!    value is not a finding, since the fit may want one beyond the range (the search widens
//!    the leading candidate's range first, above; what is still pinned is reported): rows record it
//!    (`at_edge`), a best candidate at the edge in θ is not named (`not_explained`, with a
//!    summary line giving its value, the range and its Δχ², and saying that a wider range must
//!    be simulated; `edge_candidate` keeps its fit), and a γ-only fit at the γ edge is not
//!    `nothing_missing` but `not_explained` (`edge_candidate` = the γ-only fit). A found
//!    candidate at the γ edge is named, with a line saying its γ is not a finding.
//!
//!    *Calibration prior* (`--gamma-interval LO,HI`, the calibration's 68 % interval of γ;
//!    σ = ln(HI/LO)/2, centred on the calibrated γ, which it must hold). γ is then not free in its
//!    box: the piles pin it, so raking data that need another γ are a mismatch. Where some
//!    observation leaves γ free, every fit's χ² gains (ℓ/σ)², in the minimum, the intervals, the
//!    held-out fits and the refits of both bootstraps, and the calibration counts as one more
//!    measurement (N + 1 in the degrees of freedom and BIC). A γ-only fit whose |ℓ̂| exceeds 2 σ
//!    is `not_explained` ("a mismatch the calibration does not allow"). The γ-only fit without
//!    the prior (`gamma_free`: γ moving freely in its box) is the other explanation a found
//!    mechanism must beat: when it fits acceptably and its AIC is less than 2 above the
//!    mechanism's (or below it), the summary says both explain the data equally and names the
//!    measurement that separates them (below). Without the option none of this applies.
//!
//!    Two candidates above the threshold whose AIC differ by less than 2 explain the data
//!    equally; the report then names the measurement (observable and condition, among those the
//!    simulated runs measure) where their fitted models differ most in units of the simulation's
//!    spread. The same for a found mechanism and γ moving freely (the γ-only surfaces at θ =
//!    off, with `gamma_free`'s γ).
//! 6. **Report.** `DIR/report.md`, `DIR/report.json`, `DIR/fit.svg`.

use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use super::catalog::Mechanism;
use super::model::{
    self, Context, Group, ModelError, ModelPoint, Numerics, PileRule, Run, RunOutput, StudyCount,
};
use super::plot::PlotError;
use super::recordings::{Observable, Recordings};
use super::residuals::{self, ResidualError, Simulated};
use super::surface::{
    self, Design, DesignPoint, ELL, Key, Obs, Prior, Scatter, Spread, Surface, SurfaceError,
};
use crate::pipeline::job::{JobResult, JobSpec, method_name};

/// Why discovery cannot run or report. The transparent variants are the inner error unchanged.
#[derive(Debug, thiserror::Error)]
pub enum DiscoverError {
    /// Fewer than two replicates.
    #[error("--replicates must be at least 2: the simulation's own spread must be known")]
    Replicates,
    /// A curve observation (`id`, of `observable`) the calibrated model gives in fewer than two
    /// of its `replicates` replicates (`missing` lack it).
    #[error(
        "observation `{id}`: the calibrated model gives no {} in {missing} of {replicates} \
         replicates; it cannot be compared",
        .observable.name()
    )]
    NoCurve {
        id: String,
        observable: Observable,
        missing: usize,
        replicates: usize,
    },
    /// `--gamma-interval` (as given) is not a calibrated interval of γ: `reason`.
    #[error("--gamma-interval {given}: {reason}")]
    GammaInterval { given: String, reason: String },
    /// The calibrated standard deviation of ln γ is not a positive number.
    #[error("the calibrated standard deviation of ln γ must be positive and finite, not {sigma}")]
    PriorSigma { sigma: f64 },
    /// Every recorded measurement is one the calibrated model cannot make (each in words).
    #[error(
        "the calibrated model reproduces none of the recorded measurements: {}",
        .not_reproduced.join("; ")
    )]
    NoneReproduced { not_reproduced: Vec<String> },
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Residuals(#[from] ResidualError),
    #[error(transparent)]
    Surface(#[from] SurfaceError),
    #[error(transparent)]
    Plot(#[from] PlotError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

type Result<T, E = DiscoverError> = std::result::Result<T, E>;

/// Options of `replicate discover`.
pub struct DiscoverOptions<'a> {
    pub gamma: f64,
    pub replicates: u64,
    pub candidates: Vec<Mechanism>,
    pub results: &'a Path,
    pub workers: usize,
    /// The calibration's standard deviation of ln γ (`gamma_sigma_ln`): with it, every fit
    /// where γ is free carries the prior (ℓ/σ)² and `decide` applies the prior rule (module doc,
    /// 5.); without it, γ moves freely in its box.
    pub gamma_sigma_ln: Option<f64>,
    /// Run every candidate's full 3 × 3 design at once instead of screening them first (the
    /// budget of discovery before the search was budgeted; for comparison).
    pub full_design: bool,
}

impl DiscoverOptions<'_> {
    /// The candidates the catalog can simulate, in the order given.
    fn available_candidates(&self) -> Vec<Mechanism> {
        self.candidates
            .iter()
            .copied()
            .filter(|m| m.entry().available)
            .collect()
    }
}

/// The standard deviation of ln γ from a calibrated 68 % interval `[LO, HI]` of γ [J/m²]
/// (`--gamma-interval LO,HI`; empty: none given): σ = ln(HI/LO)/2. The interval must hold the
/// calibrated `gamma`, about which the prior is centred.
pub fn gamma_sigma_ln(interval: &[f64], gamma: f64) -> Result<Option<f64>> {
    let given = interval
        .iter()
        .map(|x| format!("{x:e}"))
        .collect::<Vec<_>>()
        .join(",");
    let refuse = |reason: String| {
        Err(DiscoverError::GammaInterval {
            given: given.clone(),
            reason,
        })
    };
    match *interval {
        [] => Ok(None),
        [lo, hi] => {
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > 0.0) {
                refuse("LO and HI must be positive surface energies in J/m²".into())
            } else if lo >= hi {
                refuse("LO must be below HI".into())
            } else if !(lo < gamma && gamma < hi) {
                refuse(format!(
                    "the interval must hold the calibrated γ = {gamma:.3e} J/m² (the prior is \
                     centred on it)"
                ))
            } else {
                Ok(Some(0.5 * (hi / lo).ln()))
            }
        }
        _ => refuse("give two values, LO,HI in J/m² (a 68 % interval of γ)".into()),
    }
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
    /// Fitted values pinned at the end of the range explored (its end grid point): the
    /// fit may want a value beyond the range, so the value is not a finding (module doc, 5.).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub at_edge: Vec<EdgeFlag>,
    /// With the calibration's prior on γ (where γ is free): the fitted ln(γ/γ_cal) in units of
    /// the calibration's σ of ln γ.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gamma_shift_sigma: Option<f64>,
    /// How far the candidate's design was run (`screen`: its mechanism on at one point only,
    /// the top of its range, a surface linear in θ; `low_screen`: the same at the middle of
    /// the range, the top having failed; `full`: the 3 × 3 design). Absent for the γ-only
    /// rows.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub design: Option<DesignStage>,
    /// The AIC of the candidate's screen, where it was refined afterwards.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub screen_criterion: Option<f64>,
}

/// How far a candidate's design is run (module doc, 4.).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DesignStage {
    /// θ = off at the three ℓ (the γ-only runs themselves) and θ = max at ℓ = 0: one new run
    /// per group, a surface linear in θ.
    Screen,
    /// The screen of a range cut to its lower half (θ = the new top at ℓ = 0), where a run at
    /// the old top failed (a funnel that jams forms no pile, so the screen there measured
    /// nothing): one more run per group, a surface linear in θ. The search cuts a range at
    /// most `MAX_LOWERINGS` times.
    LowScreen,
    /// The full 3 × 3 design: five more runs per group, the surface quadratic in θ with θℓ.
    Full,
}

impl DesignStage {
    /// A screen (at the top of the range or lowered), not the full design.
    pub fn is_screen(self) -> bool {
        matches!(self, DesignStage::Screen | DesignStage::LowScreen)
    }
}

/// A screen the search lowered (`report.json`): the candidate's range was cut from
/// [off, `from`] to [off, `to`], because the runs `failed` at `from` failed.
#[derive(Debug, Clone, Serialize)]
pub struct LoweredScreen {
    pub candidate: String,
    pub from: f64,
    pub to: f64,
    pub failed: Vec<String>,
    /// What the screen at `from` measured at the groups where it did not fail.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub measured: Vec<String>,
}

/// What a candidate's screen at θ = `top` (ℓ = 0) measured, group by group, where it measured
/// anything: "conditions: observable = value".
pub fn screen_values(
    groups: &[Group],
    points: &[DesignPoint],
    values: &[BTreeMap<(Observable, usize), f64>],
    m: Mechanism,
    top: f64,
) -> Vec<String> {
    let Some(pi) = points
        .iter()
        .position(|p| p.family == Some(m) && p.is_on() && p.theta == top && p.ell == 0.0)
    else {
        return Vec::new();
    };
    groups
        .iter()
        .enumerate()
        .filter_map(|(gi, g)| {
            let v = &values[pi * groups.len() + gi];
            (!v.is_empty()).then(|| {
                let vals: Vec<String> = v
                    .iter()
                    .map(|((o, j), x)| {
                        let at = if *j > 0 {
                            format!("[{j}]")
                        } else {
                            String::new()
                        };
                        format!("{}{at} = {}", o.name(), short(*x))
                    })
                    .collect();
                format!(
                    "{}: {}",
                    residuals::conditions_in_words(&g.conditions),
                    vals.join(", ")
                )
            })
        })
        .collect()
}

/// How often the search may halve a candidate's range whose screen failed: to a half, then
/// a quarter of the catalog's range. A mechanism that fails even at a quarter of its range
/// is left untested where it failed (its model there is the γ-only one, and the report says
/// so) rather than explored at strengths too weak to matter.
pub const MAX_LOWERINGS: usize = 2;

/// Cuts the range of every screened candidate whose screen failed somewhere (`failed_on`: its
/// failed runs with the mechanism on) to its lower half, at most `MAX_LOWERINGS` times, and
/// screens it at the new top (`DesignStage::LowScreen`); returns what it cut. A candidate at
/// its full design, or cut as often as allowed, is left as it is.
pub fn lower_failed_screens(
    candidates: &[Mechanism],
    failed_on: &[&[String]],
    stages: &mut [DesignStage],
    tops: &mut [f64],
    lowerings: &mut [usize],
) -> Vec<LoweredScreen> {
    let mut cut = Vec::new();
    for ci in 0..candidates.len() {
        if !(stages[ci].is_screen() && lowerings[ci] < MAX_LOWERINGS && !failed_on[ci].is_empty()) {
            continue;
        }
        let off = candidates[ci].entry().parameters[0].off;
        let from = tops[ci];
        tops[ci] = 0.5 * (off + from);
        lowerings[ci] += 1;
        stages[ci] = DesignStage::LowScreen;
        cut.push(LoweredScreen {
            candidate: candidates[ci].name().to_string(),
            from,
            to: tops[ci],
            failed: failed_on[ci].to_vec(),
            measured: Vec::new(),
        });
    }
    cut
}

/// How often the search may widen the range of a candidate whose fit is pinned at its top:
/// twice doubles the span from `off` to four times the catalog's, and the limit of each
/// parameter (`catalog::Parameter::limit`) caps it before that for every mechanism.
pub const MAX_WIDENINGS: usize = 2;

/// The least Δχ² against the γ-only refit a pinned candidate needs before its range is
/// widened: `SLACK_AIC`, so that runs are spent only on a mechanism the data support
/// strongly (the verdict's noise threshold, 6.5–10 on the scoring set, is lower), and a null's
/// best candidate, which wanders to an edge by chance (Δχ² ≤ 6 on the scoring set's nulls), is
/// not chased.
pub const WIDEN_MIN_DELTA_CHI2: f64 = SLACK_AIC;

/// A range the search widened (`report.json`): the candidate's fit was pinned at the top of
/// [off, `from`] (at `fitted`, `delta_chi2` better than γ only), so it is explored on
/// [off, `to`] with its full design there.
#[derive(Debug, Clone, Serialize)]
pub struct WidenedRange {
    pub candidate: String,
    pub from: f64,
    pub to: f64,
    pub fitted: f64,
    pub delta_chi2: f64,
}

impl WidenedRange {
    fn parameter(&self) -> Option<super::catalog::Parameter> {
        Mechanism::from_name(&self.candidate)
            .ok()
            .map(|m| m.entry().parameters[0].clone())
    }

    /// Its parameter's name.
    fn candidate_parameter(&self) -> &'static str {
        self.parameter().map_or("θ", |p| p.name)
    }

    /// Its parameter's bottom of range (off, or min where lower).
    fn off(&self) -> f64 {
        self.parameter().map_or(0.0, |p| p.off.min(p.min))
    }
}

/// Widens the range of the leading candidate (the lowest criterion of all, refined to its
/// full design) when its fit is pinned at the top of the range explored, the data support it
/// (Δχ² ≥ `WIDEN_MIN_DELTA_CHI2`), the range was not cut where runs failed, and it lies below
/// the parameter's limit: the span from `off` doubles, capped at the limit, at most
/// `MAX_WIDENINGS` times. The full design on the new range keeps θ = off and runs the new mid
/// and top (after a full doubling the new mid is the old top, whose runs the store has; where
/// the limit caps it, both are new). Returns
/// what it widened, `None` when nothing is to widen.
pub fn widen_pinned(
    candidates: &[Mechanism],
    reports: &[&CandidateReport],
    stages: &[DesignStage],
    tops: &mut [f64],
    widenings: &mut [usize],
) -> Option<WidenedRange> {
    let ci = (0..reports.len())
        .min_by(|&a, &b| reports[a].criterion.total_cmp(&reports[b].criterion))?;
    let r = reports[ci];
    let p = &candidates[ci].entry().parameters[0];
    let pinned = theta_at_edge(r).filter(|e| e.edge == e.range[1] && !e.range_cut)?;
    if stages[ci] != DesignStage::Full
        || r.delta_chi2 < WIDEN_MIN_DELTA_CHI2
        || widenings[ci] >= MAX_WIDENINGS
        || tops[ci] >= p.limit
    {
        return None;
    }
    let from = tops[ci];
    tops[ci] = widened_top(p, from);
    widenings[ci] += 1;
    Some(WidenedRange {
        candidate: candidates[ci].name().to_string(),
        from,
        to: tops[ci],
        fitted: pinned.value,
        delta_chi2: r.delta_chi2,
    })
}

/// The top of each candidate's range after `k` widenings (`widen_pinned`): the span from off
/// doubled `k` times, capped at the parameter's limit (`k = 0`: the catalog's top).
pub fn widened_tops(candidates: &[Mechanism], k: usize) -> Vec<f64> {
    candidates
        .iter()
        .map(|m| {
            let p = &m.entry().parameters[0];
            (0..k).fold(p.max, |top, _| widened_top(p, top))
        })
        .collect()
}

/// One widening of a range [off, `top`]: its span doubled, capped at the parameter's limit.
fn widened_top(p: &super::catalog::Parameter, top: f64) -> f64 {
    (p.off + 2.0 * (top - p.off)).min(p.limit)
}

/// The catalog's top of each candidate's range: where the search starts.
pub fn catalog_tops(candidates: &[Mechanism]) -> Vec<f64> {
    candidates
        .iter()
        .map(|m| m.entry().parameters[0].max)
        .collect()
}

/// What the budgeted search spent (`report.json`).
#[derive(Debug, Clone, Serialize)]
pub struct Budget {
    /// The AIC margin an unrefined candidate must trail the best refined one by for the search
    /// to stop: `SLACK_AIC` plus the largest AIC a refined candidate gained over its screen.
    pub slack: f64,
    /// The candidates refined to the full design, in the order they were.
    pub refined: Vec<String>,
    /// The candidates left at their screen.
    pub screened: Vec<String>,
    /// The screens lowered (their ranges cut to the lower half), because a run at the top failed.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub lowered: Vec<LoweredScreen>,
    /// The ranges widened, because the leading candidate's fit was pinned at their top.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub widened: Vec<WidenedRange>,
    /// Where the search stopped because no candidate could become an acceptable fit
    /// (`reach_of_screens`): each candidate's bound, refined or screened; empty otherwise.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub settled_at_screens: Vec<Reach>,
    /// Distinct simulations the full 3 × 3 design of every candidate would have needed.
    pub full_design_simulations: usize,
}

/// Whether a candidate could still become an acceptable fit (`reach_of_screens`).
#[derive(Debug, Clone, Serialize)]
pub struct Reach {
    pub candidate: String,
    /// The least χ² it could reach: a screened candidate's bound (`surface::reach_chi2`), a
    /// refined one's own χ².
    pub chi2: f64,
    /// The largest χ² an acceptable fit may have at its degrees of freedom (Wilson–Hilferty
    /// z = 3.09).
    pub acceptable_below: f64,
    pub could_fit: bool,
}

/// What a refined surface may find of a mechanism's effect, anywhere in the box, as a
/// multiple of what its screen measured (`surface::reach_chi2`): the screen runs the top of
/// the range at the calibrated γ only, so it sees neither a response that peaks inside the
/// range nor how the effect changes with γ; twice the screen's effect allows for either being
/// as large as the effect itself.
pub const REACH_ALLOWANCE: f64 = 2.0;

/// The χ² at which a fit with `dof` degrees of freedom stops being acceptable: the inverse of
/// the Wilson–Hilferty z at 3.09 (p = 0.001).
pub fn acceptable_chi2(dof: usize) -> f64 {
    let k = dof.max(1) as f64;
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + 3.09 * a.sqrt()).powi(3)
}

/// Whether each candidate could still become an acceptable fit: a refined one as its fit
/// says, a screened one if its bound (`surface::reach_chi2` with `REACH_ALLOWANCE`) is
/// acceptable. The verdict needs an acceptable candidate to name one (`found`) or to refuse
/// one pinned at an edge; without one it rests on the γ-only fit alone, which the screens
/// already have in full. So when no candidate could fit, refining cannot change the verdict,
/// and the search stops (`budget.settled_at_screens`).
pub fn reach_of_screens(fits: &Fits, stages: &[DesignStage]) -> Vec<Reach> {
    let prior = surface::acting(&fits.obs, fits.prior);
    let nobs = fits.obs.len() + usize::from(prior.is_some());
    let k = 1 + usize::from(fits.obs.iter().any(|o| !o.gamma_set));
    let limit = acceptable_chi2(nobs.saturating_sub(k).max(1));
    fits.candidates
        .iter()
        .zip(stages)
        .map(|(c, st)| {
            let chi2 = if st.is_screen() {
                surface::reach_chi2(&fits.obs, &fits.null, &c.surface, REACH_ALLOWANCE)
            } else {
                c.report.misfit_after
            };
            Reach {
                candidate: c.mechanism.name().to_string(),
                chi2,
                acceptable_below: limit,
                could_fit: if st.is_screen() {
                    chi2 <= limit
                } else {
                    c.report.acceptable
                },
            }
        })
        .collect()
}

/// The calibration's prior on γ (`report.json`): ln γ ~ N(ln `gamma`, `sigma_ln`²), its 68 %
/// interval `interval` [J/m²].
#[derive(Debug, Clone, Serialize)]
pub struct GammaPrior {
    pub gamma: f64,
    pub sigma_ln: f64,
    pub interval: [f64; 2],
}

/// The name of the surface energy among a row's `parameters`.
pub const SURFACE_ENERGY: &str = "surface_energy";

/// A fitted value pinned at the end of the range explored
/// (`surface::theta_edge`, `surface::ell_edge`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EdgeFlag {
    /// `surface_energy` or the mechanism's parameter.
    pub parameter: String,
    pub value: f64,
    /// The end of the range it lies at.
    pub edge: f64,
    /// The range explored: the mechanism's [min(off, min), max], or γ's [γ/2, 2γ].
    pub range: [f64; 2],
    pub unit: String,
    /// Whether `range` is the catalog's cut where a screen failed: above it the model's runs
    /// failed, so a wider range cannot simply be simulated.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub range_cut: bool,
    /// Whether `range` reaches the parameter's limit (`catalog::Parameter::limit`): the
    /// model allows no stronger value, so no wider range can be simulated.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub at_limit: bool,
}

impl EdgeFlag {
    /// What would have to change to move it off the edge.
    pub fn remedy(&self) -> &'static str {
        if self.range_cut {
            "the model's runs failed above it (the range was cut there), so a wider range cannot \
             be simulated as set up"
        } else if self.at_limit {
            "the range already reaches the largest value the model allows for it (the catalog's \
             limit): the recordings ask for more of it than the mechanism as modelled can give"
        } else {
            "a wider range must be simulated before it can be named"
        }
    }

    /// Whether it is the surface energy's (else the mechanism's parameter).
    pub fn is_gamma(&self) -> bool {
        self.parameter == SURFACE_ENERGY
    }

    /// In words: "mu_r = 0.3, at the upper end of the range explored [0, 0.3]".
    pub fn describe(&self) -> String {
        let unit = match self.unit.as_str() {
            "-" | "" => String::new(),
            u => format!(" {u}"),
        };
        format!(
            "{} = {}{unit}, at the {} end of the range explored [{}, {}]{unit}",
            self.parameter,
            short(self.value),
            if self.edge == self.range[1] {
                "upper"
            } else {
                "lower"
            },
            short(self.range[0]),
            short(self.range[1]),
        )
    }
}

/// A number in a sentence: up to 4 decimals without trailing zeros, or 3 significant digits in
/// scientific notation outside [10⁻³, 10⁴).
fn short(x: f64) -> String {
    if x == 0.0 || (1e-3..1e4).contains(&x.abs()) {
        let t = format!("{x:.4}");
        let t = t.trim_end_matches('0').trim_end_matches('.');
        t.to_string()
    } else {
        format!("{x:.3e}")
    }
}

/// The candidate a verdict refuses to name because its fitted value is pinned at the edge of
/// the range explored (or the γ-only refit, when γ is), with its fitted values.
#[derive(Debug, Clone, Serialize)]
pub struct EdgeCandidate {
    pub name: String,
    pub parameters: BTreeMap<String, Fitted>,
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
    /// With a prior on γ: the γ-only refit without it (γ moving freely in its box), the
    /// explanation a mechanism is compared with.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gamma_free: Option<CandidateReport>,
    /// The calibration's prior on γ, where one was given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gamma_prior: Option<GammaPrior>,
    pub threshold_delta_chi2: f64,
    pub observations: usize,
    pub pattern: Vec<String>,
    pub summary: Vec<String>,
    pub separating_measurement: Option<String>,
    /// The best candidate (or the γ-only refit) when the verdict refuses to name it because a
    /// fitted value is pinned at the edge of the range explored; `mechanism` is then `None`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub edge_candidate: Option<EdgeCandidate>,
    /// Recorded measurements the calibrated model cannot make (left out of the fit).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub not_reproduced: Vec<String>,
    pub simulations: usize,
    /// What the budgeted search ran and left (`None` with `full_design`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub budget: Option<Budget>,
    pub calibrated_gamma: f64,
    pub replicates: u64,
    /// The scale the model ran at: the profile, and the particles of each group's pile or bed.
    pub profile: String,
    pub sizes: Vec<GroupSize>,
    /// Wall time of this discovery [s]: its simulations (stored ones cost nothing), fits and
    /// report. The one field that differs between two runs of the same discovery.
    pub wall_seconds: f64,
    /// The wall time of its distinct simulations, each when it ran [s], summed over workers
    /// (the store's manifests): what the simulations cost whenever they ran, so a discovery
    /// resumed after a kill, or over runs that an earlier discovery stored, counts them all.
    pub simulation_seconds: f64,
}

/// The size of one group's simulations (`report.json`).
#[derive(Debug, Clone, Serialize)]
pub struct GroupSize {
    /// `repose` or `rake`.
    pub experiment: String,
    /// The ids of the observations the group measures.
    pub observations: Vec<String>,
    /// Particles of its pile or bed.
    pub particles: usize,
    /// A pile: the pour method simulated (`cylinder` or `funnel`), and the one recorded where
    /// the recording names one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub method: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recorded_method: Option<String>,
    /// A pile: the least count the pile-size study asks of its size range and method, and
    /// the rule that gave it (`None`: no study followed, no count of it formed piles, or the
    /// recording states its count).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub study: Option<StudyCount>,
    /// A pile whose recording states its particle count (a simulation's): simulated at that
    /// count, whatever the profile and the study say.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recorded_count: Option<u64>,
}

/// The size of every group's simulations, and for piles their method and the pile-size rule.
fn group_sizes(
    ctx: &Context,
    groups: &[Group],
    numerics: &Numerics,
    gamma: f64,
) -> Result<Vec<GroupSize>> {
    let model = ModelPoint {
        gamma,
        mechanism: None,
    };
    groups
        .iter()
        .map(|g| {
            let spec = ctx.spec(g, &model, numerics, 1)?;
            let method = match &spec {
                JobSpec::Drop(d) => Some(method_name(&d.method).to_string()),
                JobSpec::Rake(_) => None,
            };
            let recorded_count = g.setup.count.filter(|_| method.is_some());
            let study = method
                .as_ref()
                .filter(|_| recorded_count.is_none())
                .and_then(|m| ctx.least_pile(ctx.range_name(&g.conditions).as_deref(), m));
            Ok(GroupSize {
                experiment: g.experiment.clone(),
                observations: g.observations.clone(),
                particles: spec.particles(),
                recorded_method: g.setup.method.map(|m| m.name().to_string()),
                method,
                study,
                recorded_count,
            })
        })
        .collect()
}

/// What the report says about the piles' size and method: the pile-size rule it followed (or
/// that there is none to follow), and a stand-in for a recorded method.
fn pile_notes(ctx: &Context, sizes: &[GroupSize]) -> Vec<String> {
    let all_piles: Vec<&GroupSize> = sizes.iter().filter(|g| g.method.is_some()).collect();
    if all_piles.is_empty() {
        return Vec::new();
    }
    let mut notes = Vec::new();
    let (recorded, piles): (Vec<&GroupSize>, Vec<&GroupSize>) = all_piles
        .iter()
        .copied()
        .partition(|g| g.recorded_count.is_some());
    if !recorded.is_empty() {
        notes.push(format!(
            "Piles at their recorded count (a simulation's pile: its angle is that of a pile of \
             this size, so the model's pile has the same count; neither the profile's scaling \
             nor the pile-size study applies): {}.",
            recorded
                .iter()
                .map(|g| format!("{} ({} particles)", g.observations.join(", "), g.particles))
                .collect::<Vec<_>>()
                .join("; ")
        ));
    }
    let list = |gs: &[&GroupSize]| {
        gs.iter()
            .map(|g| {
                format!(
                    "{} ({} particles, {}{})",
                    g.observations.join(", "),
                    g.particles,
                    g.method.as_deref().unwrap_or(""),
                    g.study
                        .as_ref()
                        .map(|c| format!("; {} {}", c.rule.describe(), c.count))
                        .unwrap_or_default()
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    };
    match (&ctx.pile_study, piles.is_empty()) {
        (_, true) => {}
        (Some(p), false) => {
            let with = |rule: Option<PileRule>| -> Vec<&GroupSize> {
                piles
                    .iter()
                    .copied()
                    .filter(|g| g.study.as_ref().map(|c| c.rule) == rule)
                    .collect()
            };
            let ruled = with(Some(PileRule::Converged));
            if !ruled.is_empty() {
                notes.push(format!(
                    "Piles at least the converged count of the pile-size study \
                     (pile_size_convergence, profile {p}): {}.",
                    list(&ruled)
                ));
            }
            let open: Vec<&GroupSize> = with(Some(PileRule::NotConverged))
                .into_iter()
                .chain(with(Some(PileRule::OtherRange)))
                .collect();
            if !open.is_empty() {
                let why: Vec<String> = open
                    .iter()
                    .filter_map(|g| {
                        let n = g.study.as_ref()?.note.as_ref()?;
                        Some(format!("{}: {n}", g.observations.join(", ")))
                    })
                    .collect();
                notes.push(format!(
                    "Not converged in the pile-size study (profile {p}): {}. These angles are \
                     those of piles of this size, not of a large pile: the part of a mismatch \
                     that is the pile's size is not separated from missing physics, and a \
                     fitted strength may absorb it.{}",
                    list(&open),
                    if why.is_empty() {
                        String::new()
                    } else {
                        format!(" The study: {}.", why.join("; "))
                    }
                ));
            }
            let none = with(None);
            if !none.is_empty() {
                notes.push(format!(
                    "No pile-forming count in the pile-size study (profile {p}) for: {}; these \
                     piles are the profile's size, and whether it is large enough is not known.",
                    list(&none)
                ));
            }
        }
        (None, false) => notes.push(format!(
            "The pile-size study (pile_size_convergence) has no stored summary: the piles are \
             the profile's size ({}), and whether it is large enough for an angle of repose to \
             mean something is not known.",
            list(&piles)
        )),
    }
    let stand_in: Vec<&&GroupSize> = all_piles
        .iter()
        .filter(|g| {
            g.recorded_method
                .as_ref()
                .is_some_and(|r| Some(r) != g.method.as_ref())
        })
        .collect();
    if !stand_in.is_empty() {
        notes.push(format!(
            "Stand-in: recorded by {}, simulated by {} (`--pile-method`): {}.",
            stand_in[0].recorded_method.as_deref().unwrap_or(""),
            stand_in[0].method.as_deref().unwrap_or(""),
            stand_in
                .iter()
                .map(|g| g.observations.join(", "))
                .collect::<Vec<_>>()
                .join("; ")
        ));
    }
    notes
}

/// Runs discovery on a recordings file; writes the report into `out`.
pub fn discover(
    ctx: &Context,
    rec: &Recordings,
    o: &DiscoverOptions,
    out: &Path,
) -> Result<Report> {
    let started = std::time::Instant::now();
    let groups: Vec<Group> = model::groups(rec)?;
    let numerics = Numerics {
        rayleigh_fraction: ctx.pipe.file.rayleigh_fraction,
    };
    let prior = checked_prior(o)?;
    let candidates = o.available_candidates();
    // Runs, baseline and locate, fit: the budgeted search (module doc, 4.).
    let mut s = search(ctx, rec, &groups, &numerics, o, &candidates, prior)?;
    for (c, (st, sc)) in s
        .fits
        .candidates
        .iter_mut()
        .zip(s.stages.iter().zip(&s.screens))
    {
        c.report.design = Some(*st);
        c.report.screen_criterion = sc.filter(|_| *st == DesignStage::Full);
    }
    let budget = (!o.full_design).then(|| budget(&s, &groups, &candidates, o));
    // Threshold: a parametric bootstrap of the simulation's own noise.
    let threshold = surface::threshold(
        &s.fits.obs,
        &s.fits.null,
        &s.fits
            .candidates
            .iter()
            .map(|c| &c.surface)
            .collect::<Vec<_>>(),
        THRESHOLD_DRAWS,
        THRESHOLD_SEED,
        prior,
    );
    let design = Design {
        points: &s.plan.points,
        spread: &s.base.spread,
        values: &s.done.values[s.plan.first_design_run..],
        groups: groups.len(),
    };
    surrogate_error(&mut s.fits, &design, o.gamma)?;
    // Decide.
    let mut decision = decide(rec, &groups, &s.base, &s.fits, threshold, o.gamma);
    decision
        .summary
        .extend(cut_range_notes(&candidates, &s.tops, &s.lowered));
    decision.summary.extend(widened_range_notes(&s.widened));
    let sizes = group_sizes(ctx, &groups, &numerics, o.gamma)?;
    decision.summary.extend(pile_notes(ctx, &sizes));
    // Report.
    let report = Report {
        verdict: decision.verdict.into(),
        mechanism: decision.mechanism,
        parameters: decision.parameters,
        candidates: decision.ranked,
        gamma_only: s.fits.gamma_only.clone(),
        gamma_free: s.fits.gamma_free.clone(),
        gamma_prior: prior.map(|p| GammaPrior {
            gamma: o.gamma,
            sigma_ln: p.sigma_ln,
            interval: [o.gamma * (-p.sigma_ln).exp(), o.gamma * p.sigma_ln.exp()],
        }),
        threshold_delta_chi2: threshold,
        observations: s.fits.obs.len(),
        pattern: s.base.pattern,
        summary: decision.summary,
        separating_measurement: decision.separating,
        edge_candidate: decision.edge_candidate,
        not_reproduced: s.base.not_reproduced,
        simulations: s.spent_jobs.len(),
        budget,
        calibrated_gamma: o.gamma,
        replicates: o.replicates,
        profile: ctx.profile_name.clone(),
        sizes,
        wall_seconds: started.elapsed().as_secs_f64(),
        simulation_seconds: s.spent_seconds.values().sum(),
    };
    write_report(&report, &s.fits, out)?;
    Ok(report)
}

/// The options' replicate count checked, and γ's prior where `--gamma-interval` gives one.
fn checked_prior(o: &DiscoverOptions) -> Result<Option<Prior>> {
    if o.replicates < 2 {
        return Err(DiscoverError::Replicates);
    }
    match o.gamma_sigma_ln {
        Some(sigma) if !(sigma.is_finite() && sigma > 0.0) => {
            Err(DiscoverError::PriorSigma { sigma })
        }
        s => Ok(s.map(|sigma_ln| Prior { sigma_ln })),
    }
}

/// Where the budgeted search ended: its last round's runs, baseline and fits, and what every
/// round spent and decided on the way.
struct Search {
    plan: RunPlan,
    done: RunsDone,
    base: Baseline,
    fits: Fits,
    slack: f64,
    /// Each candidate's design: screened or refined (the full 3 × 3 design).
    stages: Vec<DesignStage>,
    /// Each candidate's criterion on its screen, where it was screened.
    screens: Vec<Option<f64>>,
    /// The candidates refined, in order.
    refined: Vec<String>,
    /// The screens that failed and were lowered.
    lowered: Vec<LoweredScreen>,
    /// The ranges widened where the leading fit was pinned at their top.
    widened: Vec<WidenedRange>,
    /// The top of each candidate's range as explored (cut where a screen failed, widened
    /// where the leading fit was pinned at it).
    tops: Vec<f64>,
    /// Why the search stopped at the screens (empty: it did not).
    settled: Vec<Reach>,
    /// Every simulation any round used, and each finished one's job time: a screen cut away
    /// is no longer in the last plan, but it was run.
    spent_jobs: BTreeSet<String>,
    spent_seconds: BTreeMap<std::path::PathBuf, f64>,
}

/// The budgeted search (module doc, 4.): screen every candidate (or, with `--full-design`,
/// run every full design), lower the screens that failed, and refine the candidates still
/// open until the decision is settled. Each round runs its plan (the store keeps what earlier
/// rounds ran), takes the baseline and fits every candidate.
fn search(
    ctx: &Context,
    rec: &Recordings,
    groups: &[Group],
    numerics: &Numerics,
    o: &DiscoverOptions,
    candidates: &[Mechanism],
    prior: Option<Prior>,
) -> Result<Search> {
    let first = if o.full_design {
        DesignStage::Full
    } else {
        DesignStage::Screen
    };
    let mut stages = vec![first; candidates.len()];
    let mut screens: Vec<Option<f64>> = vec![None; candidates.len()];
    let mut refined: Vec<String> = Vec::new();
    let mut lowered: Vec<LoweredScreen> = Vec::new();
    let mut tops = catalog_tops(candidates);
    let mut lowerings = vec![0usize; candidates.len()];
    let mut widened: Vec<WidenedRange> = Vec::new();
    let mut widenings = vec![0usize; candidates.len()];
    let mut settled: Vec<Reach> = Vec::new();
    let mut spent_jobs: BTreeSet<String> = BTreeSet::new();
    let mut spent_seconds: BTreeMap<std::path::PathBuf, f64> = BTreeMap::new();
    let (plan, done, base, fits, slack) = loop {
        let plan = plan_runs(groups, candidates, o.gamma, o.replicates, &stages, &tops);
        let done = run(ctx, rec, groups, &plan, numerics, o.results, o.workers)?;
        spent_jobs.extend(job_keys(groups, &plan.runs));
        for out in done.results.iter().flatten() {
            spent_seconds.insert(out.dir.clone(), out.seconds);
        }
        let base = baseline(rec, groups, &done.values, o.replicates)?;
        let design = Design {
            points: &plan.points,
            spread: &base.spread,
            values: &done.values[plan.first_design_run..],
            groups: groups.len(),
        };
        let obs = fit_observations(rec, groups, &base, o.replicates);
        let fits = fit(
            groups,
            &design,
            &done.results[plan.first_design_run..],
            obs,
            candidates,
            o.gamma,
            prior,
        )?;
        // A screen that failed somewhere measured nothing there: cut the candidate's range to
        // its lower half and screen at the new top, before anything is decided on the screens.
        let failed_on: Vec<&[String]> = fits
            .candidates
            .iter()
            .map(|c| c.failed_on.as_slice())
            .collect();
        let mut cut = lower_failed_screens(
            candidates,
            &failed_on,
            &mut stages,
            &mut tops,
            &mut lowerings,
        );
        if !cut.is_empty() {
            // What the failed screens measured where they did not fail: a cut range can hide
            // a strength that matches some groups.
            for l in &mut cut {
                let ci = candidates.iter().position(|m| m.name() == l.candidate);
                if let Some(ci) = ci {
                    l.measured = screen_values(
                        groups,
                        &plan.points,
                        &done.values[plan.first_design_run..],
                        candidates[ci],
                        l.from,
                    );
                }
            }
            lowered.extend(cut);
            continue;
        }
        // The leading candidate's fit pinned at the top of its range: explore further before
        // anything is decided (a pinned value is not a finding).
        let reports: Vec<&CandidateReport> = fits.candidates.iter().map(|c| &c.report).collect();
        if let Some(w) = widen_pinned(candidates, &reports, &stages, &mut tops, &mut widenings) {
            widened.push(w);
            continue;
        }
        let criteria: Vec<f64> = fits.candidates.iter().map(|c| c.report.criterion).collect();
        for (ci, st) in stages.iter().enumerate() {
            if st.is_screen() {
                screens[ci] = Some(criteria[ci]);
            }
        }
        let slack = search_slack(&criteria, &stages, &screens);
        // No candidate can become an acceptable fit: no refinement can change the verdict.
        let reach = reach_of_screens(&fits, &stages);
        if !reach.is_empty() && reach.iter().all(|r| !r.could_fit) {
            settled = reach;
            break (plan, done, base, fits, slack);
        }
        match next_to_refine(&criteria, &stages, slack) {
            Some(ci) => {
                stages[ci] = DesignStage::Full;
                refined.push(candidates[ci].name().to_string());
            }
            None => break (plan, done, base, fits, slack),
        }
    };
    Ok(Search {
        plan,
        done,
        base,
        fits,
        slack,
        stages,
        screens,
        refined,
        lowered,
        widened,
        tops,
        settled,
        spent_jobs,
        spent_seconds,
    })
}

/// What the budgeted search spent and decided, against what the full design would cost.
fn budget(s: &Search, groups: &[Group], candidates: &[Mechanism], o: &DiscoverOptions) -> Budget {
    Budget {
        slack: s.slack,
        refined: s.refined.clone(),
        screened: candidates
            .iter()
            .zip(&s.stages)
            .filter(|(_, st)| st.is_screen())
            .map(|(m, _)| m.name().to_string())
            .collect(),
        lowered: s.lowered.clone(),
        widened: s.widened.clone(),
        settled_at_screens: s.settled.clone(),
        full_design_simulations: distinct_jobs(
            groups,
            &plan_runs(
                groups,
                candidates,
                o.gamma,
                o.replicates,
                &vec![DesignStage::Full; candidates.len()],
                &catalog_tops(candidates),
            )
            .runs,
        ),
    }
}

/// A sentence for every range the search widened: what was pinned where, and the range the
/// fit then explored.
fn widened_range_notes(widened: &[WidenedRange]) -> Vec<String> {
    widened
        .iter()
        .map(|w| {
            format!(
                "{}'s fit was pinned at {} = {}, the top of the range explored (Δχ² = {:.1} \
                 against the γ-only refit): its range was widened to [{}, {}] and its full design \
                 run there.",
                w.candidate,
                w.candidate_parameter(),
                short(w.fitted),
                w.delta_chi2,
                short(w.off()),
                short(w.to)
            )
        })
        .collect()
}

/// A sentence for every range the search cut: the fit never reached above its new top.
fn cut_range_notes(
    candidates: &[Mechanism],
    tops: &[f64],
    lowered: &[LoweredScreen],
) -> Vec<String> {
    let mut notes = Vec::new();
    for (m, &top) in candidates.iter().zip(tops) {
        let p = &m.entry().parameters[0];
        if top < p.max {
            let mine: Vec<&LoweredScreen> =
                lowered.iter().filter(|l| l.candidate == m.name()).collect();
            let failed: Vec<&str> = mine
                .iter()
                .flat_map(|l| l.failed.iter().map(String::as_str))
                .collect();
            let measured: Vec<String> = mine
                .iter()
                .filter(|l| !l.measured.is_empty())
                .map(|l| format!("at {}, {}", short(l.from), l.measured.join("; ")))
                .collect();
            notes.push(format!(
                "{} is explored on [{}, {}] only, cut from the catalog's [{}, {}] because runs \
                 above it measured nothing ({}): a fit of it at {} is pinned at the edge of what \
                 the model can run, not of the catalog's range.{}",
                m.name(),
                short(p.off.min(p.min)),
                short(top),
                short(p.off.min(p.min)),
                short(p.max),
                failed.join("; "),
                short(top),
                if measured.is_empty() {
                    String::new()
                } else {
                    format!(
                        " Above the cut, where its runs did form a measurement: {}.",
                        measured.join("; ")
                    )
                }
            ));
        }
    }
    notes
}

/// What a discovery would cost before it runs (`replicate discover --dry-run`).
pub struct DryRun {
    /// The first round: the baseline's replicates and every candidate's screen (what the
    /// budgeted search certainly runs).
    pub screen: crate::pipeline::cost::Estimate,
    /// Every candidate's full design, on the catalog's range and on the range widened to its
    /// limit: the most the search can spend.
    pub full: crate::pipeline::cost::Estimate,
}

/// Costs a discovery without running it: the simulations of its first round and of the full
/// design, stored ones counted as cached (`model::estimate`).
pub fn dry_run(ctx: &Context, rec: &Recordings, o: &DiscoverOptions) -> Result<DryRun> {
    checked_prior(o)?;
    let groups: Vec<Group> = model::groups(rec)?;
    let numerics = Numerics {
        rayleigh_fraction: ctx.pipe.file.rayleigh_fraction,
    };
    let candidates = o.available_candidates();
    let runs = |stage: DesignStage, tops: &[f64]| {
        plan_runs(
            &groups,
            &candidates,
            o.gamma,
            o.replicates,
            &vec![stage; candidates.len()],
            tops,
        )
        .runs
    };
    let cost = |runs: &[Run]| -> Result<crate::pipeline::cost::Estimate> {
        Ok(model::estimate(
            ctx, "discover", &groups, runs, &numerics, o.results, o.workers,
        )?)
    };
    let first = if o.full_design {
        DesignStage::Full
    } else {
        DesignStage::Screen
    };
    // The most: every full design on the catalog's ranges and on every range a widening can
    // reach (`widen_pinned`; a run several need is counted once).
    let most: Vec<Run> = (0..=MAX_WIDENINGS)
        .flat_map(|k| runs(DesignStage::Full, &widened_tops(&candidates, k)))
        .collect();
    Ok(DryRun {
        screen: cost(&runs(first, &catalog_tops(&candidates)))?,
        full: cost(&most)?,
    })
}

/// Data sets of the parametric bootstrap behind the threshold, and its N(0, 1) stream.
const THRESHOLD_DRAWS: usize = 400;
const THRESHOLD_SEED: u64 = 20261215;
/// Refits of the surrogate bootstrap, and its N(0, 1) stream.
const SURROGATE_DRAWS: usize = 200;
const SURROGATE_SEED: u64 = 20261216;

// ---------------------------------------------------------------- the runs

/// The simulations of a discovery: the baseline's replicates of every group, then every
/// design point on every group.
pub struct RunPlan {
    pub runs: Vec<Run>,
    pub points: Vec<DesignPoint>,
    /// Where the design runs start in `runs`: point `pi` on group `g` is run
    /// `first_design_run + pi × groups + g`.
    pub first_design_run: usize,
}

/// The 3 × 3 design in (θ, ℓ) of γ only and of each candidate: θ at off, the middle and the
/// top of its range as explored (`tops`, one per candidate: the catalog's, or cut where a
/// screen failed; γ only: 0), ℓ at −ln 2, 0 and ln 2.
pub fn design_points(candidates: &[Mechanism], tops: &[f64]) -> Vec<DesignPoint> {
    let ells = [-ELL, 0.0, ELL];
    let mut points: Vec<DesignPoint> = ells
        .iter()
        .map(|&ell| DesignPoint {
            family: None,
            theta: 0.0,
            ell,
        })
        .collect();
    for (&m, &top) in candidates.iter().zip(tops) {
        let p = &m.entry().parameters[0];
        for theta in [p.off, 0.5 * (p.off + top), top] {
            for ell in ells {
                points.push(DesignPoint {
                    family: Some(m),
                    theta,
                    ell,
                });
            }
        }
    }
    points
}

/// The model of a design point around the calibrated `gamma`.
pub fn point_model(gamma: f64, p: &DesignPoint) -> ModelPoint {
    ModelPoint {
        gamma: gamma * p.ell.exp(),
        // θ = off is the default model itself: no mechanism, the same job.
        mechanism: p.family.filter(|_| p.is_on()).map(|m| (m, vec![p.theta])),
    }
}

/// The seed of each design point. Seed 1 for every point of a family that keeps the particles
/// (common random numbers). A family that draws other particles gains nothing from sharing
/// seed 1 and would carry that one realisation's error into every point, so its points with
/// the mechanism on get seeds of their own, 101, 102, …, and the surface averages their errors
/// out.
pub fn design_seeds(points: &[DesignPoint]) -> Vec<u64> {
    let mut k = BTreeMap::<Mechanism, u64>::new();
    points
        .iter()
        .map(|p| match p.family {
            Some(m) if !m.keeps_particles() && p.is_on() => {
                let n = k.entry(m).or_insert(100);
                *n += 1;
                *n
            }
            _ => 1,
        })
        .collect()
}

/// The AIC margin of the budgeted search: an unrefined candidate whose screen trails the best
/// refined candidate by more than this (plus what refining gained elsewhere, `search_slack`) is
/// left at its screen. ΔAIC > 10 is "essentially no support" for the worse model (Burnham &
/// Anderson 2002, *Model Selection and Multimodel Inference*, §2.6).
pub const SLACK_AIC: f64 = 10.0;

/// The margin the search stops at: `SLACK_AIC` plus the largest AIC any refined candidate
/// gained over its own screen (`screens`: each candidate's screened AIC, where it was
/// screened), since an unrefined one may gain as much when refined.
pub fn search_slack(criteria: &[f64], stages: &[DesignStage], screens: &[Option<f64>]) -> f64 {
    let gain = criteria
        .iter()
        .zip(stages.iter().zip(screens))
        .filter(|(_, (st, _))| **st == DesignStage::Full)
        .filter_map(|(c, (_, sc))| sc.map(|sc| sc - c))
        .fold(0.0, f64::max);
    SLACK_AIC + gain
}

/// The candidate the budgeted search refines next (index), or `None` when it is settled: the
/// best screen (lowest AIC) while none is refined; then the best unrefined candidate whose AIC
/// is less than `slack` above the best refined one's. So the search stops only when every
/// candidate left at its screen trails a refined one by at least `slack`: the best candidate
/// and every rival within `slack` of it have their full design.
pub fn next_to_refine(criteria: &[f64], stages: &[DesignStage], slack: f64) -> Option<usize> {
    let best_of = |keep: &dyn Fn(DesignStage) -> bool| {
        (0..criteria.len())
            .filter(|&i| keep(stages[i]))
            .min_by(|&a, &b| criteria[a].total_cmp(&criteria[b]))
    };
    let next = best_of(&|st| st.is_screen())?;
    match best_of(&|st| st == DesignStage::Full) {
        None => Some(next),
        Some(b) => (criteria[next] < criteria[b] + slack).then_some(next),
    }
}

/// Whether the design of a candidate at `stage`, on a range whose top is `top`, holds `p`
/// (one of its full design's points): a screen (at the catalog's top or a cut one) is θ = off
/// and θ = top at ℓ = 0.
fn in_stage(p: &DesignPoint, stage: DesignStage, top: f64) -> bool {
    match stage {
        DesignStage::Full => true,
        DesignStage::Screen | DesignStage::LowScreen => {
            !p.is_on() || (p.theta == top && p.ell == 0.0)
        }
    }
}

/// The baseline's `replicates` seeds of every group, then the design of γ only and of each
/// candidate on every group: its screen or its full 3 × 3 design (`stages`, one per
/// candidate) on its range as explored (`tops`). A point keeps the seed it has in the full
/// design, so refining a candidate only adds runs.
pub fn plan_runs(
    groups: &[Group],
    candidates: &[Mechanism],
    gamma: f64,
    replicates: u64,
    stages: &[DesignStage],
    tops: &[f64],
) -> RunPlan {
    let base = ModelPoint {
        gamma,
        mechanism: None,
    };
    let mut runs: Vec<Run> = Vec::new();
    for g in 0..groups.len() {
        for seed in 1..=replicates {
            runs.push(Run {
                group: g,
                model: base.clone(),
                seed,
            });
        }
    }
    let full = design_points(candidates, tops);
    let seeds = design_seeds(&full);
    let (points, seeds): (Vec<DesignPoint>, Vec<u64>) = full
        .into_iter()
        .zip(seeds)
        .filter(|(p, _)| match p.family {
            None => true,
            Some(m) => {
                let ci = candidates
                    .iter()
                    .position(|c| *c == m)
                    .expect("a candidate");
                in_stage(p, stages[ci], tops[ci])
            }
        })
        .unzip();
    let first_design_run = runs.len();
    for (p, seed) in points.iter().zip(seeds) {
        for g in 0..groups.len() {
            runs.push(Run {
                group: g,
                model: point_model(gamma, p),
                seed,
            });
        }
    }
    RunPlan {
        runs,
        points,
        first_design_run,
    }
}

/// What the runs of a plan gave.
pub struct RunsDone {
    /// Each run's output, `None` where it failed.
    pub results: Vec<Option<RunOutput>>,
    /// What each run measures: scalars, and the height profile on its recorded x.
    pub values: Vec<BTreeMap<(Observable, usize), f64>>,
}

/// Runs a plan through the store (`model::simulate`) and reads what each run measures.
pub fn run(
    ctx: &Context,
    rec: &Recordings,
    groups: &[Group],
    plan: &RunPlan,
    numerics: &Numerics,
    results: &Path,
    workers: usize,
) -> Result<RunsDone> {
    let runs = &plan.runs;
    let results = model::simulate(ctx, "discover", groups, runs, numerics, results, workers)?;
    let values: Vec<BTreeMap<(Observable, usize), f64>> = runs
        .iter()
        .zip(&results)
        .map(|(r, out)| model::run_values(rec, &groups[r.group], out))
        .collect::<Result<_, ModelError>>()?;
    Ok(RunsDone { results, values })
}

/// The distinct jobs among `runs`: where a group sets γ, the model's γ does not enter its job.
pub fn distinct_jobs(groups: &[Group], runs: &[Run]) -> usize {
    job_keys(groups, runs).len()
}

/// One key per distinct job among `runs` (`distinct_jobs`).
pub fn job_keys(groups: &[Group], runs: &[Run]) -> BTreeSet<String> {
    runs.iter()
        .map(|r| {
            let gamma = if groups[r.group].gamma_is_set() {
                0.0
            } else {
                r.model.gamma
            };
            format!("{}|{gamma:e}|{:?}|{}", r.group, r.model.mechanism, r.seed)
        })
        .collect()
}

// ---------------------------------------------------------------- baseline and locate

/// The baseline: the replicate spread at every key, the recordings it cannot reproduce, and
/// where it misses.
pub struct Baseline {
    pub spread: BTreeMap<Key, Spread>,
    /// Recorded measurements the calibrated model cannot make, in words.
    pub not_reproduced: Vec<String>,
    /// Their ids (left out of the fit).
    pub dropped: BTreeSet<String>,
    /// The pattern of the residuals in words (`residuals::describe`).
    pub pattern: Vec<String>,
}

/// The baseline's spread from its replicate runs (the first `replicates` values of each
/// group), and the residuals of the recordings it reproduces.
pub fn baseline(
    rec: &Recordings,
    groups: &[Group],
    values: &[BTreeMap<(Observable, usize), f64>],
    replicates: u64,
) -> Result<Baseline> {
    let rep_n = replicates as usize;
    let mut sims: BTreeMap<String, Simulated> = BTreeMap::new();
    let mut spread: BTreeMap<Key, Spread> = BTreeMap::new();
    let mut not_reproduced: Vec<String> = Vec::new();
    let mut dropped: BTreeSet<String> = BTreeSet::new();
    for (gi, g) in groups.iter().enumerate() {
        let replicate = |s: usize| &values[gi * rep_n + s];
        let measured: BTreeSet<(Observable, usize)> = (0..rep_n)
            .flat_map(|s| replicate(s).keys().copied())
            .collect();
        for (obs, j) in measured {
            let vals: Vec<f64> = (0..rep_n)
                .filter_map(|s| replicate(s).get(&(obs, j)).copied())
                .collect();
            if vals.len() < 2 {
                continue;
            }
            let m = vals.iter().sum::<f64>() / vals.len() as f64;
            let sd = (vals.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (vals.len() - 1) as f64)
                .sqrt();
            spread.insert(
                (gi, obs, j),
                Spread {
                    mean: m,
                    sd,
                    seed1: vals[0],
                },
            );
        }
        for id in &g.observations {
            let ob = model::observation(rec, id);
            if let Some(c) = &ob.curve {
                let curves: Vec<Vec<f64>> = (0..rep_n)
                    .filter_map(|s| {
                        let v = replicate(s);
                        (0..c.x.len())
                            .map(|j| v.get(&(ob.observable, j)).copied())
                            .collect::<Option<Vec<f64>>>()
                    })
                    .collect();
                if curves.len() < 2 {
                    return Err(DiscoverError::NoCurve {
                        id: id.clone(),
                        observable: ob.observable,
                        missing: rep_n - curves.len(),
                        replicates: rep_n,
                    });
                }
                sims.insert(id.clone(), Simulated::Curve(curves));
                continue;
            }
            let vals: Vec<f64> = (0..rep_n)
                .filter_map(|s| replicate(s).get(&(ob.observable, 0)).copied())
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
        return Err(DiscoverError::NoneReproduced { not_reproduced });
    }
    let mut kept = rec.clone();
    kept.observations.retain(|x| !dropped.contains(&x.id));
    let analysis = residuals::analyse(&kept, &sims, &residuals::Options::default())?;
    Ok(Baseline {
        spread,
        not_reproduced,
        dropped,
        pattern: residuals::describe(&analysis),
    })
}

// ---------------------------------------------------------------- fit

/// The recordings the fit compares (every reproduced scalar, and every point of a curve),
/// each with σ² = u² + s²(3 + 1/n).
pub fn fit_observations(
    rec: &Recordings,
    groups: &[Group],
    base: &Baseline,
    replicates: u64,
) -> Vec<Obs> {
    let n_rep = replicates as f64;
    let mut obs: Vec<Obs> = Vec::new();
    for (gi, g) in groups.iter().enumerate() {
        for id in g
            .observations
            .iter()
            .filter(|id| !base.dropped.contains(*id))
        {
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
                let sd = base.spread[&(gi, ob.observable, j)].sd;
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
    obs
}

/// A candidate's fit.
pub struct CandidateFit {
    pub mechanism: Mechanism,
    pub surface: Surface,
    pub scatter: Scatter,
    pub report: CandidateReport,
    /// The report's failed design runs that had the mechanism on (the search lowers a screen
    /// whose top failed; a failed θ = off run is the γ-only run's, not the screen's).
    pub failed_on: Vec<String>,
}

/// Every family fitted: the γ-only refit and each candidate, in the order given.
pub struct Fits {
    pub obs: Vec<Obs>,
    /// The γ-only surfaces.
    pub null: Surface,
    /// χ² of the calibrated model (the γ-only surface at ℓ = 0 is the replicate mean).
    pub chi2_before: f64,
    pub gamma_only: CandidateReport,
    pub candidates: Vec<CandidateFit>,
    /// The calibration's prior on γ every fit carries, where one is given.
    pub prior: Option<Prior>,
    /// Where the prior acts: the γ-only refit without it.
    pub gamma_free: Option<CandidateReport>,
}

/// Fits the γ-only surfaces and each candidate's on the design, minimises χ² with its profile
/// intervals (not yet widened by the surrogate error) and lists each candidate's failed design
/// runs (`design_results`, the runs of the design's points in the plan's order).
pub fn fit(
    groups: &[Group],
    design: &Design,
    design_results: &[Option<RunOutput>],
    obs: Vec<Obs>,
    candidates: &[Mechanism],
    gamma: f64,
    prior: Option<Prior>,
) -> Result<Fits> {
    let (null, _) = design.fit_surface(None, None, None)?;
    let surfaces = candidates
        .iter()
        .map(|&m| {
            let (s, scatter) = design.fit_surface(Some(m), Some(&null), None)?;
            Ok((m, s, scatter))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut fits = fit_on_surfaces(obs, groups.len(), gamma, prior, null, surfaces);
    for c in &mut fits.candidates {
        let f = failed_runs(
            groups,
            design.points,
            design_results,
            design.values,
            c.mechanism,
            gamma,
        );
        (c.report.failed_design_runs, c.report.untested_conditions) = (f.lines, f.untested);
        c.failed_on = f.on;
    }
    Ok(fits)
}

/// `fit` on fitted surfaces: the γ-only refit on `null` (and, where the prior acts, without
/// it), then each candidate on its surface with its design scatter.
fn fit_on_surfaces(
    obs: Vec<Obs>,
    groups: usize,
    gamma: f64,
    prior: Option<Prior>,
    null: Surface,
    candidates: Vec<(Mechanism, Surface, Scatter)>,
) -> Fits {
    // The baseline's misfit with the same σ as every fit (at ℓ = 0 the prior adds nothing).
    let chi2_before = surface::chi2(&obs, &null, 0.0, 0.0, None);
    let gamma_only = fit_family(&obs, groups, chi2_before, gamma, None, &null, prior);
    let gamma_free = surface::acting(&obs, prior).map(|p| {
        let mut r = fit_family(&obs, groups, chi2_before, gamma, None, &null, None);
        r.name = "gamma_free".into();
        r.gamma_shift_sigma = r
            .parameters
            .get(SURFACE_ENERGY)
            .map(|f| (f.value / gamma).ln() / p.sigma_ln);
        r
    });
    let fitted = candidates
        .into_iter()
        .map(|(m, s, scatter)| {
            let mut r = fit_family(&obs, groups, chi2_before, gamma, Some(m), &s, prior);
            r.design_scatter = scatter
                .iter()
                .map(|(o, f)| (o.name().to_string(), *f))
                .collect();
            r.delta_chi2 = gamma_only.misfit_after - r.misfit_after;
            CandidateFit {
                failed_on: Vec::new(),
                mechanism: m,
                surface: s,
                scatter,
                report: r,
            }
        })
        .collect();
    Fits {
        obs,
        null,
        chi2_before,
        gamma_only,
        candidates: fitted,
        prior,
        gamma_free,
    }
}

/// One family's row: the χ² minimum, profile intervals at Δχ² = max(1, χ²/dof), held-out
/// error and criteria. With a `prior` that acts, χ² includes its term and the calibration
/// counts as one more measurement (N + 1 in the degrees of freedom and in BIC).
fn fit_family(
    obs: &[Obs],
    groups: usize,
    chi2_before: f64,
    gamma: f64,
    fam: Option<Mechanism>,
    s: &Surface,
    prior: Option<Prior>,
) -> CandidateReport {
    let prior = surface::acting(obs, prior);
    let nobs = obs.len() + usize::from(prior.is_some());
    // γ is a parameter only where some observation leaves it free (not a setting).
    let gamma_free = obs.iter().any(|ob| !ob.gamma_set);
    let k = usize::from(fam.is_some()) + usize::from(gamma_free);
    let (c, t, l) = surface::minimise(obs, s, None, prior);
    let dof = nobs.saturating_sub(k).max(1);
    let scale = (c / dof as f64).max(1.0);
    let ((tlo, thi), (llo, lhi)) = surface::intervals(obs, s, c, scale, prior);
    let mut parameters = BTreeMap::new();
    let mut at_edge = Vec::new();
    if gamma_free {
        // γ at the edge of its box is pinned only where the data need it away from the
        // calibrated value (the interval excludes ℓ = 0): a flat χ² in γ (raking data barely
        // constrain it) puts the minimum anywhere, an edge included, and means nothing.
        if let Some(edge) = surface::ell_edge(l).filter(|_| !(llo <= 0.0 && 0.0 <= lhi)) {
            at_edge.push(EdgeFlag {
                parameter: SURFACE_ENERGY.into(),
                value: gamma * l.exp(),
                edge: gamma * edge.exp(),
                range: [gamma * (-ELL).exp(), gamma * ELL.exp()],
                unit: "J/m^2".into(),
                range_cut: false,
                at_limit: false,
            });
        }
        parameters.insert(
            "surface_energy".to_string(),
            Fitted {
                value: gamma * l.exp(),
                lo: gamma * llo.exp(),
                hi: gamma * lhi.exp(),
                unit: "J/m^2".into(),
            },
        );
    }
    if let Some(m) = fam {
        let p = &m.entry().parameters[0];
        if let Some(edge) = surface::theta_edge(s, t, p.off) {
            // The range as explored: the catalog's, or cut where a screen failed.
            let (lo, hi) = s.theta.unwrap_or((p.off.min(p.min), p.max));
            at_edge.push(EdgeFlag {
                parameter: p.name.into(),
                value: t,
                edge,
                range: [lo, hi],
                unit: p.unit.into(),
                range_cut: edge == hi && hi < p.max,
                at_limit: edge == hi && hi >= p.limit,
            });
        }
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
        // Held out: each group predicted by a fit without it.
        heldout_error: surface::heldout_rms(obs, s, groups, prior),
        criterion: c + 2.0 * k as f64,
        bic: c + k as f64 * (nobs as f64).ln(),
        parameters,
        acceptable: residuals::wilson_hilferty(c, dof) <= 3.09,
        failed_design_runs: Vec::new(),
        untested_conditions: Vec::new(),
        design_scatter: BTreeMap::new(),
        at_edge,
        gamma_shift_sigma: prior.map(|p| l / p.sigma_ln),
        design: None,
        screen_criterion: None,
    }
}

/// A candidate's design runs that failed ("parameter, γ, conditions: why"), and the conditions
/// where none of its runs with the mechanism on succeeded. A run fails when the engine stopped
/// it, or when it measured none of its group's observables (a funnel that jammed forms no
/// pile: its surface there has nothing to fit, which is not the same as no effect).
fn failed_runs(
    groups: &[Group],
    points: &[DesignPoint],
    design_results: &[Option<RunOutput>],
    design_values: &[BTreeMap<(Observable, usize), f64>],
    m: Mechanism,
    gamma: f64,
) -> FailedRuns {
    let p = &m.entry().parameters[0];
    let mut failed = Vec::new();
    let mut on = Vec::new();
    let mut untested = Vec::new();
    for (gi, g) in groups.iter().enumerate() {
        let mut on_ok = 0;
        for (pi, pt) in points.iter().enumerate() {
            if pt.family != Some(m) {
                continue;
            }
            let t = pt.theta;
            let at = pi * groups.len() + gi;
            let why = match &design_results[at] {
                None => Some("the engine stopped it".to_string()),
                Some(_) if !design_values[at].is_empty() => None,
                Some(out) => Some(match &out.result {
                    JobResult::Drop(d) => d
                        .failure
                        .clone()
                        .unwrap_or_else(|| "no pile formed".to_string()),
                    JobResult::Rake(_) => "it measured none of the recorded observables".into(),
                }),
            };
            if let Some(why) = why {
                let gamma = if g.gamma_is_set() {
                    String::new()
                } else {
                    format!("γ = {:.3e} J/m², ", gamma * pt.ell.exp())
                };
                let line = format!(
                    "{} = {t}, {gamma}{}: {why}",
                    p.name,
                    residuals::conditions_in_words(&g.conditions)
                );
                if pt.is_on() && !on.contains(&line) {
                    on.push(line.clone());
                }
                if !failed.contains(&line) {
                    failed.push(line);
                }
            } else if t != p.off {
                on_ok += 1;
            }
        }
        if on_ok == 0 {
            untested.push(residuals::conditions_in_words(&g.conditions));
        }
    }
    FailedRuns {
        lines: failed,
        untested,
        on,
    }
}

/// A candidate's failed design runs ([`failed_runs`]).
struct FailedRuns {
    /// Every failed run, "parameter, γ, conditions: why".
    lines: Vec<String>,
    /// Conditions where no run with the mechanism on succeeded.
    untested: Vec<String>,
    /// The lines of the failed runs that had the mechanism on.
    on: Vec<String>,
}

// ---------------------------------------------------------------- surrogate error

/// The response surfaces rest on one run per design point, so the fitted values carry the
/// surfaces' own error besides the recordings'. Surrogate bootstrap
/// (`Design::surrogate_optima`): refit every surface with the design values moved by their
/// error, re-minimise on the recordings, and widen each interval by the 16th–84th percentile
/// spread of the refitted optimum (half-widths added in quadrature, clipped to the design box).
pub fn surrogate_error(fits: &mut Fits, design: &Design, gamma: f64) -> Result<()> {
    let families: Vec<(Mechanism, &Scatter)> = fits
        .candidates
        .iter()
        .map(|c| (c.mechanism, &c.scatter))
        .collect();
    let optima = design.surrogate_optima(
        &fits.obs,
        &families,
        SURROGATE_DRAWS,
        SURROGATE_SEED,
        fits.prior,
    )?;
    widen_parameters(&mut fits.gamma_only, None, &optima[0], gamma);
    for (c, opt) in fits.candidates.iter_mut().zip(&optima[1..]) {
        widen_parameters(&mut c.report, Some((c.mechanism, &c.surface)), opt, gamma);
    }
    // Where the prior acts, the last optima are γ only's without it.
    if let Some(free) = &mut fits.gamma_free {
        let opt = optima.last().expect("γ only's optima");
        widen_parameters(free, None, opt, gamma);
    }
    Ok(())
}

/// Widens a row's intervals by its family's surrogate optima `opt` (θ, ℓ): γ in ℓ, θ as it is,
/// within the family's θ box (its surface's: the range as explored).
fn widen_parameters(
    r: &mut CandidateReport,
    fam: Option<(Mechanism, &Surface)>,
    opt: &[(f64, f64)],
    gamma: f64,
) {
    if let Some(f) = r.parameters.get_mut("surface_energy") {
        let to = |g: f64| (g / gamma).ln();
        let samples = opt.iter().map(|x| x.1).collect();
        let (lo, hi) = surface::widen(to(f.value), (to(f.lo), to(f.hi)), samples, (-ELL, ELL));
        (f.lo, f.hi) = (gamma * lo.exp(), gamma * hi.exp());
    }
    if let Some((m, s)) = fam {
        let p = &m.entry().parameters[0];
        if let Some(f) = r.parameters.get_mut(p.name) {
            let samples = opt.iter().map(|x| x.0).collect();
            let bounds = s.theta.unwrap_or((p.off.min(p.min), p.max));
            (f.lo, f.hi) = surface::widen(f.value, (f.lo, f.hi), samples, bounds);
        }
    }
}

// ---------------------------------------------------------------- decide

/// The verdict and what it rests on.
pub struct Decision {
    pub verdict: &'static str,
    pub mechanism: Option<String>,
    pub parameters: BTreeMap<String, Fitted>,
    pub separating: Option<String>,
    pub summary: Vec<String>,
    /// The candidates' rows, ranked by AIC.
    pub ranked: Vec<CandidateReport>,
    /// The row the verdict refuses to name because a fitted value is pinned at the edge.
    pub edge_candidate: Option<EdgeCandidate>,
}

/// The fitted value of a row pinned at the edge of the mechanism's range (θ), if any.
fn theta_at_edge(r: &CandidateReport) -> Option<&EdgeFlag> {
    r.at_edge.iter().find(|e| !e.is_gamma())
}

/// The fitted γ of a row pinned at the edge of its box, if any.
fn gamma_at_edge(r: &CandidateReport) -> Option<&EdgeFlag> {
    r.at_edge.iter().find(|e| e.is_gamma())
}

/// `found`, `nothing_missing` or `not_explained` (module doc, 5.), with the summary in words.
pub fn decide(
    rec: &Recordings,
    groups: &[Group],
    base: &Baseline,
    fits: &Fits,
    threshold: f64,
    gamma: f64,
) -> Decision {
    let nobs = fits.obs.len();
    let chi2_before = fits.chi2_before;
    let gamma_only = &fits.gamma_only;
    let not_reproduced = &base.not_reproduced;
    let mut reports: Vec<CandidateReport> =
        fits.candidates.iter().map(|c| c.report.clone()).collect();
    reports.sort_by(|a, b| a.criterion.total_cmp(&b.criterion));
    let above: Vec<&CandidateReport> = reports
        .iter()
        .filter(|r| r.delta_chi2 > threshold)
        .collect();
    let prior = surface::acting(&fits.obs, fits.prior);
    // The calibration's prior in words: "γ_cal = 1.000e-4 J/m² (68 % interval [a, b] J/m²)".
    let calibrated = |p: Prior| {
        format!(
            "γ_cal = {gamma:.3e} J/m² (68 % interval [{:.3e}, {:.3e}] J/m²)",
            gamma * (-p.sigma_ln).exp(),
            gamma * p.sigma_ln.exp()
        )
    };
    let fitted_gamma = |r: &CandidateReport| r.parameters.get(SURFACE_ENERGY).map(|f| f.value);
    let mut summary = Vec::new();
    let mut edge_candidate = None;
    let mut separations: Vec<String> = Vec::new();
    // A measurement already recorded cannot separate two fits to it.
    let recorded: BTreeSet<Key> = fits.obs.iter().map(|o| o.key).collect();
    let separate = |a: &Explanation, b: &Explanation| {
        separating_text(
            separation(rec, groups, &base.spread, &recorded, a, b, gamma),
            a.name,
            b.name,
        )
    };
    let (verdict, mechanism, parameters) = match above.first() {
        Some(best) if best.acceptable && theta_at_edge(best).is_none() => {
            let rivals: Vec<&&CandidateReport> = above[1..]
                .iter()
                .filter(|r| r.acceptable && r.criterion - best.criterion < 2.0)
                .collect();
            if let Some(rival) = rivals.first() {
                separations.push(separate(
                    &explanation(&fits.candidates, best, gamma),
                    &explanation(&fits.candidates, rival, gamma),
                ));
                summary.push(format!(
                    "{} and {} explain the recordings equally (AIC {:.1} vs {:.1}).",
                    best.name, rival.name, best.criterion, rival.criterion
                ));
            }
            // With the calibration's prior: γ moving freely (the old physics without the
            // prior) is the other explanation a mechanism must beat.
            if let Some(free) = fits
                .gamma_free
                .as_ref()
                .filter(|f| f.acceptable && f.criterion - best.criterion < 2.0)
            {
                let g = fitted_gamma(free).unwrap_or(gamma);
                separations.push(separate(
                    &explanation(&fits.candidates, best, gamma),
                    &Explanation {
                        name: GAMMA_MOVING,
                        surface: &fits.null,
                        theta: 0.0,
                        gamma: g,
                    },
                ));
                summary.push(format!(
                    "{} and {GAMMA_MOVING} to {g:.3e} J/m² ({:.1} σ from the calibrated value: \
                     the old physics refitted without the calibration's prior) explain the \
                     recordings equally (AIC {:.1} vs {:.1}).",
                    best.name,
                    free.gamma_shift_sigma.unwrap_or(0.0),
                    best.criterion,
                    free.criterion
                ));
            }
            summary.push(format!(
                "Found: {} (Δχ² = {:.1} against the γ-only refit, threshold {:.1} from the \
                 simulation's own noise); χ² {:.1} → {:.1} for {} observations.",
                best.name, best.delta_chi2, threshold, chi2_before, best.misfit_after, nobs
            ));
            if let Some(e) = gamma_at_edge(best) {
                summary.push(format!(
                    "Its surface energy is pinned at the edge of the box explored ({}): the \
                     fitted γ is not a finding, and the mechanism's strength holds only for γ \
                     there.",
                    e.describe()
                ));
            }
            ("found", Some(best.name.clone()), best.parameters.clone())
        }
        Some(best) if best.acceptable => {
            let e = theta_at_edge(best).expect("the guard above");
            summary.push(format!(
                "Not named: {} fits best (Δχ² = {:.1} against the γ-only refit, threshold {:.1} \
                 from the simulation's own noise; χ² {:.1} → {:.1} for {} observations), but its \
                 {}: pinned there, it is not a finding; {}.",
                best.name,
                best.delta_chi2,
                threshold,
                chi2_before,
                best.misfit_after,
                nobs,
                e.describe(),
                e.remedy()
            ));
            edge_candidate = Some(EdgeCandidate {
                name: best.name.clone(),
                parameters: best.parameters.clone(),
            });
            ("not_explained", None, BTreeMap::new())
        }
        _ if gamma_only.acceptable && not_reproduced.is_empty() => {
            // With the calibration's prior, γ refitted more than 2 σ from the calibrated value
            // is a mismatch the calibration does not allow.
            let shift = gamma_only
                .gamma_shift_sigma
                .filter(|z| prior.is_some() && z.abs() > 2.0);
            let edge = gamma_at_edge(gamma_only);
            if let (Some(z), Some(p)) = (shift, prior) {
                summary.push(format!(
                    "Not explained: the old physics fits only with γ = {:.3e} J/m², {:.1} σ from \
                     the calibrated {}: a mismatch the calibration does not allow (χ² {:.1} for \
                     {} observations and the calibration; no candidate better by more than the \
                     threshold {:.1}).",
                    fitted_gamma(gamma_only).unwrap_or(gamma),
                    z.abs(),
                    calibrated(p),
                    gamma_only.misfit_after,
                    nobs,
                    threshold
                ));
            }
            match edge {
                None if shift.is_none() => {
                    summary.push(format!(
                        "No missing physics detected: the old physics with γ refitted fits (χ² \
                         {:.1} for {} observations), and no candidate improves it by more than \
                         the threshold {:.1}.",
                        gamma_only.misfit_after, nobs, threshold
                    ));
                    if let (Some(p), Some(z)) = (prior, gamma_only.gamma_shift_sigma) {
                        summary.push(format!(
                            "γ refitted to {:.3e} J/m², {:.1} σ from the calibrated {}.",
                            fitted_gamma(gamma_only).unwrap_or(gamma),
                            z.abs(),
                            calibrated(p)
                        ));
                    }
                    ("nothing_missing", None, gamma_only.parameters.clone())
                }
                None => ("not_explained", None, BTreeMap::new()),
                Some(e) => {
                    summary.push(format!(
                        "Not explained: the old physics fits (χ² {:.1} for {} observations, no \
                         candidate better by more than the threshold {:.1}) only with γ at the \
                         edge of its box, {}. A wider range of γ must be simulated, or the \
                         calibrated γ does not hold for these recordings: a mismatch to report, \
                         not `nothing_missing`.",
                        gamma_only.misfit_after,
                        nobs,
                        threshold,
                        e.describe()
                    ));
                    edge_candidate = Some(EdgeCandidate {
                        name: gamma_only.name.clone(),
                        parameters: gamma_only.parameters.clone(),
                    });
                    ("not_explained", None, BTreeMap::new())
                }
            }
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
            if let Some((b, e)) = reports
                .first()
                .and_then(|b| theta_at_edge(b).map(|e| (b, e)))
            {
                summary.push(format!(
                    "{}'s {}: a wider range might fit better, but {}.",
                    b.name,
                    e.describe(),
                    e.remedy()
                ));
            }
            if let (Some(p), Some(free)) = (prior, fits.gamma_free.as_ref())
                && free.acceptable
            {
                summary.push(format!(
                    "Without the calibration's prior the old physics would fit, with γ = {:.3e} \
                     J/m² (χ² {:.1}), {:.1} σ from the calibrated {}: a mismatch the calibration \
                     does not allow.",
                    fitted_gamma(free).unwrap_or(gamma),
                    free.misfit_after,
                    free.gamma_shift_sigma.unwrap_or(0.0).abs(),
                    calibrated(p)
                ));
            }
            ("not_explained", None, BTreeMap::new())
        }
    };
    // Not explained: the measurement, among those simulated, that would best tell the two
    // leading candidates apart (issue #15, item 5).
    if verdict == "not_explained"
        && separations.is_empty()
        && let [first, second, ..] = reports.as_slice()
    {
        let (a, b) = (
            explanation(&fits.candidates, first, gamma),
            explanation(&fits.candidates, second, gamma),
        );
        separations.push(
            match separation(rec, groups, &base.spread, &recorded, &a, &b, gamma) {
                Some((d, line)) if d < 1.0 => format!(
                    "No measurement simulated here tells the leading candidates, {} and {}, \
                     apart: at their fitted values they differ by at most {d:.1} simulation \
                     spreads (at {}); a measurement of another kind is needed.",
                    first.name, second.name, line.where_
                ),
                Some((_, line)) => format!("The leading candidates: {}", line.text),
                None => format!(
                    "The leading candidates: {}",
                    separating_text(None, &first.name, &second.name)
                ),
            },
        );
    }
    summary.extend(separations.iter().cloned());
    let separating = separations.into_iter().next();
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
    Decision {
        verdict,
        mechanism,
        parameters,
        separating,
        summary,
        ranked: reports,
        edge_candidate,
    }
}

/// The name of γ moving freely in its box (the old physics without the calibration's prior) as
/// an explanation of the recordings.
const GAMMA_MOVING: &str = "γ moving";

/// A fitted model as an explanation of the recordings: its name, surface, θ and γ.
struct Explanation<'a> {
    name: &'a str,
    surface: &'a Surface,
    theta: f64,
    gamma: f64,
}

/// A candidate's row `r` as an explanation (its surface among `candidates`).
fn explanation<'a>(
    candidates: &'a [CandidateFit],
    r: &'a CandidateReport,
    g0: f64,
) -> Explanation<'a> {
    let c = candidates
        .iter()
        .find(|c| c.mechanism.name() == r.name)
        .unwrap();
    let p = c.mechanism.entry().parameters[0].name;
    Explanation {
        name: &r.name,
        surface: &c.surface,
        theta: r.parameters[p].value,
        gamma: r.parameters.get(SURFACE_ENERGY).map_or(g0, |f| f.value),
    }
}

/// The sentence of [`separation`] ("To separate a from b: measure …"), empty without one.
/// The sentence of a separation, or, where every measurement simulated is recorded already,
/// that one of another kind is needed to tell `a` from `b`.
fn separating_text(s: Option<(f64, Separation)>, a: &str, b: &str) -> String {
    s.map(|(_, s)| s.text).unwrap_or_else(|| {
        format!(
            "Every measurement simulated here is recorded already, so none can tell {a} from \
             {b} further: a measurement of another kind is needed."
        )
    })
}

/// Where two explanations differ most: the sentence, and the measurement and condition alone.
struct Separation {
    text: String,
    where_: String,
}

/// The measurement (among those simulated, the baseline's spread keys, and not `recorded`
/// already: a recorded one is what both explanations were fitted to) where two fitted
/// explanations differ most, in units of the simulation's replicate spread (at least the
/// measurement noise of its observable), with that distance. `None` when every measurement
/// simulated is recorded.
fn separation(
    rec: &Recordings,
    groups: &[Group],
    spread: &BTreeMap<Key, Spread>,
    recorded: &BTreeSet<Key>,
    a: &Explanation,
    b: &Explanation,
    g0: f64,
) -> Option<(f64, Separation)> {
    let (sa, ta, ga) = (a.surface, a.theta, a.gamma);
    let (sb, tb, gb) = (b.surface, b.theta, b.gamma);
    let mut best: Option<(f64, Separation)> = None;
    for (&(gi, obs, j), sp) in spread.iter().filter(|(k, _)| !recorded.contains(k)) {
        let floor = obs.measurement_noise();
        let s = sp.sd.max(floor);
        let set = groups[gi].gamma_is_set();
        let la = if set { 0.0 } else { (ga / g0).ln() };
        let lb = if set { 0.0 } else { (gb / g0).ln() };
        let ya = sa.eval(&(gi, obs, j), ta, la);
        let yb = sb.eval(&(gi, obs, j), tb, lb);
        let d = (ya - yb).abs() / s;
        if best.as_ref().is_none_or(|(x, _)| d > *x) {
            let where_ = format!(
                "{} at {}",
                match model::curve_x(rec, &groups[gi]).ok().flatten() {
                    Some(x) if obs.is_curve() => format!("{} at x = {:.3e} m", obs.name(), x[j]),
                    _ => obs.name().to_string(),
                },
                residuals::conditions_in_words(&groups[gi].conditions),
            );
            let text = format!(
                "To separate {} from {}: measure {where_} ({} predicts {ya:.4}, {} {yb:.4}; \
                 {d:.1} simulation spreads apart).",
                a.name, b.name, a.name, b.name
            );
            best = Some((d, Separation { text, where_ }));
        }
    }
    best
}

// ---------------------------------------------------------------- report

/// Writes `report.json`, `report.md` and the figure `fit.svg` into `out`.
pub fn write_report(r: &Report, fits: &Fits, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("report.json"), serde_json::to_vec_pretty(r)?)?;
    let mut md = String::new();
    md.push_str("# Discovery report\n\n");
    for s in &r.summary {
        md.push_str(&format!("{s}\n\n"));
    }
    md.push_str(&format!(
        "Verdict: **{}**. {} observations; calibrated γ = {:.3e} J/m²; {} replicate seeds; {} simulations; profile `{}` ({}); {:.0} s wall time, {:.0} s of simulation job time (each run when it ran).\n\n## Where the baseline misses\n\n",
        r.verdict,
        r.observations,
        r.calibrated_gamma,
        r.replicates,
        r.simulations,
        r.profile,
        r.sizes
            .iter()
            .map(|g| format!("{} {}: {} particles", g.experiment, g.observations.join(", "), g.particles))
            .collect::<Vec<_>>()
            .join("; "),
        r.wall_seconds,
        r.simulation_seconds
    ));
    for p in &r.pattern {
        md.push_str(&format!("- {p}\n"));
    }
    if let Some(b) = &r.budget {
        md.push_str(&format!(
            "\n## What the search spent\n\n{} simulations against {} for every candidate's full 3 × 3 design. Every candidate was screened (its mechanism on at the top of its range, at the calibrated γ: a surface linear in its parameter); refined to the full design, in this order: {}; left at the screen{}: {}.\n",
            r.simulations,
            b.full_design_simulations,
            if b.refined.is_empty() { "none".to_string() } else { b.refined.join(", ") },
            if b.settled_at_screens.is_empty() {
                format!(", trailing the best refined candidate by at least {:.1} in AIC", b.slack)
            } else {
                String::new()
            },
            if b.screened.is_empty() { "none".to_string() } else { b.screened.join(", ") },
        ));
        if !b.settled_at_screens.is_empty() {
            md.push_str(&format!(
                "\nThe search stopped before refining further: no candidate could become an acceptable fit (χ² ≤ {:.1} at its degrees of freedom), so no refinement could change the verdict. The least χ² each could reach, a screened one allowing its mechanism up to {REACH_ALLOWANCE} × its screen's effect anywhere in the γ box: {}.\n",
                b.settled_at_screens[0].acceptable_below,
                b.settled_at_screens
                    .iter()
                    .map(|r| format!("{} {:.1}", r.candidate, r.chi2))
                    .collect::<Vec<_>>()
                    .join(", "),
            ));
        }
        for w in &b.widened {
            md.push_str(&format!(
                "\n{}: its fit was pinned at {}, the top of the range explored (Δχ² = {:.1} against γ only), so its range was widened to {} and its full design run there.\n",
                w.candidate,
                short(w.fitted),
                w.delta_chi2,
                short(w.to),
            ));
        }
        for l in &b.lowered {
            md.push_str(&format!(
                "\n{}: its screen at {} measured nothing at {}, so its range was cut to its lower half, up to {}, and it was screened there; it is explored on the cut range only.{}\n",
                l.candidate,
                short(l.from),
                l.failed.join("; "),
                short(l.to),
                if l.measured.is_empty() {
                    String::new()
                } else {
                    format!(
                        " Where it did not fail, the screen at {} measured: {}.",
                        short(l.from),
                        l.measured.join("; ")
                    )
                },
            ));
        }
    }
    md.push_str("\n## Candidates, ranked by AIC\n\n| candidate | design | fitted values (interval) | χ² before | χ² after | Δχ² | held-out RMS z | AIC | BIC | acceptable | at the edge of the range |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    for c in r
        .candidates
        .iter()
        .chain(std::iter::once(&r.gamma_only))
        .chain(r.gamma_free.as_ref())
    {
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
        let edges: Vec<String> = c.at_edge.iter().map(EdgeFlag::describe).collect();
        md.push_str(&format!(
            "| {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.2} | {:.1} | {:.1} | {} | {} |\n",
            c.name,
            match c.design {
                Some(DesignStage::Screen) => "screen",
                Some(DesignStage::LowScreen) => "screen, range cut",
                Some(DesignStage::Full) => "full",
                None => "–",
            },
            vals.join("; "),
            c.misfit_before,
            c.misfit_after,
            c.delta_chi2,
            c.heldout_error,
            c.criterion,
            c.bic,
            if c.acceptable { "yes" } else { "no" },
            if edges.is_empty() {
                "no".to_string()
            } else {
                edges.join("; ")
            }
        ));
    }
    md.push_str(&format!(
        "\nThreshold on Δχ²: {:.2} (99th percentile of the largest Δχ² over candidates in 400 data sets drawn from the γ-only fit).\n",
        r.threshold_delta_chi2
    ));
    if let Some(p) = &r.gamma_prior {
        md.push_str(&format!(
            "\nCalibration prior on γ: ln γ ~ N(ln {:.3e}, {:.3}²), 68 % interval [{:.3e}, {:.3e}] J/m²; every fit where γ is free carries it (χ² counts the calibration as one more measurement). `gamma_free` is the γ-only refit without it.\n",
            p.gamma, p.sigma_ln, p.interval[0], p.interval[1]
        ));
    }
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
        .and_then(|n| fits.candidates.iter().find(|c| c.mechanism.name() == n));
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
    for ob in &fits.obs {
        let base = fits.null.eval(&ob.key, 0.0, 0.0);
        let improved = match best {
            Some(b) => {
                let c = r
                    .candidates
                    .iter()
                    .find(|c| c.name == b.mechanism.name())
                    .unwrap();
                pred(&b.surface, c, Some(b.mechanism), ob)
            }
            None => pred(&fits.null, &r.gamma_only, None, ob),
        };
        rows.push((
            ob.id.clone(),
            (base - ob.recorded) / ob.sigma,
            (improved - ob.recorded) / ob.sigma,
        ));
    }
    Ok(super::plot::discovery_svg(
        &out.join("fit.svg"),
        &rows,
        &format!(
            "recordings (0 ± 1) vs baseline and {} — verdict {}",
            r.mechanism.as_deref().unwrap_or("γ-only refit"),
            r.verdict
        ),
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discrepancy::recordings::{Conditions, Setup, VERSION};

    /// The calibrated γ, the threshold on Δχ², and the candidate: μ_r on [0, 0.3], off 0.
    const G0: f64 = 1e-4;
    const THRESHOLD: f64 = 5.0;
    const M: Mechanism = Mechanism::RollingResistance;

    fn key(j: usize) -> Key {
        (0, Observable::AreaRatio, j)
    }

    /// One group with γ free and four observations: observation 0 measures ℓ (surface y = ℓ,
    /// σ = 0.05) and is recorded at `ell`; observations 1–3 measure θ (the candidate's surface
    /// y = θ, the γ-only surface y = 0; σ = 0.01) and are recorded at `theta`. So the fitted ℓ
    /// is `ell` and the fitted θ is `theta`, each clipped to its box (without a prior).
    fn case(theta: f64, ell: f64) -> Fits {
        case_with(theta, ell, None)
    }

    /// The surface terms y = ℓ and y = θ.
    const IN_ELL: [f64; 6] = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    const IN_THETA: [f64; 6] = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0];

    /// The four observations of `case` (0 recorded at `ell`, 1–3 at `theta`) and the γ-only
    /// surface (y = ℓ at observation 0, 0 elsewhere).
    fn observed(theta: f64, ell: f64) -> (Vec<Obs>, Surface) {
        let obs: Vec<Obs> = (0..4)
            .map(|j| Obs {
                id: format!("o{j}"),
                key: key(j),
                recorded: if j == 0 { ell } else { theta },
                sigma: if j == 0 { 0.05 } else { 0.01 },
                gamma_set: false,
            })
            .collect();
        let null = Surface {
            coef: (0..4)
                .map(|j| (key(j), if j == 0 { IN_ELL } else { [0.0; 6] }))
                .collect(),
            theta: None,
        };
        (obs, null)
    }

    /// `case` with the calibration's prior `prior`.
    fn case_with(theta: f64, ell: f64, prior: Option<Prior>) -> Fits {
        let (obs, null) = observed(theta, ell);
        let (in_ell, in_theta) = (IN_ELL, IN_THETA);
        let p = &M.entry().parameters[0];
        let cand = Surface {
            coef: (0..4)
                .map(|j| (key(j), if j == 0 { in_ell } else { in_theta }))
                .collect(),
            theta: Some((p.off.min(p.min), p.max)),
        };
        fit_on_surfaces(obs, 1, G0, prior, null, vec![(M, cand, Scatter::new())])
    }

    fn decide_on(fits: &Fits) -> Decision {
        decide_with(fits, BTreeMap::new())
    }

    /// `decide` on one rake group without conditions, with the baseline's `spread`.
    fn decide_with(fits: &Fits, spread: BTreeMap<Key, Spread>) -> Decision {
        let rec = Recordings {
            version: VERSION,
            description: None,
            observations: Vec::new(),
        };
        let groups = [Group {
            experiment: "rake".into(),
            conditions: Conditions::default(),
            setup: Setup::default(),
            observations: Vec::new(),
        }];
        let base = Baseline {
            spread,
            not_reproduced: Vec::new(),
            dropped: BTreeSet::new(),
            pattern: Vec::new(),
        };
        decide(&rec, &groups, &base, fits, THRESHOLD, G0)
    }

    fn mu_r(r: &CandidateReport) -> f64 {
        r.parameters[M.entry().parameters[0].name].value
    }

    /// Two candidates, neither fitting: the verdict is `not_explained`, and the summary names
    /// the simulated measurement where the two leading candidates, at their fitted values,
    /// differ most.
    #[test]
    fn not_explained_names_the_measurement_that_separates_the_leading_candidates() {
        // Observation 0 measures ℓ; 1–3 are recorded at 5, far beyond what either reaches.
        let (obs, null) = observed(5.0, 0.0);
        // Rolling resistance (μ_r ≤ 0.3) moves observations 1–3 by θ; wall friction (r ≤ 1)
        // moves 1 and 2 by θ and leaves 3. Two measurements are simulated but not recorded:
        // 4, which both move by θ, and 5, which only rolling resistance moves.
        let surface = |m: Mechanism, moves: &[usize]| {
            let p = &m.entry().parameters[0];
            Surface {
                coef: (0..6)
                    .map(|j| {
                        let c = match j {
                            0 => IN_ELL,
                            j if moves.contains(&j) => IN_THETA,
                            _ => [0.0; 6],
                        };
                        (key(j), c)
                    })
                    .collect(),
                theta: Some((p.off.min(p.min), p.max)),
            }
        };
        let wall = Mechanism::WallFriction;
        let fits = fit_on_surfaces(
            obs,
            1,
            G0,
            None,
            null,
            vec![
                (M, surface(M, &[1, 2, 3, 4, 5]), Scatter::new()),
                (wall, surface(wall, &[1, 2, 4]), Scatter::new()),
            ],
        );
        let spread: BTreeMap<Key, Spread> = (0..6)
            .map(|j| {
                let sp = Spread {
                    mean: 0.0,
                    sd: 0.01,
                    seed1: 0.0,
                };
                (key(j), sp)
            })
            .collect();
        let d = decide_with(&fits, spread.clone());
        assert_eq!(d.verdict, "not_explained");
        // Both end at the top of their ranges: wall friction (1 at observations 1 and 2, 0 at
        // 3) leads rolling resistance (0.3 at each). They differ most at 1 and 2 (0.7 apart),
        // but those are recorded, so fitted to; among the unrecorded ones, at 4: 70 spreads.
        let sep = d.separating.as_deref().unwrap();
        assert!(
            sep.starts_with(
                "The leading candidates: To separate wall_friction from rolling_resistance: \
                 measure area_ratio at "
            ) && sep.contains("wall_friction predicts 1.0000, rolling_resistance 0.3000; 70.0 simulation spreads apart"),
            "{sep}"
        );
        assert_eq!(d.summary.last().map(String::as_str), Some(sep));
        // Only the recorded measurements simulated: none can separate them further.
        let recorded_only: BTreeMap<Key, Spread> = spread
            .iter()
            .filter(|(k, _)| k.2 < 4)
            .map(|(k, v)| (*k, *v))
            .collect();
        let sep = decide_with(&fits, recorded_only).separating.unwrap();
        assert_eq!(
            sep,
            "The leading candidates: Every measurement simulated here is recorded already, so \
             none can tell wall_friction from rolling_resistance further: a measurement of \
             another kind is needed."
        );
        // Spreads so wide that no simulated measurement tells them apart: said so.
        let wide: BTreeMap<Key, Spread> = spread
            .into_iter()
            .map(|(k, mut sp)| {
                sp.sd = 1.0;
                (k, sp)
            })
            .collect();
        let d = decide_with(&fits, wide);
        let sep = d.separating.unwrap();
        assert!(
            sep.starts_with(
                "No measurement simulated here tells the leading candidates, wall_friction and \
                 rolling_resistance, apart: at their fitted values they differ by at most 0.7 \
                 simulation spreads (at area_ratio at "
            ),
            "{sep}"
        );
    }

    #[test]
    fn a_candidate_pinned_at_the_top_of_its_range_is_not_named() {
        // The recordings want μ_r = 0.302, beyond the range's top 0.3: the fit stops at 0.3,
        // fits acceptably (χ² = 3 × 0.2² = 0.12) and beats γ alone by far, but is not named.
        let fits = case(0.302, 0.0);
        let c = &fits.candidates[0].report;
        assert!(c.acceptable && c.delta_chi2 > 100.0, "{c:?}");
        assert_eq!(mu_r(c), 0.3);
        assert_eq!(
            c.at_edge,
            vec![EdgeFlag {
                parameter: "mu_r".into(),
                value: 0.3,
                edge: 0.3,
                range: [0.0, 0.3],
                unit: "-".into(),
                range_cut: false,
                at_limit: false,
            }]
        );
        let d = decide_on(&fits);
        assert_eq!(d.verdict, "not_explained");
        assert_eq!(d.mechanism, None);
        assert!(d.parameters.is_empty());
        let e = d.edge_candidate.expect("the pinned candidate is reported");
        assert_eq!(e.name, "rolling_resistance");
        assert_eq!(e.parameters["mu_r"].value, 0.3);
        let s = d.summary.join(" ");
        assert!(
            s.contains("mu_r = 0.3, at the upper end of the range explored [0, 0.3]")
                && s.contains("a wider range must be simulated before it can be named")
                && s.contains(&format!("Δχ² = {:.1}", c.delta_chi2)),
            "{s}"
        );
        // The same on a range the search cut to [0, 0.15] (runs above it failed): pinned at
        // the cut top, which a wider range cannot simply move.
        let (obs, null) = observed(0.152, 0.0);
        let cut = Surface {
            coef: (0..4)
                .map(|j| (key(j), if j == 0 { IN_ELL } else { IN_THETA }))
                .collect(),
            theta: Some((0.0, 0.15)),
        };
        let fits = fit_on_surfaces(obs, 1, G0, None, null, vec![(M, cut, Scatter::new())]);
        let e = &fits.candidates[0].report.at_edge[0];
        assert!(e.range_cut && e.range == [0.0, 0.15], "{e:?}");
        let s = decide_on(&fits).summary.join(" ");
        assert!(
            s.contains("mu_r = 0.15, at the upper end of the range explored [0, 0.15]")
                && s.contains("the model's runs failed above it (the range was cut there)"),
            "{s}"
        );
        // One grid step below the top (0.295) is inside: χ² rises towards the end.
        let d = decide_on(&case(0.295, 0.0));
        assert_eq!(
            (d.verdict, d.mechanism.as_deref()),
            ("found", Some("rolling_resistance"))
        );
        let d = decide_on(&case(0.29, 0.0));
        assert_eq!(
            (d.verdict, d.mechanism.as_deref()),
            ("found", Some("rolling_resistance"))
        );
    }

    /// `case` with the candidate explored on [0, `hi`] (a range the search widened).
    fn case_on(theta: f64, hi: f64) -> Fits {
        let (obs, null) = observed(theta, 0.0);
        let cand = Surface {
            coef: (0..4)
                .map(|j| (key(j), if j == 0 { IN_ELL } else { IN_THETA }))
                .collect(),
            theta: Some((0.0, hi)),
        };
        fit_on_surfaces(obs, 1, G0, None, null, vec![(M, cand, Scatter::new())])
    }

    /// A refined candidate pinned at the top of its range, with strong support, has its range
    /// widened (the span doubled, capped at the parameter's limit); on the wider range its
    /// interior minimum is named; pinned at the limit it is refused, saying why.
    #[test]
    fn a_pinned_leader_is_widened_up_to_its_limit_and_then_named_or_refused() {
        // μ_r: range [0, 0.3], limit 0.5. The recordings want 0.45.
        let p = M.entry().parameters[0].clone();
        assert_eq!((p.max, p.limit), (0.3, 0.5));
        let fits = case(0.45, 0.0);
        let r = fits.candidates[0].report.clone();
        assert!(r.delta_chi2 > WIDEN_MIN_DELTA_CHI2 && theta_at_edge(&r).is_some());
        let (mut tops, mut n) = (vec![0.3], vec![0]);
        let full = [DesignStage::Full];
        let w = widen_pinned(&[M], &[&r], &full, &mut tops, &mut n).expect("widened");
        // Doubling the span would reach 0.6; the limit caps it at 0.5.
        assert_eq!(
            (w.from, w.to, w.fitted, tops[0], n[0]),
            (0.3, 0.5, 0.3, 0.5, 1)
        );
        // The tops the dry run costs: the same rule, once and twice.
        let all = Mechanism::ALL;
        assert_eq!(widened_tops(&all, 0), catalog_tops(&all));
        assert_eq!(widened_tops(&all, 1), [0.5, 2.0, 0.5, 1.0, 2.0]);
        assert_eq!(widened_tops(&all, 2), widened_tops(&all, 1));
        assert_eq!(w.candidate, "rolling_resistance");
        // Not widened: a screened leader (refined first), weak support, the widenings spent,
        // a range cut where runs failed.
        let (mut t, mut k) = (vec![0.3], vec![0]);
        assert!(widen_pinned(&[M], &[&r], &[DesignStage::Screen], &mut t, &mut k).is_none());
        let mut weak = r.clone();
        weak.delta_chi2 = WIDEN_MIN_DELTA_CHI2 - 0.1;
        assert!(widen_pinned(&[M], &[&weak], &full, &mut t, &mut k).is_none());
        let mut spent = vec![MAX_WIDENINGS];
        assert!(widen_pinned(&[M], &[&r], &full, &mut t, &mut spent).is_none());
        let cut = case_on(0.152, 0.15);
        let rc = cut.candidates[0].report.clone();
        assert!(widen_pinned(&[M], &[&rc], &full, &mut [0.15], &mut k).is_none());
        assert_eq!((t[0], k[0]), (0.3, 0));
        // Of two candidates the leader (lowest AIC) is the one widened, at its own index.
        let mut far = r.clone();
        far.criterion += 50.0;
        far.at_edge.clear();
        let (mut t2, mut k2) = (vec![0.3, 1.0], vec![0, 0]);
        let two = [M, Mechanism::WallFriction];
        let w = widen_pinned(&two, &[&far, &r], &[DesignStage::Full; 2], &mut t2, &mut k2);
        assert_eq!(
            w.map(|w| (w.candidate, w.to)),
            Some(("wall_friction".into(), 2.0))
        );
        assert_eq!((t2, k2), (vec![0.3, 2.0], vec![0, 1]));

        // On the widened range [0, 0.5] the minimum at 0.45 is interior: named.
        let d = decide_on(&case_on(0.45, 0.5));
        assert_eq!(
            (d.verdict, d.mechanism.as_deref()),
            ("found", Some("rolling_resistance"))
        );
        assert!(
            (d.parameters["mu_r"].value - 0.45).abs() < 0.01,
            "{:?}",
            d.parameters
        );
        // Wanting 0.6, beyond the limit: pinned at 0.5, not widened again, refused as such.
        let fits = case_on(0.6, 0.5);
        let r = fits.candidates[0].report.clone();
        let e = theta_at_edge(&r).expect("pinned").clone();
        assert!(e.at_limit && !e.range_cut && e.range == [0.0, 0.5], "{e:?}");
        assert!(widen_pinned(&[M], &[&r], &full, &mut [0.5], &mut [1]).is_none());
        let d = decide_on(&fits);
        assert_eq!(d.verdict, "not_explained");
        let s = d.summary.join(" ");
        assert!(
            s.contains("mu_r = 0.5, at the upper end of the range explored [0, 0.5]")
                && s.contains("the largest value the model allows for it"),
            "{s}"
        );
        // The report's sentence for a widening.
        let notes = widened_range_notes(&[WidenedRange {
            candidate: "rolling_resistance".into(),
            from: 0.3,
            to: 0.5,
            fitted: 0.3,
            delta_chi2: 123.4,
        }]);
        assert_eq!(
            notes,
            [
                "rolling_resistance's fit was pinned at mu_r = 0.3, the top of the range explored \
              (Δχ² = 123.4 against the γ-only refit): its range was widened to [0, 0.5] and its \
              full design run there."
            ]
        );
    }

    #[test]
    fn a_candidate_with_an_interior_minimum_is_found() {
        let fits = case(0.15, 0.0);
        let c = &fits.candidates[0].report;
        assert!(
            (mu_r(c) - 0.15).abs() < 1e-12 && c.at_edge.is_empty(),
            "{c:?}"
        );
        let d = decide_on(&fits);
        assert_eq!(d.verdict, "found");
        assert_eq!(d.mechanism.as_deref(), Some("rolling_resistance"));
        assert!(d.edge_candidate.is_none());
        assert!(
            d.summary[0].starts_with("Found: rolling_resistance"),
            "{:?}",
            d.summary
        );
        assert_eq!(d.summary.len(), 1, "{:?}", d.summary);
        // Found with γ pinned at the top of its box: named, with the γ called no finding.
        let d = decide_on(&case(0.15, 0.7));
        assert_eq!(d.verdict, "found");
        assert!(
            d.summary[1].contains("surface_energy = 2.000e-4 J/m^2, at the upper end"),
            "{:?}",
            d.summary
        );
    }

    #[test]
    fn gamma_only_at_the_edge_of_its_box_is_not_nothing_missing() {
        // Nothing for a candidate to add (θ recorded at off), and γ alone fits acceptably, but
        // only at ℓ = ln 2, the top of its box (the recordings want 0.7).
        let fits = case(0.0, 0.7);
        assert!(fits.gamma_only.acceptable);
        assert_eq!(fits.gamma_only.at_edge.len(), 1);
        assert!(fits.gamma_only.at_edge[0].is_gamma());
        let d = decide_on(&fits);
        assert_eq!(d.verdict, "not_explained");
        assert_eq!(d.mechanism, None);
        assert_eq!(
            d.edge_candidate.map(|e| e.name).as_deref(),
            Some("gamma_only")
        );
        assert!(
            d.summary[0]
                .contains("only with γ at the edge of its box, surface_energy = 2.000e-4 J/m^2"),
            "{:?}",
            d.summary
        );
        // Inside the box (ℓ = 0.3): nothing missing, as before.
        let d = decide_on(&case(0.0, 0.3));
        assert_eq!(d.verdict, "nothing_missing");
        assert!(d.edge_candidate.is_none());
    }

    #[test]
    fn a_flat_gamma_at_the_edge_is_not_pinned() {
        // Recordings no γ moves (every surface flat in ℓ): the grid minimum falls on the first
        // point, ℓ = −ln 2, but the interval spans the box and holds the calibrated γ, so the
        // edge means nothing and the calibrated physics fits: nothing missing.
        let obs: Vec<Obs> = (0..4)
            .map(|j| Obs {
                id: format!("o{j}"),
                key: key(j),
                recorded: 0.0,
                sigma: 0.05,
                gamma_set: false,
            })
            .collect();
        let flat = |theta: bool| Surface {
            coef: (0..4)
                .map(|j| {
                    let c = if theta && j > 0 {
                        [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
                    } else {
                        [0.0; 6]
                    };
                    (key(j), c)
                })
                .collect(),
            theta: theta.then(|| {
                let p = &M.entry().parameters[0];
                (p.off.min(p.min), p.max)
            }),
        };
        let fits = fit_on_surfaces(
            obs,
            1,
            G0,
            None,
            flat(false),
            vec![(M, flat(true), Scatter::new())],
        );
        let g = &fits.gamma_only.parameters[SURFACE_ENERGY];
        assert!(
            g.lo <= G0 && G0 <= g.hi,
            "the interval holds the calibrated γ: {g:?}"
        );
        assert!(
            fits.gamma_only.at_edge.is_empty(),
            "{:?}",
            fits.gamma_only.at_edge
        );
        assert_eq!(decide_on(&fits).verdict, "nothing_missing");
    }

    /// The report of a decision on `fits`, written into a fresh directory.
    fn written(fits: &Fits, d: Decision) -> (tempfile::TempDir, Report) {
        let report = Report {
            verdict: d.verdict.into(),
            mechanism: d.mechanism,
            parameters: d.parameters,
            candidates: d.ranked,
            gamma_only: fits.gamma_only.clone(),
            gamma_free: fits.gamma_free.clone(),
            gamma_prior: fits.prior.map(|p| GammaPrior {
                gamma: G0,
                sigma_ln: p.sigma_ln,
                interval: [G0 * (-p.sigma_ln).exp(), G0 * p.sigma_ln.exp()],
            }),
            threshold_delta_chi2: THRESHOLD,
            observations: fits.obs.len(),
            pattern: Vec::new(),
            summary: d.summary,
            separating_measurement: d.separating,
            edge_candidate: d.edge_candidate,
            not_reproduced: Vec::new(),
            simulations: 0,
            budget: None,
            calibrated_gamma: G0,
            replicates: 5,
            profile: "test".into(),
            sizes: Vec::new(),
            wall_seconds: 0.0,
            simulation_seconds: 0.0,
        };
        let dir = tempfile::tempdir().unwrap();
        write_report(&report, fits, dir.path()).unwrap();
        (dir, report)
    }

    #[test]
    fn the_report_with_a_prior_records_it_and_gamma_moving_freely() {
        let fits = case_with(0.0, 0.3, Some(Prior { sigma_ln: 0.1 }));
        let (dir, _) = written(&fits, decide_on(&fits));
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap())
                .unwrap();
        assert_eq!(json["gamma_prior"]["sigma_ln"], 0.1);
        assert_eq!(json["gamma_prior"]["gamma"], G0);
        assert_eq!(json["gamma_free"]["name"], "gamma_free");
        let z = json["gamma_only"]["gamma_shift_sigma"].as_f64().unwrap();
        assert!(z > 2.0 && z < 2.5, "{z}");
        let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
        assert!(
            md.contains("\n| gamma_free | – | surface_energy = "),
            "{md}"
        );
        assert!(
            md.contains("Calibration prior on γ: ln γ ~ N(ln 1.000e-4, 0.100²)"),
            "{md}"
        );
        // Without a prior, neither appears.
        let fits = case(0.0, 0.3);
        let (dir, _) = written(&fits, decide_on(&fits));
        let text = std::fs::read_to_string(dir.path().join("report.json")).unwrap();
        assert!(
            !text.contains("gamma_prior") && !text.contains("gamma_free"),
            "{text}"
        );
        let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
        assert!(!md.contains("gamma_free") && !md.contains("Calibration prior"));
    }

    #[test]
    fn the_report_table_shows_the_edge() {
        let fits = case(0.302, 0.0);
        let (dir, _) = written(&fits, decide_on(&fits));
        let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
        let row = md
            .lines()
            .find(|l| l.starts_with("| rolling_resistance |"))
            .unwrap();
        assert!(
            row.ends_with("| mu_r = 0.3, at the upper end of the range explored [0, 0.3] |"),
            "{row}"
        );
        let row = md
            .lines()
            .find(|l| l.starts_with("| gamma_only |"))
            .unwrap();
        assert!(row.ends_with("| no |"), "{row}");
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap())
                .unwrap();
        assert_eq!(json["edge_candidate"]["name"], "rolling_resistance");
        assert_eq!(json["candidates"][0]["at_edge"][0]["edge"], 0.3);
        // Rows without an edge carry no `at_edge` key (as before).
        assert!(json["gamma_only"].get("at_edge").is_none());
    }

    #[test]
    fn a_gamma_interval_gives_the_sigma_of_ln_gamma() {
        assert_eq!(gamma_sigma_ln(&[], G0).unwrap(), None);
        let s = gamma_sigma_ln(&[5e-5, 2e-4], G0).unwrap().unwrap();
        assert!((s - std::f64::consts::LN_2).abs() < 1e-15, "{s}");
        for (given, says) in [
            (vec![2e-4, 5e-5], "LO must be below HI"),
            (vec![1e-4, 1e-4], "LO must be below HI"),
            (vec![0.0, 2e-4], "positive"),
            (vec![-1e-5, 2e-4], "positive"),
            (vec![1e-5, 5e-5], "must hold the calibrated γ = 1.000e-4"),
            (vec![1e-4], "give two values"),
        ] {
            let e = gamma_sigma_ln(&given, G0).unwrap_err().to_string();
            assert!(
                e.starts_with("--gamma-interval ") && e.contains(says),
                "{e}"
            );
        }
    }

    #[test]
    fn with_a_prior_gamma_moved_far_from_the_calibration_is_a_mismatch() {
        // The recordings need ℓ = 0.5; the calibration says σ of ln γ = 0.1. With the prior,
        // γ alone cannot fit (ℓ pulled to 0.4, χ² ≈ 4 + 16 for 4 observations and the
        // calibration): not explained, and the summary names how many σ γ would have to move.
        let prior = Some(Prior { sigma_ln: 0.1 });
        let fits = case_with(0.0, 0.5, prior);
        let z = fits.gamma_only.gamma_shift_sigma.unwrap();
        assert!((z - 4.0).abs() < 0.2, "{z}");
        let free = fits.gamma_free.as_ref().unwrap();
        assert!(
            free.acceptable && free.gamma_shift_sigma.unwrap() > 4.5,
            "{free:?}"
        );
        let d = decide_on(&fits);
        assert_eq!(d.verdict, "not_explained");
        let s = d.summary.join(" ");
        assert!(
            s.contains(&format!(
                "{:.1} σ from the calibrated γ_cal = 1.000e-4 J/m² (68 % interval",
                free.gamma_shift_sigma.unwrap()
            )),
            "{s}"
        );
        // A smaller move (the recordings need ℓ = 0.3; the fit takes ℓ ≈ 0.23, 2.3 σ) fits
        // acceptably, but more than 2 σ from the calibration is still not `nothing_missing`.
        let fits = case_with(0.0, 0.3, prior);
        assert!(fits.gamma_only.acceptable, "{:?}", fits.gamma_only);
        let z = fits.gamma_only.gamma_shift_sigma.unwrap();
        assert!(z > 2.0 && z < 2.5, "{z}");
        let d = decide_on(&fits);
        assert_eq!(d.verdict, "not_explained");
        assert!(
            d.summary[0].starts_with(&format!(
                "Not explained: the old physics fits only with γ = {:.3e} J/m², {z:.1} σ from the \
                 calibrated γ_cal = 1.000e-4 J/m²",
                G0 * (z * 0.1).exp()
            )),
            "{:?}",
            d.summary
        );
        // Within 2 σ (ℓ = 0.1 needed): nothing missing.
        assert_eq!(
            decide_on(&case_with(0.0, 0.1, prior)).verdict,
            "nothing_missing"
        );
    }

    #[test]
    fn without_a_prior_the_same_recordings_are_decided_as_before() {
        // The recordings of the test above without the prior: γ moves freely to ℓ ≈ 0.5,
        // inside its box, and fits; nothing is missing, in the one sentence as before.
        let fits = case(0.0, 0.5);
        assert!(fits.gamma_free.is_none() && fits.gamma_only.gamma_shift_sigma.is_none());
        assert!(fits.gamma_only.at_edge.is_empty());
        let d = decide_on(&fits);
        assert_eq!(d.verdict, "nothing_missing");
        assert_eq!(
            d.summary,
            vec![format!(
                "No missing physics detected: the old physics with γ refitted fits (χ² {:.1} for \
                 4 observations), and no candidate improves it by more than the threshold 5.0.",
                fits.gamma_only.misfit_after
            )]
        );
        // The prior's fields stay out of report.json.
        let row = serde_json::to_value(&fits.gamma_only).unwrap();
        assert!(row.get("gamma_shift_sigma").is_none() && row.get("at_edge").is_none());
    }

    /// Four observations that a mechanism (y = θ + ℓ) and γ (y = ℓ) move alike, recorded at
    /// 0.2 (σ = 0.01), and a fifth measurement, of mean z/d, that the runs make but the
    /// recordings lack, where they move apart (y = θ − ℓ against y = −ℓ).
    fn alike(prior: Option<Prior>) -> (Fits, BTreeMap<Key, Spread>) {
        let apart: Key = (0, Observable::MeanZOverD, 0);
        let obs: Vec<Obs> = (0..4)
            .map(|j| Obs {
                id: format!("o{j}"),
                key: key(j),
                recorded: 0.2,
                sigma: 0.01,
                gamma_set: false,
            })
            .collect();
        let p = &M.entry().parameters[0];
        let mut null = BTreeMap::new();
        let mut cand = BTreeMap::new();
        for j in 0..4 {
            null.insert(key(j), [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
            cand.insert(key(j), [0.0, 1.0, 1.0, 0.0, 0.0, 0.0]);
        }
        null.insert(apart, [0.0, 0.0, -1.0, 0.0, 0.0, 0.0]);
        cand.insert(apart, [0.0, 1.0, -1.0, 0.0, 0.0, 0.0]);
        let spread = (0..4)
            .map(key)
            .chain([apart])
            .map(|k| {
                let sp = Spread {
                    mean: 0.0,
                    sd: 0.01,
                    seed1: 0.0,
                };
                (k, sp)
            })
            .collect();
        let null = Surface {
            coef: null,
            theta: None,
        };
        let cand = Surface {
            coef: cand,
            theta: Some((p.off.min(p.min), p.max)),
        };
        let fits = fit_on_surfaces(obs, 1, G0, prior, null, vec![(M, cand, Scatter::new())]);
        (fits, spread)
    }

    #[test]
    fn a_mechanism_and_gamma_moving_that_fit_alike_are_both_named_with_what_separates_them() {
        // A narrow calibration (σ of ln γ = 0.02): γ alone with it cannot reach 0.2, the
        // mechanism can (θ = 0.2 at the calibrated γ), and so can γ moving freely, with an AIC
        // within 2 of the mechanism's. Found, but the summary says both explain the data and
        // names the mean z/d, where they differ by 0.4 (20 spreads of 0.02, its noise floor).
        let (fits, spread) = alike(Some(Prior { sigma_ln: 0.02 }));
        let best = &fits.candidates[0].report;
        let free = fits.gamma_free.as_ref().unwrap();
        assert!(best.delta_chi2 > THRESHOLD && best.acceptable, "{best:?}");
        assert!(
            (free.criterion - best.criterion).abs() < 2.0,
            "{free:?} {best:?}"
        );
        let mut d = decide_with(&fits, spread.clone());
        assert_eq!(d.verdict, "found");
        assert_eq!(d.mechanism.as_deref(), Some("rolling_resistance"));
        assert!(
            d.summary[0].starts_with(&format!(
                "rolling_resistance and γ moving to {:.3e} J/m² (",
                free.parameters[SURFACE_ENERGY].value
            )),
            "{:?}",
            d.summary
        );
        let sep = d.separating.take().unwrap();
        assert!(
            sep.starts_with("To separate rolling_resistance from γ moving: measure mean_z_over_d")
                && sep.contains("20.4 simulation spreads apart"),
            "{sep}"
        );
        assert!((free.parameters[SURFACE_ENERGY].value / G0).ln() > 0.18);
        assert_eq!(d.summary.last(), Some(&sep));
        // Without the prior, γ alone reaches 0.2 itself and the mechanism adds nothing.
        let (fits, spread) = alike(None);
        let d = decide_with(&fits, spread);
        assert_eq!((d.verdict, d.separating), ("nothing_missing", None));
    }

    #[test]
    fn the_search_refines_the_best_screen_then_every_rival_within_the_slack() {
        use DesignStage::{Full, Screen};
        // Nothing refined yet: the best screen (lowest AIC) first.
        assert_eq!(
            next_to_refine(&[30.0, 12.0, 25.0, 50.0], &[Screen; 4], 10.0),
            Some(1)
        );
        // Refined to 11: a rival at 19 is within 10 of it and is refined; 30 and 50 are not.
        let stages = [Screen, Full, Screen, Screen];
        assert_eq!(
            next_to_refine(&[30.0, 11.0, 19.0, 50.0], &stages, 10.0),
            Some(2)
        );
        let stages = [Screen, Full, Full, Screen];
        assert_eq!(
            next_to_refine(&[30.0, 11.0, 20.0, 50.0], &stages, 10.0),
            None
        );
        // A margin that grew (refining gained elsewhere) keeps the search open.
        assert_eq!(
            next_to_refine(&[30.0, 11.0, 20.0, 50.0], &stages, 20.0),
            Some(0)
        );
        // A refined candidate that ends worse than a screen leaves that screen to refine.
        assert_eq!(
            next_to_refine(&[12.0, 20.0], &[Screen, Full], 10.0),
            Some(0)
        );
        // Everything refined: settled.
        assert_eq!(next_to_refine(&[12.0, 20.0], &[Full, Full], 10.0), None);
        // A screen lowered to mid-range is a screen like any other.
        use DesignStage::LowScreen;
        assert_eq!(
            next_to_refine(&[12.0, 30.0], &[LowScreen, Screen], 10.0),
            Some(0)
        );
        assert_eq!(
            next_to_refine(&[12.0, 19.0], &[Full, LowScreen], 10.0),
            Some(1)
        );
        assert_eq!(
            next_to_refine(&[12.0, 25.0], &[Full, LowScreen], 10.0),
            None
        );
    }

    #[test]
    fn a_failed_screen_is_cut_to_the_lower_half_of_its_range_at_most_twice() {
        use DesignStage::{Full, LowScreen, Screen};
        let cands = [M, Mechanism::Clumps];
        let jam = vec!["mu_r = 0.3, 45–75 µm: the funnel jammed".to_string()];
        let none: Vec<String> = Vec::new();
        let mut stages = [Screen, Screen];
        let mut tops = catalog_tops(&cands);
        let mut n = [0, 0];
        let cut = |stages: &mut [DesignStage], tops: &mut [f64], n: &mut [usize]| {
            lower_failed_screens(&cands, &[&jam, &none], stages, tops, n)
        };
        // Rolling resistance jams at 0.3: cut to [0, 0.15]; clumps formed its piles: untouched.
        let first = cut(&mut stages, &mut tops, &mut n);
        assert_eq!(first.len(), 1);
        assert_eq!(
            (first[0].candidate.as_str(), first[0].from, first[0].to),
            ("rolling_resistance", 0.3, 0.15)
        );
        assert_eq!(first[0].failed, jam);
        assert_eq!(stages, [LowScreen, Screen]);
        assert_eq!(tops, [0.15, 0.6]);
        // Failing at 0.15 too: a quarter of the range, then no further.
        assert_eq!(cut(&mut stages, &mut tops, &mut n)[0].to, 0.075);
        assert!(cut(&mut stages, &mut tops, &mut n).is_empty());
        assert_eq!((tops[0], n[0]), (0.075, MAX_LOWERINGS));
        // A refined candidate whose runs fail is not cut: the search no longer screens it.
        let (mut st, mut tp, mut k) = ([Full, Screen], catalog_tops(&cands), [0, 0]);
        assert!(cut(&mut st, &mut tp, &mut k).is_empty());
        assert_eq!(tp, catalog_tops(&cands));
    }

    #[test]
    fn a_cut_range_is_named_with_its_failed_runs_and_what_they_measured() {
        let cands = [M, Mechanism::Clumps];
        let lowered = vec![
            LoweredScreen {
                candidate: "rolling_resistance".into(),
                from: 0.3,
                to: 0.15,
                failed: vec!["mu_r = 0.3, 45–75 µm: the funnel jammed".into()],
                measured: vec!["106–150 µm: angle_of_repose = 31.2".into()],
            },
            LoweredScreen {
                candidate: "rolling_resistance".into(),
                from: 0.15,
                to: 0.075,
                failed: vec!["mu_r = 0.15, 45–75 µm: the funnel jammed".into()],
                measured: vec![],
            },
        ];
        // Rolling resistance cut to a quarter of [0, 0.3]; clumps at its catalog top.
        let tops = [0.075, catalog_tops(&cands)[1]];
        let notes = cut_range_notes(&cands, &tops, &lowered);
        assert_eq!(notes.len(), 1, "{notes:?}");
        let n = &notes[0];
        assert!(
            n.starts_with(
                "rolling_resistance is explored on [0, 0.075] only, cut from the catalog's [0, 0.3]"
            ),
            "{n}"
        );
        assert!(
            n.contains("mu_r = 0.3, 45–75 µm: the funnel jammed; mu_r = 0.15, 45–75 µm"),
            "{n}"
        );
        assert!(
            n.contains("a fit of it at 0.075 is pinned at the edge"),
            "{n}"
        );
        assert!(
            n.ends_with(
                "where its runs did form a measurement: at 0.3, 106–150 µm: angle_of_repose = 31.2."
            ),
            "{n}"
        );
        // Nothing cut: nothing said.
        assert!(cut_range_notes(&cands, &catalog_tops(&cands), &[]).is_empty());
    }

    #[test]
    fn checked_prior_refuses_one_replicate_first_then_a_sigma_not_finite_and_positive() {
        let opts = |replicates: u64, gamma_sigma_ln: Option<f64>| DiscoverOptions {
            gamma: 1e-4,
            replicates,
            candidates: vec![],
            results: Path::new("unused"),
            workers: 1,
            gamma_sigma_ln,
            full_design: false,
        };
        assert!(checked_prior(&opts(5, None)).unwrap().is_none());
        assert_eq!(
            checked_prior(&opts(5, Some(0.35)))
                .unwrap()
                .unwrap()
                .sigma_ln,
            0.35
        );
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                checked_prior(&opts(5, Some(bad))),
                Err(DiscoverError::PriorSigma { .. })
            ));
        }
        // The replicates are checked first: a bad σ beside them is not what is reported.
        for sigma in [None, Some(f64::NAN)] {
            assert!(matches!(
                checked_prior(&opts(1, sigma)),
                Err(DiscoverError::Replicates)
            ));
        }
    }

    #[test]
    fn the_search_is_settled_when_no_candidate_could_become_an_acceptable_fit() {
        use DesignStage::{Full, Screen};
        for k in [1, 2, 10, 100] {
            let z = residuals::wilson_hilferty(acceptable_chi2(k), k);
            assert!((z - 3.09).abs() < 1e-9, "{k}: {z}");
        }
        // Recorded at θ = 0.1 inside the range [0, 0.3]: the screen reaches it exactly.
        let inside = reach_of_screens(&case(0.1, 0.0), &[Screen]);
        assert_eq!(inside.len(), 1);
        assert!(inside[0].could_fit && inside[0].chi2 < 1e-12);
        // At θ = 0.5, beyond the range: its own fit is pinned at 0.3 and unacceptable, but
        // twice the screen's effect (up to 0.6) could reach it, so it is not settled.
        let beyond = case(0.5, 0.0);
        assert!(!beyond.candidates[0].report.acceptable);
        assert!(reach_of_screens(&beyond, &[Screen])[0].could_fit);
        // At θ = 1: 0.4 beyond the envelope at each of the three θ observations (σ = 0.01).
        let far = case(1.0, 0.0);
        let r = &reach_of_screens(&far, &[Screen])[0];
        assert!(
            (r.chi2 - 3.0 * (0.4f64 / 0.01).powi(2)).abs() < 1e-6,
            "{}",
            r.chi2
        );
        assert!(!r.could_fit && r.chi2 > r.acceptable_below);
        // The verdict there is not_explained, whatever refining would find: it names no one.
        assert_eq!(decide_on(&far).verdict, "not_explained");
        // A refined candidate counts as its own fit says.
        assert!(!reach_of_screens(&far, &[Full])[0].could_fit);
        assert!(reach_of_screens(&case(0.1, 0.0), &[Full])[0].could_fit);
    }

    #[test]
    fn the_slack_grows_by_what_refining_gained() {
        use DesignStage::{Full, Screen};
        // Refining took the first candidate from 14.5 to 11: 3.5 gained.
        let slack = search_slack(&[11.0, 30.0], &[Full, Screen], &[Some(14.5), Some(30.0)]);
        assert!((slack - (SLACK_AIC + 3.5)).abs() < 1e-12, "{slack}");
        // A refit that ended worse gained nothing; no refined candidate, nothing gained.
        let worse = search_slack(&[16.0, 30.0], &[Full, Screen], &[Some(14.5), Some(30.0)]);
        assert_eq!(worse, SLACK_AIC);
        assert_eq!(search_slack(&[1.0], &[Screen], &[Some(1.0)]), SLACK_AIC);
        // The full design from the start (no screens): the margin itself.
        assert_eq!(search_slack(&[1.0], &[Full], &[None]), SLACK_AIC);
    }

    #[test]
    fn a_screen_determines_a_surface_linear_in_theta_and_the_full_design_the_quadratic() {
        let top = M.entry().parameters[0].max;
        let pts_on = |stage: DesignStage, top: f64| -> Vec<DesignPoint> {
            design_points(&[M], &[top])
                .into_iter()
                .filter(|p| p.family == Some(M) && in_stage(p, stage, top))
                .collect()
        };
        let pts = |stage: DesignStage| pts_on(stage, top);
        let screen = pts(DesignStage::Screen);
        // θ = off at the three ℓ (the γ-only runs) and θ = max at ℓ = 0.
        assert_eq!(screen.len(), 4);
        assert_eq!(screen.iter().filter(|p| p.is_on()).count(), 1);
        assert_eq!(surface::basis_terms(Some(M), screen.iter()), vec![1]);
        assert_eq!(
            surface::basis_terms(Some(M), pts(DesignStage::Full).iter()),
            vec![1, 3, 5]
        );
        // Two values of θ on at ℓ = 0: θ and θ², no θℓ.
        let two: Vec<DesignPoint> = pts(DesignStage::Full)
            .into_iter()
            .filter(|p| p.ell == 0.0)
            .collect();
        assert_eq!(surface::basis_terms(Some(M), two.iter()), vec![1, 3]);
        assert_eq!(surface::basis_terms(None, screen.iter()), vec![0, 2, 4]);
        // The lowered screen: the same on the range cut to its lower half, θ on at its new
        // top (μ_r = 0.15); its full design is the 3 × 3 one on [0, 0.15].
        let low = pts_on(DesignStage::LowScreen, 0.15);
        assert_eq!(low.len(), 4);
        let on: Vec<&DesignPoint> = low.iter().filter(|p| p.is_on()).collect();
        assert_eq!(on.len(), 1);
        assert_eq!((on[0].theta, on[0].ell), (0.15, 0.0));
        assert_eq!(surface::basis_terms(Some(M), low.iter()), vec![1]);
        let cut_full = pts_on(DesignStage::Full, 0.15);
        let mut thetas: Vec<f64> = cut_full.iter().map(|p| p.theta).collect();
        thetas.dedup();
        assert_eq!(thetas, vec![0.0, 0.075, 0.15]);
        assert_eq!(cut_full.len(), 9);
    }

    /// A design run that ran but measured nothing (a funnel that jammed: no pile, no angle)
    /// is a failed run with its reason, like one the engine stopped; where every run with the
    /// mechanism on failed, the candidate is untested.
    #[test]
    fn a_run_that_measured_nothing_is_a_failed_run() {
        let group = |lo: f64, hi: f64| Group {
            experiment: "repose".into(),
            conditions: Conditions {
                range: Some([lo, hi]),
                ..Conditions::default()
            },
            setup: Setup::default(),
            observations: Vec::new(),
        };
        let groups = [group(45e-6, 75e-6), group(106e-6, 150e-6)];
        let top = M.entry().parameters[0].max;
        let points: Vec<DesignPoint> = design_points(&[M], &[top])
            .into_iter()
            .filter(|p| in_stage(p, DesignStage::Screen, top))
            .collect();
        let drop = |failure: Option<&str>| {
            Some(RunOutput {
                result: JobResult::Drop(crate::scenario::DropResult {
                    angle_deg: failure.is_none().then_some(20.0),
                    spread_deg: None,
                    failure: failure.map(String::from),
                    particles: 5000,
                    on_dish: 0,
                    removed: 0,
                    in_funnel: 0,
                    on_funnel_wall: 0,
                    dish_radius: 1e-3,
                    simulated_time: 0.3,
                    steps: 1,
                    time_step: 1e-6,
                }),
                seconds: 1.0,
                dir: std::path::PathBuf::new(),
                bed: None,
                clumps: Vec::new(),
            })
        };
        let angle = |v: f64| BTreeMap::from([((Observable::AngleOfRepose, 0), v)]);
        let mut results = Vec::new();
        let mut values = Vec::new();
        for p in &points {
            for g in 0..groups.len() {
                // The screen run jams the funnel on the fine range; everything else piles.
                if p.is_on() && g == 0 {
                    results.push(drop(Some("the funnel jammed: 1009 particles still in it")));
                    values.push(BTreeMap::new());
                } else {
                    results.push(drop(None));
                    values.push(angle(20.0));
                }
            }
        }
        // What the screen measured where it did not jam: the coarse range's pile.
        assert_eq!(
            screen_values(&groups, &points, &values, M, 0.3),
            vec!["106–150 µm: angle_of_repose = 20".to_string()]
        );
        assert!(screen_values(&groups, &points, &values, M, 0.15).is_empty());
        let f = failed_runs(&groups, &points, &results, &values, M, G0);
        let (failed, untested) = (&f.lines, &f.untested);
        assert_eq!(failed.len(), 1, "{failed:?}");
        assert_eq!(&f.on, failed);
        assert!(
            failed[0].starts_with("mu_r = 0.3, γ = 1.000e-4 J/m², 45–75 µm")
                && failed[0].ends_with(": the funnel jammed: 1009 particles still in it"),
            "{failed:?}"
        );
        assert_eq!(untested.len(), 1, "{untested:?}");
        // The engine stopping a run is said so.
        let on = points.iter().position(|p| p.is_on()).unwrap();
        results[on * 2 + 1] = None;
        values[on * 2 + 1] = BTreeMap::new();
        let f = failed_runs(&groups, &points, &results, &values, M, G0);
        assert_eq!(f.lines.len(), 2);
        assert!(
            f.lines[1].ends_with(": the engine stopped it"),
            "{:?}",
            f.lines
        );
        assert_eq!(f.untested.len(), 2);
        assert_eq!(f.on, f.lines);
        // A γ-only run (θ = off) that formed no pile is the candidate's failed run too, but
        // not its screen's: the search would not lower it for that.
        let off = points
            .iter()
            .position(|p| p.family == Some(M) && !p.is_on() && p.ell == 0.0)
            .unwrap();
        results[off * 2 + 1] = drop(Some("the funnel jammed: 3 particles still in it"));
        values[off * 2 + 1] = BTreeMap::new();
        let f = failed_runs(&groups, &points, &results, &values, M, G0);
        assert_eq!(f.lines.len(), 3, "{:?}", f.lines);
        assert_eq!(f.on.len(), 2);
        assert!(
            f.lines.iter().any(|l| l.starts_with("mu_r = 0, ")),
            "{:?}",
            f.lines
        );
    }

    #[test]
    fn refining_a_screened_candidate_only_adds_runs() {
        let group = |x: f64| Group {
            experiment: "rake".into(),
            conditions: Conditions {
                speed: Some(x),
                ..Conditions::default()
            },
            setup: Setup::default(),
            observations: Vec::new(),
        };
        let groups = [group(0.04), group(0.15)];
        // Fines draws other particles: its points with the tail on have seeds of their own.
        let cands = [M, Mechanism::Fines];
        let plan =
            |st: [DesignStage; 2]| plan_runs(&groups, &cands, G0, 5, &st, &catalog_tops(&cands));
        let screen = plan([DesignStage::Screen; 2]);
        let full = plan([DesignStage::Full; 2]);
        let key = |r: &Run| {
            format!(
                "{}|{:e}|{:?}|{}",
                r.group, r.model.gamma, r.model.mechanism, r.seed
            )
        };
        let full_keys: BTreeSet<String> = full.runs.iter().map(key).collect();
        assert!(screen.runs.iter().all(|r| full_keys.contains(&key(r))));
        // Per group: 5 replicates, γ only at ℓ = ±ln 2 (ℓ = 0 is replicate seed 1), and one
        // screen run per candidate; the full design adds five more per candidate.
        assert_eq!(distinct_jobs(&groups, &screen.runs), 2 * (5 + 2 + 2));
        assert_eq!(distinct_jobs(&groups, &full.runs), 2 * (5 + 2 + 2 * 6));
        // The fines screen run keeps the seed it has in the full design.
        let fines_on = |p: &RunPlan| -> Vec<u64> {
            p.runs
                .iter()
                .filter(|r| {
                    r.model.mechanism.as_ref().is_some_and(|(m, t)| {
                        *m == Mechanism::Fines && t[0] == m.entry().parameters[0].max
                    }) && r.model.gamma == G0
                })
                .map(|r| r.seed)
                .collect()
        };
        assert_eq!(fines_on(&screen), fines_on(&full));
        assert!(fines_on(&screen).iter().all(|&k| k > 100));
        // A range cut after its screen failed: the cut screen replaces the old one in the
        // plan, but both were run, so the rounds together used one more job per group.
        let cut = plan_runs(
            &groups,
            &cands,
            G0,
            5,
            &[DesignStage::LowScreen, DesignStage::Screen],
            &[0.15, Mechanism::Fines.entry().parameters[0].max],
        );
        assert_eq!(
            distinct_jobs(&groups, &cut.runs),
            distinct_jobs(&groups, &screen.runs)
        );
        let mut both = job_keys(&groups, &screen.runs);
        both.extend(job_keys(&groups, &cut.runs));
        assert_eq!(both.len(), distinct_jobs(&groups, &screen.runs) + 2);
        // Refining one candidate adds its five points on every group.
        let one = plan([DesignStage::Full, DesignStage::Screen]);
        assert_eq!(
            distinct_jobs(&groups, &one.runs),
            distinct_jobs(&groups, &screen.runs) + 2 * 5
        );
    }

    #[test]
    fn the_report_says_which_pile_size_rule_each_pile_followed() {
        let pipe = crate::pipeline::config::Pipeline::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("pipeline.yaml"),
        )
        .unwrap();
        let size = |obs: &str, n: usize, study: Option<StudyCount>| GroupSize {
            experiment: "repose".into(),
            observations: vec![obs.into()],
            particles: n,
            method: Some("cylinder".into()),
            recorded_method: Some("funnel".into()),
            study,
            recorded_count: None,
        };
        let count = |count, rule, note: Option<&str>| StudyCount {
            count,
            rule,
            note: note.map(String::from),
        };
        let bed = GroupSize {
            experiment: "rake".into(),
            observations: vec!["rake-a".into()],
            particles: 300,
            method: None,
            recorded_method: None,
            study: None,
            recorded_count: None,
        };
        let mut ctx = Context::new(&pipe, "default").unwrap();
        // Raking alone: nothing to say.
        assert!(pile_notes(&ctx, std::slice::from_ref(&bed)).is_empty());
        let sizes = [
            size("a", 5000, Some(count(5000, PileRule::Converged, None))),
            size("b", 1000, None),
            size(
                "c",
                4000,
                Some(count(4000, PileRule::NotConverged, Some("still rising"))),
            ),
            bed,
        ];
        let none = pile_notes(&ctx, &sizes);
        assert!(
            none[0].starts_with("The pile-size study (pile_size_convergence) has no stored summary: the piles are the profile's size (a (5000 particles, cylinder; converged count 5000); b (1000 particles, cylinder); c (4000 particles, cylinder; not converged"),
            "{none:?}"
        );
        assert_eq!(
            none[1],
            "Stand-in: recorded by funnel, simulated by cylinder (`--pile-method`): a; b; c."
        );
        ctx.pile_study = Some("paper".into());
        let ruled = pile_notes(&ctx, &sizes);
        assert_eq!(
            ruled[0],
            "Piles at least the converged count of the pile-size study (pile_size_convergence, \
             profile paper): a (5000 particles, cylinder; converged count 5000)."
        );
        assert!(
            ruled[1].starts_with(
                "Not converged in the pile-size study (profile paper): c (4000 particles, \
                 cylinder; not converged: the largest count at which every seed formed a pile \
                 4000). These angles are those of piles of this size"
            ),
            "{ruled:?}"
        );
        assert!(
            ruled[1].ends_with(" The study: c: still rising."),
            "{ruled:?}"
        );
        assert!(
            ruled[2].starts_with(
                "No pile-forming count in the pile-size study (profile paper) for: b (1000 \
                 particles, cylinder); these piles are the profile's size"
            ),
            "{ruled:?}"
        );
        assert!(ruled.iter().all(|l| !l.contains("  ")), "{ruled:?}");
        // A pile at its recorded count is said to be one, and left out of the study's notes;
        // with only such piles the study is not mentioned.
        let recorded = GroupSize {
            method: Some("funnel".into()),
            recorded_count: Some(10000),
            ..size("d", 10000, None)
        };
        let mixed = pile_notes(&ctx, &[sizes[0].clone(), recorded.clone()]);
        assert_eq!(
            mixed[0],
            "Piles at their recorded count (a simulation's pile: its angle is that of a pile of \
             this size, so the model's pile has the same count; neither the profile's scaling \
             nor the pile-size study applies): d (10000 particles)."
        );
        assert!(
            mixed[1].starts_with("Piles at least the converged count"),
            "{mixed:?}"
        );
        assert!(mixed[1].ends_with(": a (5000 particles, cylinder; converged count 5000)."));
        assert_eq!(mixed.len(), 3, "{mixed:?}"); // and a's stand-in
        ctx.pile_study = None;
        let only = pile_notes(&ctx, std::slice::from_ref(&recorded));
        assert_eq!(only.len(), 1, "{only:?}");
        assert!(only[0].starts_with("Piles at their recorded count"));
    }
}
