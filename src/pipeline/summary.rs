//! The stage summary (`summary.json`): what a stage's jobs add up to. Written by
//! [`super::stages::summarise`], read by planning (the calibrated γ), the figures and the bands.
//!
//! On disk a row is one JSON object (the job's conditions and the measurements, keys sorted) and
//! `extra` is a stage-specific object. In code they are typed: a drop row is a [`DropRow`], a
//! raking row a [`RakeRow`], a pile-size row a [`PileSizeRow`], a time-step row a [`StepRow`],
//! and `extra` a [`Calibration`],
//! [`SweepHistograms`], [`ContactAngles`], [`GapAnalysis`], [`Convergence`] or
//! [`PileSizeConvergence`]; the readers ([`Summary::drop_rows`], …) and
//! [`into_row`] convert, so a reader uses fields and never a key string.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;

/// A stage summary (`summary.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Summary {
    pub stage: String,
    pub kind: String,
    pub profile: String,
    /// One row per condition (averaged over seeds), as JSON objects: see [`DropRow`],
    /// [`RakeRow`].
    pub rows: Vec<BTreeMap<String, Value>>,
    /// Stage-specific results: see [`Calibration`], [`SweepHistograms`], [`ContactAngles`],
    /// [`GapAnalysis`].
    pub extra: Value,
    /// The calibrated surface energy [J/m²] (calibrate_gamma only).
    pub calibrated_gamma: Option<f64>,
    /// Particle counts and seeds of its jobs, for captions.
    pub particles: Vec<usize>,
    pub seeds: Vec<u64>,
    /// The keys of its jobs.
    pub job_keys: Vec<String>,
    /// The stages upstream of it whose summaries came from another profile's store (stage →
    /// profile; the profile's `borrow`), directly or through the stages it needs, for captions.
    /// Empty (and then not written) for a profile that borrows nothing.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub borrowed: BTreeMap<String, String>,
    /// Content hash (not serialised; set when read or written).
    #[serde(skip)]
    pub hash: String,
    /// The engine fingerprints (12 hex digits) of the jobs behind it, from their manifests, or
    /// for a stage without jobs of its own those behind the summaries it reads; for captions
    /// (not serialised: set by [`crate::pipeline::summaries`], empty elsewhere).
    #[serde(skip)]
    pub engines: Vec<String>,
}

/// A finite number, or `None` (written as `null`).
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// The conditions of a row that readers use (the job's params; a stage has some of them).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Conditions {
    /// Size range, e.g. "45-75".
    pub range: Option<String>,
    /// Surface energy γ [J/m²].
    pub gamma: Option<f64>,
    /// Monodisperse diameter [m].
    pub diameter: Option<f64>,
    /// Blade gap [m].
    pub gap: Option<f64>,
    /// Blade speed [m/s].
    pub speed: Option<f64>,
}

/// The measurements of a drop (angle of repose) condition, over its seeds.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DropStats {
    /// Mean angle of repose [°] over the seeds that formed a pile, their standard deviation and
    /// the standard error of the mean (std/√piles; `None` below two piles).
    pub angle_deg: Option<f64>,
    pub angle_seed_std: Option<f64>,
    pub angle_seed_se: Option<f64>,
    /// Seeds run, and how many formed a pile.
    pub seeds: usize,
    pub piles: usize,
    /// Mean spread of the angle over the sectors [°].
    pub sector_spread_deg: Option<f64>,
    /// Why seeds formed no pile.
    pub failures: Vec<String>,
    /// Sums over the seeds.
    pub particles: usize,
    pub removed: usize,
    pub on_dish: usize,
    pub in_funnel: usize,
}

