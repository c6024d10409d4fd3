//! Stage summaries: what each stage's jobs add up to (Table 1 and the calibrated γ, the data of
//! Figs. 9–12 and of the gap analysis). Pure functions of the job results, so a summary is
//! recomputed identically whenever its jobs are unchanged.

use serde_json::Value;
use std::collections::BTreeMap;

use super::config::{Pipeline, StageDef};
use super::job::{Job, JobResult, JobSpec};
use super::summary::{
    Calibration, ContactAngles, Convergence, ConvergencePoint, Critical, DropStats, GapAnalysis,
    PileSizeConvergence, PileSizeSeries, RakeStats, RangeCalibration, RunLength, SizeComparison,
    SizeExtrapolation, SizePoint, SizeVerdict, StepRow, Summary, SweepHistograms, finite, into_row,
};
use crate::analysis::{self, gap};
use crate::scenario::{DropResult, RakeResult};

fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = if v.len() > 1 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, s)
}

/// Mean, standard deviation and standard error of the mean (std/√n, NaN below two values).
fn mean_std_se(v: &[f64]) -> (f64, f64, f64) {
    let (m, sd) = mean_std(v);
    let se = if v.len() > 1 {
        sd / (v.len() as f64).sqrt()
    } else {
        f64::NAN
    };
    (m, sd, se)
}

/// A typed `extra` as the JSON object stored in the summary.
fn to_extra(x: &impl serde::Serialize) -> Value {
    serde_json::to_value(x).expect("a stage's extra serialises")
}

/// The γ [J/m²] at which the angle curve reaches `target` [°], interpolated in log γ between
/// bracketing grid points (linearly in γ between γ = 0 and the first positive point); `None` if
/// the target lies outside the curve's range. Points must be sorted by γ.
pub fn interpolate_gamma(points: &[(f64, f64)], target: f64) -> Option<f64> {
    for w in points.windows(2) {
        let ((g0, a0), (g1, a1)) = (w[0], w[1]);
        if (a0 - target) * (a1 - target) <= 0.0 && a0 != a1 {
            let t = (target - a0) / (a1 - a0);
            return Some(if g0 <= 0.0 {
                g1 * t
            } else {
                (g0.ln() + t * (g1.ln() - g0.ln())).exp()
            });
        }
    }
    None
}

/// The calibrated γ of one size range with its 1σ interval: `pts` are (γ, mean angle, its seed
/// standard error) sorted by γ, the experiment is `target` ± `exp_std` (the standard deviation
/// of its 3 repeats). σ of the match: the experiment's standard error (`exp_std`/√3) and the
/// mean seed standard error of the two grid points that bracket the target, in quadrature.
/// Returns (γ, σ [°], γ at target − σ, γ at target + σ); `None` where the curve does not reach.
pub fn gamma_interval(
    pts: &[(f64, f64, Option<f64>)],
    target: f64,
    exp_std: f64,
) -> (Option<f64>, Option<f64>, Option<f64>, Option<f64>) {
    let curve: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.1)).collect();
    let g = interpolate_gamma(&curve, target);
    let sigma = g.map(|_| {
        let sim_se = pts
            .windows(2)
            .find(|w| (w[0].1 - target) * (w[1].1 - target) <= 0.0 && w[0].1 != w[1].1)
            .map_or(0.0, |w| {
                0.5 * (w[0].2.unwrap_or(0.0) + w[1].2.unwrap_or(0.0))
            });
        (exp_std.powi(2) / 3.0 + sim_se.powi(2)).sqrt()
    });
    let (lo, hi) = match sigma {
        Some(sg) => (
            interpolate_gamma(&curve, target - sg),
            interpolate_gamma(&curve, target + sg),
        ),
        None => (None, None),
    };
    (g, sigma, lo, hi)
}

/// The drop results among `rs`.
fn drops<'a>(rs: &[&'a JobResult]) -> Vec<&'a DropResult> {
    rs.iter()
        .filter_map(|r| {
            if let JobResult::Drop(x) = r {
                Some(x)
            } else {
                None
            }
        })
        .collect()
}

/// The measurements of a drop condition over its seeds' results.
fn drop_stats(rs: &[&JobResult]) -> DropStats {
    let dr = drops(rs);
    let angles: Vec<f64> = dr.iter().filter_map(|d| d.angle_deg).collect();
    let (m, sd, se) = mean_std_se(&angles);
    let (spread, _) = mean_std(&dr.iter().filter_map(|d| d.spread_deg).collect::<Vec<_>>());
    DropStats {
        angle_deg: finite(m),
        angle_seed_std: finite(sd),
        angle_seed_se: finite(se),
        seeds: dr.len(),
        piles: angles.len(),
        sector_spread_deg: finite(spread),
        failures: dr.iter().filter_map(|d| d.failure.clone()).collect(),
        particles: dr.iter().map(|d| d.particles).sum(),
        removed: dr.iter().map(|d| d.removed).sum(),
        on_dish: dr.iter().map(|d| d.on_dish).sum(),
        in_funnel: dr.iter().map(|d| d.in_funnel).sum(),
    }
}

/// The pile-size rule, in words (stored with the verdicts).
pub const PILE_SIZE_RULE: &str = "the converged count is the smallest count whose seed-mean angle agrees with that of every larger count run, each pair within their seed standard errors in quadrature (|change| <= sqrt(se1^2 + se2^2)), with every seed of it and of every larger count forming a pile; none: not converged at the largest count run, and discovery uses the largest count at which every seed formed a pile";

