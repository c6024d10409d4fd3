//! Stage summaries: what each stage's jobs add up to (Table 1 and the calibrated γ, the data of
//! Figs. 9–12 and of the gap analysis). Pure functions of the job results, so a summary is
//! recomputed identically whenever its jobs are unchanged.

use serde_json::Value;
use std::collections::BTreeMap;

use super::config::{Pipeline, StageDef};
pub use super::job::JobResult;
use super::job::{Job, JobSpec};
pub use super::summary::Summary;
use super::summary::{
    Calibration, ContactAngles, Critical, DropStats, GapAnalysis, RakeStats, RangeCalibration,
    SweepHistograms, finite, into_row,
};
use crate::analysis::gap;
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
        hash: String::new(),
    };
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
        let col =
            |f: &dyn Fn(&RakeResult) -> f64| mean_std(&rr.iter().map(|r| f(r)).collect::<Vec<_>>());
        let (ar, ar_sd) = col(&|r| r.area_ratio_mean);
        let (ar_cell, _) = col(&|r| r.area_ratio_std);
        let (vf, vf_sd) = col(&|r| r.volume_fraction_mean);
        let (vf_cell, _) = col(&|r| r.volume_fraction_std);
        let (z, z_sd) = col(&|r| r.mean_z_over_d.unwrap_or(f64::NAN));
        let (d, _) = col(&|r| r.mean_diameter);
        let min = |f: &dyn Fn(&RakeResult) -> f64| {
            finite(rr.iter().map(|r| f(r)).fold(f64::INFINITY, f64::min))
        };
        let stats = RakeStats {
            area_ratio: finite(ar),
            area_ratio_seed_std: finite(ar_sd),
            area_ratio_cell_std: finite(ar_cell),
            volume_fraction: finite(vf),
            volume_fraction_seed_std: finite(vf_sd),
            volume_fraction_cell_std: finite(vf_cell),
            mean_z_over_d: finite(z),
            mean_z_over_d_seed_std: finite(z_sd),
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
    match def {
        StageDef::CalibrateGamma {
            experiment_deg,
            fallback_gamma,
            ..
        } => {
            for (p, rs) in &groups {
                let dr: Vec<&DropResult> = rs
                    .iter()
                    .filter_map(|r| {
                        if let JobResult::Drop(x) = r {
                            Some(x)
                        } else {
                            None
                        }
                    })
                    .collect();
                let angles: Vec<f64> = dr.iter().filter_map(|d| d.angle_deg).collect();
                let (m, sd) = mean_std(&angles);
                let (spread, _) =
                    mean_std(&dr.iter().filter_map(|d| d.spread_deg).collect::<Vec<_>>());
                let stats = DropStats {
                    angle_deg: finite(m),
                    angle_seed_std: finite(sd),
                    sector_spread_deg: finite(spread),
                    failures: dr.iter().filter_map(|d| d.failure.clone()).collect(),
                    particles: dr.iter().map(|d| d.particles).sum(),
                    removed: dr.iter().map(|d| d.removed).sum(),
                    on_dish: dr.iter().map(|d| d.on_dish).sum(),
                    in_funnel: dr.iter().map(|d| d.in_funnel).sum(),
                };
                s.rows.push(into_row(p, &stats));
            }
            // Calibration per range, then the geometric mean over ranges.
            let rows = s.drop_rows();
            let mut per_range = BTreeMap::new();
            let mut found = Vec::new();
            for (range, target) in experiment_deg {
                let mut pts: Vec<(f64, f64)> = rows
                    .iter()
                    .filter(|r| r.at.range.as_deref() == Some(range.as_str()))
                    .filter_map(|r| Some((r.at.gamma?, r.stats.angle_deg?)))
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                let g = interpolate_gamma(&pts, target[0]);
                if let Some(g) = g {
                    found.push(g);
                }
                per_range.insert(
                    range.clone(),
                    RangeCalibration {
                        target_deg: target[0],
                        gamma: g,
                        bracketed: g.is_some(),
                    },
                );
            }
            let overall = if found.is_empty() {
                None
            } else {
                Some(
                    (found.iter().map(|g| g.max(1e-12).ln()).sum::<f64>() / found.len() as f64)
                        .exp(),
                )
            };
            // Downstream uses the calibration; when nothing is bracketed, the stated fallback.
            s.calibrated_gamma = Some(overall.unwrap_or(*fallback_gamma));
            s.extra = to_extra(&Calibration {
                per_range,
                calibrated_gamma: overall,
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

#[cfg(test)]
mod tests {
    use super::*;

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