/// The measurements of a raking condition, over its seeds.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RakeStats {
    /// Seeds run. Each measurement: the mean over the seeds, their standard deviation
    /// (`_seed_std`), the standard error of the mean (`_seed_se` = std/√seeds, `None` below two
    /// seeds) and, for the cell measurements, the mean over seeds of the spread over the cells
    /// (`_cell_std`: how uneven one bed is, not an uncertainty).
    pub seeds: usize,
    pub area_ratio: Option<f64>,
    pub area_ratio_seed_std: Option<f64>,
    pub area_ratio_seed_se: Option<f64>,
    pub area_ratio_cell_std: Option<f64>,
    pub volume_fraction: Option<f64>,
    pub volume_fraction_seed_std: Option<f64>,
    pub volume_fraction_seed_se: Option<f64>,
    pub volume_fraction_cell_std: Option<f64>,
    pub mean_z_over_d: Option<f64>,
    pub mean_z_over_d_seed_std: Option<f64>,
    pub mean_z_over_d_seed_se: Option<f64>,
    /// The same over the deposited region (from the platform's start to the last cell column
    /// covered to 10 %: `analysis::bed::deposited_columns`), and its length [m]; over the seeds
    /// that have one.
    pub deposited_length: Option<f64>,
    pub deposited_length_seed_se: Option<f64>,
    /// The seeds that have a deposited region (the count behind the deposited seed errors).
    pub deposited_seeds: usize,
    pub deposited_area_ratio: Option<f64>,
    pub deposited_area_ratio_seed_se: Option<f64>,
    pub deposited_area_ratio_cell_std: Option<f64>,
    pub deposited_volume_fraction: Option<f64>,
    pub deposited_volume_fraction_seed_se: Option<f64>,
    pub deposited_volume_fraction_cell_std: Option<f64>,
    /// Mean particle diameter [m].
    pub mean_diameter: Option<f64>,
    /// Minima over the seeds.
    pub lowest_bottom_over_d: Option<f64>,
    pub blade_rear_final_min: Option<f64>,
    /// Sums over the seeds.
    pub particles: usize,
    pub in_bed: usize,
    pub removed: usize,
    /// Every seed's particles are in the bed, removed or still ahead of the blade.
    pub mass_accounted: bool,
}

/// A calibrate_gamma row: its conditions and measurements.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
pub struct DropRow {
    #[serde(flatten)]
    pub at: Conditions,
    #[serde(flatten)]
    pub stats: DropStats,
}

/// A raking row (rake_size_ranges, rake_speed_gap, monodisperse_sweep).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
pub struct RakeRow {
    #[serde(flatten)]
    pub at: Conditions,
    #[serde(flatten)]
    pub stats: RakeStats,
}

/// The pile-size conditions of a pile_size_convergence row (besides its `range`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PileSizeAt {
    /// Pour method kind: `cylinder` or `funnel`.
    pub method: Option<String>,
    /// Particles of the pile.
    pub count: Option<usize>,
}

/// How long the seeds of a drop condition ran: means over every seed, piled or not.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RunLength {
    /// Mean simulated time [s].
    pub mean_simulated_time: Option<f64>,
    /// Mean number of steps.
    pub mean_steps: Option<f64>,
}

/// A pile_size_convergence row: range, method and count, the drop measurements over the seeds
/// and how long they ran.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
pub struct PileSizeRow {
    #[serde(flatten)]
    pub at: Conditions,
    #[serde(flatten)]
    pub size: PileSizeAt,
    #[serde(flatten)]
    pub stats: DropStats,
    #[serde(flatten)]
    pub run: RunLength,
}

/// The step of a timestep_convergence row (besides the job's own params): the stage whose
/// representative job it is, and its time step as a fraction of the Rayleigh time.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StepAt {
    pub of: Option<String>,
    pub rayleigh_fraction: Option<f64>,
}

/// A timestep_convergence row, typed: its step, and its measurements read as a drop row's and
/// as a raking row's (a row is one or the other; the fields of the other kind stay `None`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepRow {
    pub step: StepAt,
    pub drop: DropStats,
    pub rake: RakeStats,
}

impl StepRow {
    /// Reads one row of a timestep_convergence summary; `None` where a field has the wrong
    /// type, so that such a row is left out, as every typed reader of rows here leaves out a
    /// row that does not read (`Summary::drop_rows` and the others).
    pub fn from_row(row: &BTreeMap<String, Value>) -> Option<StepRow> {
        let value = Value::Object(row.clone().into_iter().collect());
        Some(StepRow {
            step: serde_json::from_value(value.clone()).ok()?,
            drop: serde_json::from_value(value.clone()).ok()?,
            rake: serde_json::from_value(value).ok()?,
        })
    }
}