/// The pile-size rule ([`PILE_SIZE_RULE`]) on one series of counts (any order; compared
/// ascending): each count against the next larger, the converged count, and the smallest and
/// largest counts at which every seed formed a pile. A count whose angle or seed error is
/// missing (fewer than two piles) cannot agree with any other.
///
/// A count must agree with *every* larger one, not only the next: an angle that pauses for
/// one doubling and then rises again (the 45–75 µm funnel of the paper-profile study: 9.3°,
/// 9.5°, 12.7°, 15.8° at 625 to 5,000 particles) has not converged at the pause.
pub fn converged_count(points: &[SizePoint]) -> SizeVerdict {
    let mut pts: Vec<&SizePoint> = points.iter().collect();
    pts.sort_by_key(|p| p.count);
    let all_piled = |p: &SizePoint| p.seeds > 0 && p.piles == p.seeds;
    // |b − a| ≤ √(se_a² + se_b²), `None` where an angle or error is missing.
    let agree = |a: &SizePoint, b: &SizePoint| {
        let change = a.angle_deg.zip(b.angle_deg).map(|(x, y)| y - x);
        let sigma = a
            .angle_seed_se
            .zip(b.angle_seed_se)
            .map(|(x, y)| (x * x + y * y).sqrt());
        (
            change,
            sigma,
            change.zip(sigma).map(|(d, sg)| d.abs() <= sg),
        )
    };
    let comparisons: Vec<SizeComparison> = pts
        .windows(2)
        .map(|w| {
            let (change, sigma, agrees) = agree(w[0], w[1]);
            SizeComparison {
                count: w[0].count,
                next: w[1].count,
                change,
                sigma,
                agrees,
                all_piled: all_piled(w[0]),
            }
        })
        .collect();
    let converged_count = (0..pts.len().saturating_sub(1))
        .find(|&i| {
            all_piled(pts[i])
                && pts[i + 1..]
                    .iter()
                    .all(|b| all_piled(b) && agree(pts[i], b).2 == Some(true))
        })
        .map(|i| pts[i].count);
    let first_all_piled = pts.iter().find(|p| all_piled(p)).map(|p| p.count);
    let largest_all_piled = pts.iter().rev().find(|p| all_piled(p)).map(|p| p.count);
    let largest = pts.last().map_or(0, |p| p.count);
    let last_step = comparisons
        .last()
        .and_then(|c| Some((c.count, c.next, c.change?, c.sigma?)))
        .map(|(a, b, d, sg)| {
            format!(
                "; from {a} to {b} particles the angle moves by {d:+.2} ± {sg:.2}° ({:.1}σ)",
                d / sg
            )
        })
        .unwrap_or_default();
    let note = match converged_count {
        Some(_) => None,
        None if pts.len() < 2 => Some("fewer than two counts: nothing to compare".to_string()),
        None if comparisons.iter().all(|c| c.agrees.is_none()) => Some(format!(
            "no two adjacent counts both have a seed error (fewer than two piles at a count): the rule cannot decide; not converged at the largest count run ({largest} particles)"
        )),
        None => Some(format!(
            "no count agrees with every larger count within their seed errors with every seed piled: not converged at the largest count run ({largest} particles){last_step}"
        )),
    };
    // In ascending count, so that the sums, and so the bits, do not depend on the input order.
    let sorted: Vec<SizePoint> = pts.iter().map(|&p| p.clone()).collect();
    let extrapolations = EXTRAPOLATION_EXPONENTS
        .iter()
        .filter_map(|&p| extrapolate(&sorted, p))
        .collect();
    SizeVerdict {
        converged_count,
        first_all_piled,
        largest_all_piled,
        comparisons,
        note,
        extrapolations,
    }
}

/// The exponents of the finite-size laws a pile-size series is extrapolated with. 1/3 is first
/// order in d/R (a boundary layer a few particles thick at the pile's foot and apex, its share
/// of the slope ∝ d/R ∝ N^(−1/3)); 1/6 and 1/2 bracket it, so that the spread of θ∞ over the
/// three says how far the counts run pin the large-pile angle.
pub const EXTRAPOLATION_EXPONENTS: [f64; 3] = [1.0 / 6.0, 1.0 / 3.0, 0.5];