/// A summary row: the job's params with the measurements `stats` added (a measurement wins over
/// a param of the same name).
pub fn into_row(
    params: &BTreeMap<String, Value>,
    stats: &impl Serialize,
) -> BTreeMap<String, Value> {
    let mut row = params.clone();
    if let Ok(Value::Object(m)) = serde_json::to_value(stats) {
        row.extend(m);
    }
    row
}

/// The calibration of one size range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RangeCalibration {
    /// The experimental angle [°].
    pub target_deg: f64,
    /// The γ [J/m²] reaching it, if the grid brackets it.
    pub gamma: Option<f64>,
    pub bracketed: bool,
    /// The combined uncertainty of the match [°]: the experiment's standard error (std of its
    /// repeats / √3) and the simulated angles' seed standard error at the bracketing grid points,
    /// in quadrature.
    #[serde(default)]
    pub sigma_deg: Option<f64>,
    /// The γ [J/m²] at which the curve reaches target − σ and target + σ (the 1σ interval of
    /// the calibrated γ); `None` where that angle lies outside the grid's curve.
    #[serde(default)]
    pub gamma_low: Option<f64>,
    #[serde(default)]
    pub gamma_high: Option<f64>,
}

/// `extra` of calibrate_gamma.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub per_range: BTreeMap<String, RangeCalibration>,
    /// Geometric mean over the bracketed ranges.
    pub calibrated_gamma: Option<f64>,
    /// Its 1σ interval: the geometric means of the ranges' interval ends (`None` when a
    /// bracketed range's end lies outside the grid).
    #[serde(default)]
    pub calibrated_gamma_low: Option<f64>,
    #[serde(default)]
    pub calibrated_gamma_high: Option<f64>,
    /// What downstream stages use (the calibration or the fallback).
    pub used_downstream: Option<f64>,
    pub fallback_used: bool,
    pub ranges_bracketed: usize,
    pub paper_gamma: f64,
    pub meier_range: [f64; 2],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// `extra` of monodisperse_sweep: the contact-angle histogram (1° bins) per diameter, keyed by
/// the diameter as written in the params.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepHistograms {
    pub contact_angle_histograms: BTreeMap<String, Vec<u64>>,
}

/// `extra` of contact_angles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactAngles {
    /// The diameter [m] whose histogram this is.
    pub diameter: f64,
    /// 1° bins.
    pub histogram: Vec<u64>,
    pub angles: u64,
    pub peak_deg: Option<f64>,
}

/// The critical diameters [m] at one gap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Critical {
    pub gap: f64,
    pub tetrahedron: f64,
    pub triangle: f64,
}

/// `extra` of gap_analysis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GapAnalysis {
    pub critical: Vec<Critical>,
    /// The gap [m] of the sweep.
    pub sweep_gap: Option<f64>,
    /// The two diameters [m] around the sweep's step from piled to single layer.
    pub threshold: Option<(f64, f64)>,
    pub tolerance: f64,
    /// (diameter [m], mean z/d) of the sweep.
    pub sweep: Vec<(f64, f64)>,
}

/// One observable of a representative job at each time step (`timestep_convergence`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConvergencePoint {
    /// The stage the job belongs to, and its conditions as a label.
    pub of: String,
    pub conditions: String,
    /// The summary field, e.g. `angle_deg`, `area_ratio`.
    pub observable: String,
    /// The stage's own step (its `rayleigh_fraction`, or the file's) [Rayleigh times].
    pub step: f64,
    /// (Rayleigh fraction, seed mean, seed standard error), largest step first.
    pub values: Vec<(f64, Option<f64>, Option<f64>)>,
    /// The stage's step minus the smallest: the change, its σ (the two standard errors in
    /// quadrature), the change in units of that σ.
    pub change: Option<f64>,
    pub change_sigma: Option<f64>,
    pub change_in_sigma: Option<f64>,
    /// Welch's test of the change (the two steps' seed means, unequal variances): its degrees
    /// of freedom, two-sided p-value and 95 % interval of the change.
    #[serde(default)]
    pub change_dof: Option<f64>,
    #[serde(default)]
    pub change_p_value: Option<f64>,
    #[serde(default)]
    pub change_ci95: Option<(f64, f64)>,
    /// Whether the step is shown to move the observable by more than its seed error (the rule
    /// of `stages::TIMESTEP_RULE`: significant, above the seed error at the stage's step and
    /// above the measurement's resolution): the criterion for lowering the stage's step. (A
    /// summary from before that rule has `exceeds_seed_error` instead, which is not read.)
    #[serde(default)]
    pub lowers_step: Option<bool>,
}

/// `extra` of timestep_convergence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Convergence {
    /// The file's `rayleigh_fraction` (a stage may set a smaller one: [`ConvergencePoint::step`]).
    pub pipeline_fraction: f64,
    /// The significance level of each point's test; `alpha` × the points tested is how many
    /// would lower a step by chance if no step moved anything.
    #[serde(default)]
    pub alpha: f64,
    /// The rule that lowers a stage's step, in words (`stages::TIMESTEP_RULE`).
    #[serde(default)]
    pub rule: String,
    pub points: Vec<ConvergencePoint>,
}

/// One particle count of a pile-size series (`pile_size_convergence`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SizePoint {
    pub count: usize,
    /// Seed mean angle [°] over the seeds that formed a pile, and its standard error (`None`
    /// below two piles).
    pub angle_deg: Option<f64>,
    pub angle_seed_se: Option<f64>,
    /// Seeds run, and how many formed a pile.
    pub seeds: usize,
    pub piles: usize,
}

/// One count against the next larger one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SizeComparison {
    pub count: usize,
    pub next: usize,
    /// The next count's angle minus this one's [°].
    pub change: Option<f64>,
    /// The two seed standard errors in quadrature [°].
    pub sigma: Option<f64>,
    /// |change| ≤ sigma (`None` where either angle or error is missing: undecided).
    pub agrees: Option<bool>,
    /// Every seed of this count formed a pile.
    pub all_piled: bool,
}

/// The verdict of the pile-size rule on one series ([`super::stages::converged_count`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SizeVerdict {
    /// The smallest count that agrees with every larger count within their seed errors, with
    /// every seed of it and of the larger counts forming a pile; `None`: not converged at the
    /// largest count run.
    pub converged_count: Option<usize>,
    /// The smallest count at which every seed formed a pile (`None`: at none).
    pub first_all_piled: Option<usize>,
    /// The largest count at which every seed formed a pile (`None`: at none): what discovery
    /// simulates where the series has not converged.
    #[serde(default)]
    pub largest_all_piled: Option<usize>,
    /// Each count against the next larger, ascending.
    pub comparisons: Vec<SizeComparison>,
    /// Why there is no converged count.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// The large-pile angle extrapolated from the counts run, under finite-size laws of
    /// three exponents ([`super::stages::extrapolate`]); empty below three counts with errors.
    #[serde(default)]
    pub extrapolations: Vec<SizeExtrapolation>,
}

/// A weighted least-squares fit of a series' angles to θ(N) = θ∞ + b·N^(−p): the angle of a
/// pile of N particles approaching that of an infinite one as a power of the particle size
/// over the pile's size (the dish and the pile grow with the powder volume, so d/R ∝ N^(−1/3)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SizeExtrapolation {
    /// The exponent p.
    pub exponent: f64,
    /// θ∞ [°] and its standard error from the seed errors (not scaled by χ²).
    pub angle_inf_deg: f64,
    pub angle_inf_se_deg: f64,
    /// b [°].
    pub slope_deg: f64,
    /// Σ((θ − fit)/se)² and its degrees of freedom (counts − 2).
    pub chi2: f64,
    pub dof: usize,
}

/// The pile-size study of one size range and pour method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PileSizeSeries {
    pub range: String,
    pub method: String,
    /// Ascending count.
    pub points: Vec<SizePoint>,
    #[serde(flatten)]
    pub verdict: SizeVerdict,
}

/// `extra` of pile_size_convergence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PileSizeConvergence {
    /// The rule, in words.
    pub rule: String,
    /// The surface energy of every pile [J/m²].
    pub surface_energy: f64,
    pub series: Vec<PileSizeSeries>,
}

fn rows_as<T: serde::de::DeserializeOwned>(s: &Summary) -> Vec<T> {
    s.rows
        .iter()
        .filter_map(|r| serde_json::from_value(Value::Object(r.clone().into_iter().collect())).ok())
        .collect()
}