/// Weighted least squares of the angles of `points` (those with an angle and a seed error,
/// weights 1/se²) on x = N^(−p): θ(N) = θ∞ + b·x. The intercept's error is from the weights
/// alone, √(Σw x² / D) with D = Σw·Σw x² − (Σw x)². `None` below three such points (no degree
/// of freedom to judge the law by).
pub fn extrapolate(points: &[SizePoint], p: f64) -> Option<SizeExtrapolation> {
    let pts: Vec<(f64, f64, f64)> = points
        .iter()
        .filter_map(|q| {
            let se = q.angle_seed_se.filter(|&e| e > 0.0)?;
            Some(((q.count as f64).powf(-p), q.angle_deg?, 1.0 / (se * se)))
        })
        .collect();
    if pts.len() < 3 {
        return None;
    }
    let (mut sw, mut swx, mut swy, mut swxx, mut swxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(x, y, w) in &pts {
        sw += w;
        swx += w * x;
        swy += w * y;
        swxx += w * x * x;
        swxy += w * x * y;
    }
    let d = sw * swxx - swx * swx;
    let b = (sw * swxy - swx * swy) / d;
    let a = (swxx * swy - swx * swxy) / d;
    let chi2 = pts
        .iter()
        .map(|&(x, y, w)| w * (y - a - b * x).powi(2))
        .sum();
    Some(SizeExtrapolation {
        exponent: p,
        angle_inf_deg: a,
        angle_inf_se_deg: (swxx / d).sqrt(),
        slope_deg: b,
        chi2,
        dof: pts.len() - 2,
    })
}

/// Builds the summary of a stage from its jobs and their results (same order).
pub fn summarise(
    pipe: &Pipeline,
    stage: &str,
    profile: &str,
    jobs: &[(Job, String, JobResult)],
    upstream: &BTreeMap<String, Summary>,
) -> Summary {
    let def = &pipe.file.stages[stage];
    let mut s = Summary {
        stage: stage.into(),
        kind: def.kind().into(),
        profile: profile.into(),
        rows: Vec::new(),
        extra: Value::Null,
        calibrated_gamma: None,
        particles: Vec::new(),
        seeds: Vec::new(),
        job_keys: jobs.iter().map(|(_, k, _)| k.clone()).collect(),
        borrowed: BTreeMap::new(),
        hash: String::new(),
        engines: Vec::new(),
    };
    // What came from another profile's store, directly or through the stages it needs.
    for n in def.needs() {
        if let Some(u) = upstream.get(n) {
            if u.profile != profile {
                s.borrowed.insert(n.clone(), u.profile.clone());
            }
            s.borrowed
                .extend(u.borrowed.iter().map(|(k, v)| (k.clone(), v.clone())));
        }
    }
    for (j, _, _) in jobs {
        let n = match &j.spec {
            JobSpec::Drop(d) => d.count,
            JobSpec::Rake(r) => r.count,
        };
        if !s.particles.contains(&n) {
            s.particles.push(n);
        }
        if !s.seeds.contains(&j.seed) {
            s.seeds.push(j.seed);
        }
    }
    // Group the jobs by their conditions (params), in first-seen order.
    let mut groups: Vec<(BTreeMap<String, Value>, Vec<&JobResult>)> = Vec::new();
    for (j, _, r) in jobs {
        match groups.iter_mut().find(|(p, _)| *p == j.params) {
            Some((_, v)) => v.push(r),
            None => groups.push((j.params.clone(), vec![r])),
        }
    }
    let rake_row = |p: &BTreeMap<String, Value>, rs: &[&JobResult]| {
        let rr: Vec<&RakeResult> = rs
            .iter()
            .filter_map(|r| {
                if let JobResult::Rake(x) = r {
                    Some(x)
                } else {
                    None
                }
            })
            .collect();
        let col = |f: &dyn Fn(&RakeResult) -> f64| {
            mean_std_se(&rr.iter().map(|r| f(r)).collect::<Vec<_>>())
        };
        // Over the seeds that have a deposited region.
        let dep = |f: &dyn Fn(&analysis::DepositedBed) -> f64| {
            mean_std_se(
                &rr.iter()
                    .filter_map(|r| r.deposited.as_ref().map(f))
                    .collect::<Vec<_>>(),
            )
        };
        let (ar, ar_sd, ar_se) = col(&|r| r.area_ratio_mean);
        let (ar_cell, _, _) = col(&|r| r.area_ratio_std);
        let (vf, vf_sd, vf_se) = col(&|r| r.volume_fraction_mean);
        let (vf_cell, _, _) = col(&|r| r.volume_fraction_std);
        let (z, z_sd, z_se) = col(&|r| r.mean_z_over_d.unwrap_or(f64::NAN));
        let (d, _, _) = col(&|r| r.mean_diameter);
        let (dl, _, dl_se) = dep(&|b| b.length);
        let (dar, _, dar_se) = dep(&|b| b.area_ratio_mean);
        let (dar_cell, _, _) = dep(&|b| b.area_ratio_std);
        let (dvf, _, dvf_se) = dep(&|b| b.volume_fraction_mean);
        let (dvf_cell, _, _) = dep(&|b| b.volume_fraction_std);
        let min = |f: &dyn Fn(&RakeResult) -> f64| {
            finite(rr.iter().map(|r| f(r)).fold(f64::INFINITY, f64::min))
        };
        let stats = RakeStats {
            seeds: rr.len(),
            area_ratio: finite(ar),
            area_ratio_seed_std: finite(ar_sd),
            area_ratio_seed_se: finite(ar_se),
            area_ratio_cell_std: finite(ar_cell),
            volume_fraction: finite(vf),
            volume_fraction_seed_std: finite(vf_sd),
            volume_fraction_seed_se: finite(vf_se),
            volume_fraction_cell_std: finite(vf_cell),
            mean_z_over_d: finite(z),
            mean_z_over_d_seed_std: finite(z_sd),
            mean_z_over_d_seed_se: finite(z_se),
            deposited_length: finite(dl),
            deposited_length_seed_se: finite(dl_se),
            deposited_seeds: rr.iter().filter(|r| r.deposited.is_some()).count(),
            deposited_area_ratio: finite(dar),
            deposited_area_ratio_seed_se: finite(dar_se),
            deposited_area_ratio_cell_std: finite(dar_cell),
            deposited_volume_fraction: finite(dvf),
            deposited_volume_fraction_seed_se: finite(dvf_se),
            deposited_volume_fraction_cell_std: finite(dvf_cell),
            mean_diameter: finite(d),
            lowest_bottom_over_d: min(&|r| r.lowest_bottom_over_d),
            blade_rear_final_min: min(&|r| r.blade_rear_final),
            particles: rr.iter().map(|r| r.particles).sum(),
            in_bed: rr.iter().map(|r| r.in_bed).sum(),
            removed: rr.iter().map(|r| r.removed).sum(),
            mass_accounted: rr.iter().all(|r| r.in_bed + r.removed <= r.particles),
        };
        into_row(p, &stats)
    };
    let drop_row = |p: &BTreeMap<String, Value>, rs: &[&JobResult]| into_row(p, &drop_stats(rs));
    match def {
        StageDef::CalibrateGamma {
            experiment_deg,
            fallback_gamma,
            ..
        } => {
            for (p, rs) in &groups {
                s.rows.push(drop_row(p, rs));
            }
            // Calibration per range, then the geometric mean over ranges.
            let rows = s.drop_rows();
            let mut per_range = BTreeMap::new();
            let mut found = Vec::new();
            let mut ends: Vec<(Option<f64>, Option<f64>)> = Vec::new();
            for (range, target) in experiment_deg {
                let mut pts: Vec<(f64, f64, Option<f64>)> = rows
                    .iter()
                    .filter(|r| r.at.range.as_deref() == Some(range.as_str()))
                    .filter_map(|r| Some((r.at.gamma?, r.stats.angle_deg?, r.stats.angle_seed_se)))
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                let (g, sigma, lo, hi) = gamma_interval(&pts, target[0], target[1]);
                if let Some(g) = g {
                    found.push(g);
                    ends.push((lo, hi));
                }
                per_range.insert(
                    range.clone(),
                    RangeCalibration {
                        target_deg: target[0],
                        gamma: g,
                        bracketed: g.is_some(),
                        sigma_deg: sigma,
                        gamma_low: lo,
                        gamma_high: hi,
                    },
                );
            }
            let geo_mean = |v: &[f64]| {
                (v.iter().map(|g| g.max(1e-12).ln()).sum::<f64>() / v.len() as f64).exp()
            };
            let overall = (!found.is_empty()).then(|| geo_mean(&found));
            type Ends = (Option<f64>, Option<f64>);
            let end = |f: fn(&Ends) -> Option<f64>| {
                let v: Option<Vec<f64>> = ends.iter().map(f).collect();
                v.filter(|v| !v.is_empty()).map(|v| geo_mean(&v))
            };
            let (overall_lo, overall_hi) = (end(|e| e.0), end(|e| e.1));
            // Downstream uses the calibration; when nothing is bracketed, the stated fallback.
            s.calibrated_gamma = Some(overall.unwrap_or(*fallback_gamma));
            s.extra = to_extra(&Calibration {
                per_range,
                calibrated_gamma: overall,
                calibrated_gamma_low: overall_lo,
                calibrated_gamma_high: overall_hi,
                used_downstream: s.calibrated_gamma,
                fallback_used: overall.is_none(),
                ranges_bracketed: found.len(),
                paper_gamma: 1.0e-4,
                meier_range: [2.5e-5, 4.0e-4],
                note: overall.is_none().then(|| format!(
                    "no size range brackets its experimental angle within the grid: downstream stages use the fallback {fallback_gamma:e} J/m² (pipeline.yaml)"
                )),
            });
        }
        StageDef::RakeSizeRanges { .. }
        | StageDef::RakeSpeedGap { .. }
        | StageDef::MonodisperseSweep { .. } => {
            for (p, rs) in &groups {
                s.rows.push(rake_row(p, rs));
            }
            if let StageDef::MonodisperseSweep { .. } = def {
                let mut contact_angle_histograms = BTreeMap::new();
                for (p, rs) in &groups {
                    let mut h = vec![0u64; 180];
                    for r in rs {
                        if let JobResult::Rake(x) = r {
                            for (k, c) in x.contact_angle_histogram.iter().enumerate() {
                                h[k] += c;
                            }
                        }
                    }
                    contact_angle_histograms.insert(format!("{}", p["diameter"]), h);
                }
                s.extra = to_extra(&SweepHistograms {
                    contact_angle_histograms,
                });
            }
        }
        StageDef::ContactAngles { diameter, needs } => {
            let sweep = needs
                .iter()
                .filter_map(|n| upstream.get(n))
                .find(|u| u.kind == "monodisperse_sweep");
            let h: Vec<u64> = sweep
                .and_then(|u| u.sweep_histograms())
                .and_then(|x| {
                    x.contact_angle_histograms.into_iter().find_map(|(k, v)| {
                        k.parse::<f64>()
                            .is_ok_and(|d| (d - diameter).abs() < 1e-12)
                            .then_some(v)
                    })
                })
                .unwrap_or_else(|| vec![0; 180]);
            let total: u64 = h.iter().sum();
            // Peak: the modal 1° bin and its neighbours, weighted by bin centre.
            let modal = (0..180)
                .max_by_key(|&k| (h[k], std::cmp::Reverse(k)))
                .unwrap_or(0);
            let (lo, hi) = (modal.saturating_sub(1), (modal + 1).min(179));
            let n: u64 = h[lo..=hi].iter().sum();
            let peak = if n > 0 {
                (lo..=hi)
                    .map(|k| (k as f64 + 0.5) * h[k] as f64)
                    .sum::<f64>()
                    / n as f64
            } else {
                f64::NAN
            };
            s.extra = to_extra(&ContactAngles {
                diameter: *diameter,
                histogram: h,
                angles: total,
                peak_deg: finite(peak),
            });
            s.particles = sweep.map(|u| u.particles.clone()).unwrap_or_default();
            s.seeds = sweep.map(|u| u.seeds.clone()).unwrap_or_default();
        }
        StageDef::TimestepConvergence { jobs: refs, .. } => {
            for (p, rs) in &groups {
                let row = if matches!(rs.first(), Some(JobResult::Drop(_))) {
                    drop_row(p, rs)
                } else {
                    rake_row(p, rs)
                };
                s.rows.push(row);
            }
            // Each referenced stage's own step: its rows.
            let steps: Vec<f64> = refs
                .iter()
                .map(|r| pipe.step_of(&r.stage, &r.params))
                .collect();
            // (Nothing to compare with in a profile it does not run in.)
            for (r, &fraction) in refs.iter().zip(&steps).filter(|_| !jobs.is_empty()) {
                let Some(u) = upstream.get(&r.stage) else {
                    continue;
                };
                for row in &u.rows {
                    if super::job::params_match(row, &r.params) {
                        let mut row = row.clone();
                        row.insert("of".into(), r.stage.as_str().into());
                        row.insert("rayleigh_fraction".into(), fraction.into());
                        s.rows.push(row);
                    }
                }
            }
            s.extra = to_extra(&convergence_points(
                &s.rows,
                refs,
                &steps,
                pipe.file.rayleigh_fraction,
            ));
        }
        StageDef::PileSizeConvergence { surface_energy, .. } => {
            let mean = |v: Vec<f64>| finite(mean_std(&v).0);
            for (p, rs) in &groups {
                let dr = drops(rs);
                let run = RunLength {
                    mean_simulated_time: mean(dr.iter().map(|d| d.simulated_time).collect()),
                    mean_steps: mean(dr.iter().map(|d| d.steps as f64).collect()),
                };
                s.rows.push(into_row(&into_row(p, &drop_stats(rs)), &run));
            }
            // One series per (range, method), in first-seen order.
            let mut series: Vec<PileSizeSeries> = Vec::new();
            for r in s.pile_size_rows() {
                let (Some(range), Some(method), Some(count)) =
                    (r.at.range.clone(), r.size.method.clone(), r.size.count)
                else {
                    continue;
                };
                let point = SizePoint {
                    count,
                    angle_deg: r.stats.angle_deg,
                    angle_seed_se: r.stats.angle_seed_se,
                    seeds: r.stats.seeds,
                    piles: r.stats.piles,
                };
                match series
                    .iter_mut()
                    .find(|x| x.range == range && x.method == method)
                {
                    Some(x) => x.points.push(point),
                    None => series.push(PileSizeSeries {
                        range,
                        method,
                        points: vec![point],
                        verdict: converged_count(&[]),
                    }),
                }
            }
            for x in &mut series {
                x.points.sort_by_key(|p| p.count);
                x.verdict = converged_count(&x.points);
            }
            s.extra = to_extra(&PileSizeConvergence {
                rule: PILE_SIZE_RULE.to_string(),
                surface_energy: *surface_energy,
                series,
            });
        }
        StageDef::GapAnalysis {
            gaps,
            tolerance,
            needs,
        } => {
            let sweep = needs
                .iter()
                .filter_map(|n| upstream.get(n))
                .find(|u| u.kind == "monodisperse_sweep");
            let rows = sweep.map(|u| u.rake_rows()).unwrap_or_default();
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter_map(|r| Some((r.at.diameter?, r.stats.mean_z_over_d?)))
                .collect();
            let threshold = gap::sweep_threshold(&pts, *tolerance);
            let critical = gaps
                .iter()
                .map(|g| {
                    let c = gap::critical_diameters(*g);
                    Critical {
                        gap: *g,
                        tetrahedron: c.tetrahedron,
                        triangle: c.triangle,
                    }
                })
                .collect();
            s.extra = to_extra(&GapAnalysis {
                critical,
                sweep_gap: rows.first().and_then(|r| r.at.gap),
                threshold,
                tolerance: *tolerance,
                sweep: pts,
            });
            s.particles = sweep.map(|u| u.particles.clone()).unwrap_or_default();
            s.seeds = sweep.map(|u| u.seeds.clone()).unwrap_or_default();
        }
    }
    s
}

/// A change below this fraction of the value is below what these measurements resolve (the
/// mean z/d of a single layer moves by 1e-5 between steps with seed errors of 1e-6): it does
/// not lower a stage's step, and the convergence figure leaves such observables to its CSV.
const RESOLUTION: f64 = 1e-3;

/// The significance level of the time-step rule's test, per observable.
pub const TIMESTEP_ALPHA: f64 = 0.05;

/// The time-step rule, as pipeline.yaml states it. A change measured between two seed means is
/// itself noisy: with three seeds at each step, a true change of zero exceeds the seed error
/// at the stage's step about half the time (the rule up to session 24), so each observable's
/// change must first be shown to be there.
pub const TIMESTEP_RULE: &str = "a stage's step is lowered where an observable's change from \
the smallest step is significant (Welch's t test of the two seed means, two-sided p < 0.05), \
larger than the seed error at the stage's step, and above 0.1 % of the value";

/// A converged observable of a time-step row: its value, its seed standard error and the
/// number of seeds behind them.
type Measured = fn(&StepRow) -> (Option<f64>, Option<f64>, usize);

const CONVERGED: &[(&str, Measured)] = &[
    ("angle_deg", |r| {
        (r.drop.angle_deg, r.drop.angle_seed_se, r.drop.piles)
    }),
    ("area_ratio", |r| {
        (r.rake.area_ratio, r.rake.area_ratio_seed_se, r.rake.seeds)
    }),
    ("volume_fraction", |r| {
        (
            r.rake.volume_fraction,
            r.rake.volume_fraction_seed_se,
            r.rake.seeds,
        )
    }),
    ("mean_z_over_d", |r| {
        (
            r.rake.mean_z_over_d,
            r.rake.mean_z_over_d_seed_se,
            r.rake.seeds,
        )
    }),
    ("deposited_area_ratio", |r| {
        (
            r.rake.deposited_area_ratio,
            r.rake.deposited_area_ratio_seed_se,
            r.rake.deposited_seeds,
        )
    }),
];

/// Welch's test of the difference `d` of two means with standard errors `sa`, `sb` over `na`,
/// `nb` samples: (degrees of freedom by Welch–Satterthwaite, two-sided p-value, half-width of
/// the 95 % interval of the difference). `None` without two samples on each side or with no
/// spread at all.
pub fn welch(d: f64, sa: f64, na: usize, sb: f64, nb: usize) -> Option<(f64, f64, f64)> {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    if na < 2 || nb < 2 {
        return None;
    }
    let (va, vb) = (sa * sa, sb * sb);
    let var = va + vb;
    if var.is_nan() || var <= 0.0 {
        return None;
    }
    // (va + vb)² / (va²/(na − 1) + vb²/(nb − 1)), in shares of the variance so that tiny
    // errors (1e-7 of a mean z/d) do not underflow when squared twice.
    let share = va / var;
    let dof = 1.0 / (share * share / (na - 1) as f64 + (1.0 - share).powi(2) / (nb - 1) as f64);
    let t = StudentsT::new(0.0, 1.0, dof).ok()?;
    let p = 2.0 * t.sf(d.abs() / var.sqrt());
    Some((dof, p, t.inverse_cdf(0.975) * var.sqrt()))
}

/// Each representative job's observables against the time step (rows of timestep_convergence:
/// one per job and fraction, with `of` and `rayleigh_fraction` among their params).
/// `steps` holds each reference's stage's own step, `pipeline_fraction` the file's. A change
/// counts against the step only above [`RESOLUTION`] of the value as well as above the seed
/// error. A row is matched to its reference by the reference's params (keys of
/// `pipeline.yaml`), and read through [`StepRow`].
fn convergence_points(
    rows: &[BTreeMap<String, Value>],
    refs: &[super::config::ConvergenceJob],
    steps: &[f64],
    pipeline_fraction: f64,
) -> Convergence {
    let typed: Vec<(&BTreeMap<String, Value>, StepRow)> = rows
        .iter()
        .filter_map(|r| Some((r, StepRow::from_row(r)?)))
        .collect();
    let fraction = |t: &StepRow| t.step.rayleigh_fraction;
    let mut points = Vec::new();
    for (r, &step) in refs.iter().zip(steps) {
        let mut mine: Vec<&StepRow> = typed
            .iter()
            .filter(|(row, t)| {
                t.step.of.as_deref() == Some(r.stage.as_str())
                    && super::job::params_match(row, &r.params)
            })
            .map(|(_, t)| t)
            .collect();
        mine.sort_by(|a, b| {
            fraction(b)
                .unwrap_or(0.0)
                .total_cmp(&fraction(a).unwrap_or(0.0))
        });
        let conditions = r
            .params
            .iter()
            .map(|(k, v)| format!("{k}={}", v.as_str().map_or(v.to_string(), str::to_string)))
            .collect::<Vec<_>>()
            .join(" ");
        for (obs, measured) in CONVERGED {
            if !mine.iter().any(|t| measured(t).0.is_some()) {
                continue;
            }
            let measured_at: Vec<(f64, Option<f64>, Option<f64>, usize)> = mine
                .iter()
                .filter_map(|t| {
                    let (v, se, n) = measured(t);
                    Some((fraction(t)?, v, se, n))
                })
                .collect();
            let at = |f: f64| measured_at.iter().find(|v| (v.0 - f).abs() < 1e-12);
            let finest = measured_at.last().filter(|v| v.0 < step);
            let mut p = ConvergencePoint {
                of: r.stage.clone(),
                conditions: conditions.clone(),
                observable: obs.to_string(),
                step,
                values: measured_at.iter().map(|v| (v.0, v.1, v.2)).collect(),
                change: None,
                change_sigma: None,
                change_in_sigma: None,
                change_dof: None,
                change_p_value: None,
                change_ci95: None,
                lowers_step: None,
            };
            if let (Some(a), Some(b)) = (at(step), finest)
                && let (Some(va), Some(vb)) = (a.1, b.1)
            {
                let d = va - vb;
                p.change = Some(d);
                if let (Some(sa), Some(sb)) = (a.2, b.2) {
                    let sg = (sa * sa + sb * sb).sqrt();
                    p.change_sigma = Some(sg);
                    p.change_in_sigma = (sg > 0.0).then(|| d / sg);
                    if let Some((dof, pv, half)) = welch(d, sa, a.3, sb, b.3) {
                        p.change_dof = Some(dof);
                        p.change_p_value = Some(pv);
                        p.change_ci95 = Some((d - half, d + half));
                        p.lowers_step = Some(
                            pv < TIMESTEP_ALPHA && d.abs() > sa && d.abs() > RESOLUTION * vb.abs(),
                        );
                    }
                }
            }
            points.push(p);
        }
    }
    Convergence {
        pipeline_fraction,
        alpha: TIMESTEP_ALPHA,
        rule: TIMESTEP_RULE.to_string(),
        points,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_calibrated_gamma_interval_is_where_the_curve_meets_target_minus_and_plus_sigma() {
        // Angles 20, 25, 28° at γ = 0, 1e-4, 1e-3 with seed errors 0.4, 0.6, 0.8; the
        // experiment 26 ± 0.3√3 (its standard error 0.3). The bracketing points are 1e-4 and
        // 1e-3: σ = √(0.3² + 0.7²).
        let pts = [
            (0.0, 20.0, Some(0.4)),
            (1e-4, 25.0, Some(0.6)),
            (1e-3, 28.0, Some(0.8)),
        ];
        let (g, sg, lo, hi) = gamma_interval(&pts, 26.0, 0.3 * 3f64.sqrt());
        let sg = sg.unwrap();
        assert!((sg - (0.09f64 + 0.49).sqrt()).abs() < 1e-12);
        let log_at = |a: f64| 10f64.powf(-4.0 + (a - 25.0) / 3.0);
        assert!((g.unwrap() - log_at(26.0)).abs() < 1e-12 * log_at(26.0));
        assert!((lo.unwrap() - log_at(26.0 - sg)).abs() < 1e-12 * log_at(26.0 - sg));
        assert!((hi.unwrap() - log_at(26.0 + sg)).abs() < 1e-12 * log_at(26.0 + sg));
        // A target the curve only just reaches: the upper end falls off the grid.
        let (g, _, lo, hi) = gamma_interval(&pts, 27.9, 0.3 * 3f64.sqrt());
        assert!(g.is_some() && lo.is_some() && hi.is_none());
        // Not reached: nothing.
        assert_eq!(gamma_interval(&pts, 30.0, 0.5), (None, None, None, None));
    }

    #[test]
    fn convergence_points_compare_the_pipeline_step_with_the_smallest() {
        use serde_json::json;
        let row = |f: f64, a: f64, se: f64| -> BTreeMap<String, Value> {
            [
                ("of", json!("calibrate_gamma")),
                ("range", json!("106-150")),
                ("gamma", json!(1e-4)),
                ("rayleigh_fraction", json!(f)),
                ("angle_deg", json!(a)),
                ("angle_seed_se", json!(se)),
                ("piles", json!(3)),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect()
        };
        let rows = vec![
            row(0.05, 20.0, 0.3),
            row(0.1, 20.2, 0.4),
            row(0.2, 21.0, 0.4),
        ];
        let refs = vec![super::super::config::ConvergenceJob {
            stage: "calibrate_gamma".into(),
            params: [
                ("range".to_string(), json!("106-150")),
                ("gamma".to_string(), json!(1e-4)),
            ]
            .into_iter()
            .collect(),
        }];
        let c = convergence_points(&rows, &refs, &[0.2], 0.2);
        assert_eq!(c.points.len(), 1, "only the angle is present");
        let p = &c.points[0];
        assert_eq!(p.step, 0.2);
        assert_eq!(p.observable, "angle_deg");
        assert_eq!(
            p.values.iter().map(|v| v.0).collect::<Vec<_>>(),
            [0.2, 0.1, 0.05]
        );
        assert!((p.change.unwrap() - 1.0).abs() < 1e-12);
        assert!((p.change_sigma.unwrap() - 0.5).abs() < 1e-12);
        assert!((p.change_in_sigma.unwrap() - 2.0).abs() < 1e-12);
        // Two σ over three piles at each step is not a change shown: Welch's degrees of freedom
        // (0.25)² / (0.4⁴/2 + 0.3⁴/2) = 3.709, and a t of 2 has a two-sided p between the
        // tabulated 0.1161 (4 degrees of freedom) and 0.1393 (3).
        assert!((p.change_dof.unwrap() - 0.0625 / (0.0256 / 2.0 + 0.0081 / 2.0)).abs() < 1e-12);
        let pv = p.change_p_value.unwrap();
        assert!(pv > 0.1161 && pv < 0.1393, "p = {pv}");
        let (lo, hi) = p.change_ci95.unwrap();
        assert!(lo < 0.0 && hi > 2.0 && ((lo + hi) / 2.0 - 1.0).abs() < 1e-12);
        assert_eq!(p.lowers_step, Some(false));
        assert_eq!(p.conditions, "gamma=0.0001 range=106-150");
        // Six σ is: t = 6 at 3.7 degrees of freedom has p < 0.01 (tabulated t at p = 0.01 and 3
        // degrees of freedom: 5.841), and the change is 7.5 seed errors.
        let mut far = rows.clone();
        far[2] = row(0.2, 23.0, 0.4);
        let c = convergence_points(&far, &refs, &[0.2], 0.2);
        let p = &c.points[0];
        assert!(p.change_p_value.unwrap() < 0.01);
        assert_eq!(p.lowers_step, Some(true));
        assert_eq!(c.alpha, TIMESTEP_ALPHA);
        assert_eq!(c.rule, TIMESTEP_RULE);
        // A stage with a step of its own (0.1) is compared at that step: 20.2 − 20.0 against
        // the seed error 0.4 at 0.1, within it.
        let c = convergence_points(&rows, &refs, &[0.1], 0.2);
        let p = &c.points[0];
        assert_eq!(p.step, 0.1);
        assert!((p.change.unwrap() - 0.2).abs() < 1e-12);
        assert_eq!(p.lowers_step, Some(false));
        // With one pile at a step there is no test, and no decision.
        let mut one = rows.clone();
        one[0].insert("piles".into(), json!(1));
        let c = convergence_points(&one, &refs, &[0.2], 0.2);
        assert_eq!(c.points[0].lowers_step, None);
        assert!(c.points[0].change_in_sigma.is_some());
    }

    #[test]
    fn welch_matches_the_tabulated_t_distribution() {
        // Equal errors over three samples each: 4 degrees of freedom, and the tabulated
        // two-sided 5 % point of t with 4 degrees of freedom is 2.776445.
        let s = 0.3;
        let d = 2.776445 * 2f64.sqrt() * s;
        let (dof, p, half) = welch(d, s, 3, s, 3).unwrap();
        assert!((dof - 4.0).abs() < 1e-12);
        assert!((p - 0.05).abs() < 1e-6, "p = {p}");
        assert!((half - d).abs() < 1e-6 * d);
        // One side known exactly (no spread): the other side's n − 1 degrees of freedom.
        let (dof, _, _) = welch(1.0, 0.5, 6, 0.0, 3).unwrap();
        assert!((dof - 5.0).abs() < 1e-12);
        // The sign of the change does not matter; no spread or one sample gives no test.
        assert_eq!(welch(-d, s, 3, s, 3).unwrap().1, p);
        assert_eq!(welch(1.0, 0.0, 3, 0.0, 3), None);
        assert_eq!(welch(1.0, 0.3, 1, 0.3, 3), None);
    }

    #[test]
    fn a_change_below_the_resolution_does_not_lower_the_step() {
        use serde_json::json;
        // A single layer's mean z/d: 1.00002 against 1.00001, seed errors of 1e-6: ten seed
        // errors, but 1e-5 of the value, below what the measurement resolves.
        let row = |f: f64, v: f64| -> BTreeMap<String, Value> {
            [
                ("of", json!("rake_size_ranges")),
                ("range", json!("106-150")),
                ("rayleigh_fraction", json!(f)),
                ("mean_z_over_d", json!(v)),
                ("mean_z_over_d_seed_se", json!(1e-6)),
                ("seeds", json!(3)),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect()
        };
        let rows = vec![row(0.05, 1.00001), row(0.2, 1.00002)];
        let refs = vec![super::super::config::ConvergenceJob {
            stage: "rake_size_ranges".into(),
            params: [("range".to_string(), json!("106-150"))]
                .into_iter()
                .collect(),
        }];
        let c = convergence_points(&rows, &refs, &[0.2], 0.2);
        let p = c
            .points
            .iter()
            .find(|p| p.observable == "mean_z_over_d")
            .unwrap();
        assert!(p.change_in_sigma.unwrap() > 5.0);
        assert!(p.change_p_value.unwrap() < TIMESTEP_ALPHA);
        assert_eq!(p.lowers_step, Some(false));
    }

    /// Points at the study's counts: (angle, its seed error, piles of 3 seeds).
    fn series(v: &[(Option<f64>, Option<f64>, usize)]) -> Vec<SizePoint> {
        [625, 1250, 2500, 5000, 10000]
            .iter()
            .zip(v)
            .map(|(&count, &(angle_deg, angle_seed_se, piles))| SizePoint {
                count,
                angle_deg,
                angle_seed_se,
                seeds: 3,
                piles,
            })
            .collect()
    }

    #[test]
    fn the_converged_count_is_the_first_that_agrees_with_every_larger_within_the_seed_error() {
        let se = Some(0.5); // σ of a pair: 0.5√2 = 0.707°
        let v = converged_count(&series(&[
            (Some(20.0), se, 3),
            (Some(22.0), se, 3),
            (Some(23.0), se, 3),
            (Some(23.2), se, 3),
            (Some(23.3), se, 3),
        ]));
        // 2.0 and 1.0 exceed σ; 2500 → 5000 moves by 0.2.
        assert_eq!(v.converged_count, Some(2500));
        assert_eq!(v.first_all_piled, Some(625));
        assert_eq!(v.note, None);
        assert_eq!(v.comparisons.len(), 4);
        let c = &v.comparisons[1];
        assert_eq!((c.count, c.next), (1250, 2500));
        assert!((c.change.unwrap() - 1.0).abs() < 1e-12);
        assert!((c.sigma.unwrap() - 0.5 * 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(c.agrees, Some(false));
        assert_eq!(
            v.comparisons.iter().map(|c| c.agrees).collect::<Vec<_>>(),
            [Some(false), Some(false), Some(true), Some(true)]
        );
        // The order of the input does not matter.
        let mut shuffled = series(&[
            (Some(20.0), se, 3),
            (Some(22.0), se, 3),
            (Some(23.0), se, 3),
            (Some(23.2), se, 3),
            (Some(23.3), se, 3),
        ]);
        shuffled.reverse();
        shuffled.swap(1, 3);
        assert_eq!(converged_count(&shuffled), v);
    }

    #[test]
    fn a_noisy_series_converges_only_where_neighbours_agree() {
        // Up and down: 625 and 2500 agree (0.1°) but are not neighbours; every neighbour pair
        // moves by more than σ = 0.707° until 5000 → 10000 (0.1°).
        let se = Some(0.5);
        let v = converged_count(&series(&[
            (Some(24.5), se, 3),
            (Some(22.0), se, 3),
            (Some(24.6), se, 3),
            (Some(23.0), se, 3),
            (Some(23.1), se, 3),
        ]));
        assert_eq!(v.converged_count, Some(5000));
        // Exactly on σ agrees: 20 → 25 with errors 3 and 4 (σ = 5); beyond it does not.
        let edge = |b: f64| {
            converged_count(&series(&[
                (Some(20.0), Some(3.0), 3),
                (Some(b), Some(4.0), 3),
            ]))
            .converged_count
        };
        assert_eq!(edge(25.0), Some(625));
        assert_eq!(edge(15.0), Some(625));
        assert_eq!(edge(25.000001), None);
    }

    #[test]
    fn a_series_that_keeps_moving_is_not_converged_and_says_so() {
        let se = Some(0.5);
        let v = converged_count(&series(&[
            (Some(20.0), se, 3),
            (Some(22.0), se, 3),
            (Some(24.0), se, 3),
            (Some(26.0), se, 3),
            (Some(28.0), se, 3),
        ]));
        assert_eq!(v.converged_count, None);
        assert_eq!(v.first_all_piled, Some(625));
        let note = v.note.unwrap();
        assert!(
            note.contains("not converged at the largest count run (10000 particles)"),
            "{note}"
        );
        // One seed: no seed error anywhere, so the rule cannot decide (never "agrees").
        let one: Vec<SizePoint> = series(&[
            (Some(20.0), None, 1),
            (Some(20.0), None, 1),
            (Some(20.0), None, 1),
        ])
        .into_iter()
        .map(|p| SizePoint { seeds: 1, ..p })
        .collect();
        let v = converged_count(&one);
        assert_eq!((v.converged_count, v.first_all_piled), (None, Some(625)));
        assert!(v.comparisons.iter().all(|c| c.agrees.is_none()));
        assert!(v.note.unwrap().contains("cannot decide"));
    }

    /// Angles on θ = 30 − 100·N^(−1/2) at N = 100, 400, 1,600 (x = 1/10, 1/20, 1/40), each
    /// ± 1°: θ∞ = 30 exactly, χ² = 0, and Var θ∞ = Σx² / (3Σx² − (Σx)²) = 0.013125 / 0.00875
    /// = 1.5. One degree more at N = 400 leaves χ² = δ²(1 − h) with the leverage h = 1/3 +
    /// (x − x̄)²/Σ(x − x̄)² = 1/3 + 1/42 = 5/14, so χ² = 9/14.
    #[test]
    fn the_large_pile_angle_of_a_known_power_law() {
        let at = |count, angle| SizePoint {
            count,
            angle_deg: Some(angle),
            angle_seed_se: Some(1.0),
            seeds: 3,
            piles: 3,
        };
        let exact = [at(100, 20.0), at(400, 25.0), at(1600, 27.5)];
        let e = extrapolate(&exact, 0.5).unwrap();
        assert!((e.angle_inf_deg - 30.0).abs() < 1e-9, "{e:?}");
        assert!((e.slope_deg + 100.0).abs() < 1e-7, "{e:?}");
        assert!(e.chi2 < 1e-18 && e.dof == 1, "{e:?}");
        assert!((e.angle_inf_se_deg - 1.5f64.sqrt()).abs() < 1e-12, "{e:?}");
        let bumped = [at(100, 20.0), at(400, 26.0), at(1600, 27.5)];
        let e = extrapolate(&bumped, 0.5).unwrap();
        assert!((e.chi2 - 9.0 / 14.0).abs() < 1e-12, "{e:?}");
        // Below three counts with an error: no fit; the verdict carries one per exponent.
        let mut two = exact.to_vec();
        two[1].angle_seed_se = None;
        assert_eq!(extrapolate(&two, 0.5), None);
        let v = converged_count(&exact);
        assert_eq!(
            v.extrapolations
                .iter()
                .map(|e| e.exponent)
                .collect::<Vec<_>>(),
            EXTRAPOLATION_EXPONENTS
        );
        assert!(converged_count(&two).extrapolations.is_empty());
    }

    #[test]
    fn a_pause_between_two_counts_is_not_convergence() {
        // The paper-profile study's 45–75 µm funnel (seed means and errors rounded): 625 and
        // 1,250 agree (0.17° against 0.60°), then the angle rises by 3.1° twice. 625 must agree
        // with every larger count; it does not, and neither does any later one.
        let v = converged_count(&series(&[
            (Some(9.35), Some(0.38), 3),
            (Some(9.52), Some(0.46), 3),
            (Some(12.66), Some(0.14), 3),
            (Some(15.77), Some(0.51), 3),
        ]));
        assert_eq!(v.comparisons[0].agrees, Some(true));
        assert_eq!(v.converged_count, None);
        assert_eq!(
            (v.first_all_piled, v.largest_all_piled),
            (Some(625), Some(5000))
        );
        let note = v.note.unwrap();
        assert!(
            note.contains("from 2500 to 5000 particles the angle moves by +3.11 ± 0.53° (5.9σ)"),
            "{note}"
        );
        // Once the later counts agree too, the pause is the converged count.
        let v = converged_count(&series(&[
            (Some(9.35), Some(0.38), 3),
            (Some(9.52), Some(0.46), 3),
            (Some(9.60), Some(0.14), 3),
            (Some(9.10), Some(0.51), 3),
        ]));
        assert_eq!(v.converged_count, Some(625));
    }

    #[test]
    fn a_count_that_lost_piles_cannot_be_the_converged_one() {
        // 625: no pile at all; 1250: 2 of 3 piles, agreeing with 2500 (0.1° against 0.28°) but
        // a failed pile disqualifies it; 2500 → 5000 jumps 2.9°; 5000 → 10000 agrees.
        let v = converged_count(&series(&[
            (None, None, 0),
            (Some(18.0), Some(0.2), 2),
            (Some(18.1), Some(0.2), 3),
            (Some(21.0), Some(0.3), 3),
            (Some(21.2), Some(0.3), 3),
        ]));
        assert_eq!(v.comparisons[0].agrees, None);
        assert_eq!(v.comparisons[1].agrees, Some(true));
        assert!(!v.comparisons[1].all_piled);
        assert_eq!(v.converged_count, Some(5000));
        assert_eq!(v.first_all_piled, Some(2500));
        assert_eq!(v.largest_all_piled, Some(10000));
        // Failures at every count: no pile-forming count at all.
        let v = converged_count(&series(&[
            (None, None, 0),
            (Some(5.0), Some(1.0), 2),
            (Some(5.1), Some(1.0), 2),
        ]));
        assert_eq!((v.converged_count, v.first_all_piled), (None, None));
        assert!(v.note.unwrap().contains("not converged"));
    }

    #[test]
    fn gamma_interpolates_in_log_and_from_zero_linearly() {
        let pts = [(0.0, 20.0), (1e-4, 25.0), (1e-3, 28.0), (1e-2, 35.0)];
        // Halfway in angle between 1e-4 and 1e-3 → geometric mean 3.16e-4.
        let g = interpolate_gamma(&pts, 26.5).unwrap();
        assert!((g - (1e-4f64 * 1e-3).sqrt()).abs() < 1e-12);
        // Between 0 and 1e-4: linear in γ.
        assert!((interpolate_gamma(&pts, 22.5).unwrap() - 0.5e-4).abs() < 1e-15);
        assert_eq!(interpolate_gamma(&pts, 40.0), None);
        assert_eq!(interpolate_gamma(&pts, 25.0), Some(1e-4));
    }
}