fn extra_as<T: serde::de::DeserializeOwned>(s: &Summary) -> Option<T> {
    serde_json::from_value(s.extra.clone()).ok()
}

impl Summary {
    /// The rows as drop rows (calibrate_gamma).
    pub fn drop_rows(&self) -> Vec<DropRow> {
        rows_as(self)
    }

    /// The rows as raking rows.
    pub fn rake_rows(&self) -> Vec<RakeRow> {
        rows_as(self)
    }

    /// `extra` of calibrate_gamma.
    pub fn calibration(&self) -> Option<Calibration> {
        extra_as(self)
    }

    /// `extra` of monodisperse_sweep.
    pub fn sweep_histograms(&self) -> Option<SweepHistograms> {
        extra_as(self)
    }

    /// `extra` of contact_angles.
    pub fn contact_angles(&self) -> Option<ContactAngles> {
        extra_as(self)
    }

    /// `extra` of gap_analysis.
    pub fn gap_analysis(&self) -> Option<GapAnalysis> {
        extra_as(self)
    }

    /// `extra` of timestep_convergence.
    pub fn convergence(&self) -> Option<Convergence> {
        extra_as(self)
    }

    /// The rows as pile-size rows (pile_size_convergence).
    pub fn pile_size_rows(&self) -> Vec<PileSizeRow> {
        rows_as(self)
    }

    /// `extra` of pile_size_convergence.
    pub fn pile_size_convergence(&self) -> Option<PileSizeConvergence> {
        extra_as(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_step_row_reads_its_step_and_its_kind_and_a_mistyped_row_is_left_out() {
        let row = |pairs: &[(&str, Value)]| -> BTreeMap<String, Value> {
            pairs
                .iter()
                .map(|(k, v)| (k.to_string(), v.clone()))
                .collect()
        };
        let pile = StepRow::from_row(&row(&[
            ("of", json!("calibrate_gamma")),
            ("rayleigh_fraction", json!(0.1)),
            ("angle_deg", json!(21.5)),
            ("seeds", json!(3)),
        ]))
        .unwrap();
        assert_eq!(pile.step.of.as_deref(), Some("calibrate_gamma"));
        assert_eq!(pile.step.rayleigh_fraction, Some(0.1));
        assert_eq!(pile.drop.angle_deg, Some(21.5));
        assert_eq!(pile.rake.area_ratio, None);
        let bed = StepRow::from_row(&row(&[
            ("of", json!("rake_size_ranges")),
            ("rayleigh_fraction", json!(0.05)),
            ("area_ratio", json!(0.42)),
        ]))
        .unwrap();
        assert_eq!(bed.rake.area_ratio, Some(0.42));
        assert_eq!(bed.drop.angle_deg, None);
        // A count that is not a count: the row does not read, as in `Summary::drop_rows`.
        let mistyped = row(&[("of", json!("calibrate_gamma")), ("seeds", json!(2.5))]);
        assert!(StepRow::from_row(&mistyped).is_none());
    }

    #[test]
    fn a_row_is_its_params_and_stats_and_reads_back_typed() {
        let params: BTreeMap<String, Value> = [
            ("range".to_string(), json!("45-75")),
            ("gamma".to_string(), json!(1e-4)),
        ]
        .into_iter()
        .collect();
        let stats = DropStats {
            angle_deg: Some(25.5),
            angle_seed_std: finite(f64::NAN),
            failures: vec!["no pile".into()],
            particles: 10,
            ..Default::default()
        };
        let row = into_row(&params, &stats);
        assert_eq!(row["angle_seed_std"], Value::Null);
        assert_eq!(row["range"], json!("45-75"));
        let s = Summary {
            stage: "calibrate_gamma".into(),
            kind: "calibrate_gamma".into(),
            profile: "ci".into(),
            rows: vec![row],
            extra: Value::Null,
            calibrated_gamma: None,
            particles: vec![],
            seeds: vec![],
            job_keys: vec![],
            borrowed: Default::default(),
            hash: String::new(),
            engines: Vec::new(),
        };
        let r = &s.drop_rows()[0];
        assert_eq!(r.at.range.as_deref(), Some("45-75"));
        assert_eq!(r.at.gamma, Some(1e-4));
        assert_eq!(r.stats, stats);
        assert_eq!(s.calibration(), None);
    }
}
