//! Tolerance bands (`bands.yaml`): checks of the figure data. A *band* must pass (CI fails
//! otherwise); a *comparison* is reported with its gap and never fails. Every entry names its
//! source: a claim or number of the paper (`paper-facts.yaml`) or a physical argument.

use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

use super::summary::{DropRow, RakeRow, Summary};

/// The paper's Table 1: its simulated angle of repose [°] per size range and surface energy γ
/// [J/m²] (`None`: the table's dash, no pile). The one copy in the code: the figures draw it,
/// and a test checks the `table1_angle` entries of `bands.yaml` and the recordings
/// `examples/recordings/paper-table1.yaml` against it.
pub const PAPER_TABLE1: &[(&str, f64, Option<f64>)] = &[
    ("45-75", 0.0, Some(20.5)),
    ("75-106", 0.0, Some(21.1)),
    ("106-150", 0.0, Some(19.7)),
    ("45-75", 1e-4, Some(25.4)),
    ("75-106", 1e-4, Some(25.3)),
    ("106-150", 1e-4, Some(24.5)),
    ("45-75", 1e-3, Some(28.5)),
    ("75-106", 1e-3, Some(28.4)),
    ("106-150", 1e-3, Some(29.5)),
    ("45-75", 1e-2, None),
    ("75-106", 1e-2, Some(35.1)),
    ("106-150", 1e-2, Some(36.1)),
];

/// The bands file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BandsFile {
    pub entries: Vec<Entry>,
}

/// `band` (must pass) or `comparison` (reported).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    Band,
    Comparison,
}

/// One check.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Entry {
    pub id: String,
    pub kind: Kind,
    /// What is checked (see [`evaluate`]).
    pub check: String,
    /// Where the band comes from.
    pub source: String,
    /// Profiles it applies to (all when empty).
    #[serde(default)]
    pub profiles: Vec<String>,
    #[serde(default)]
    pub min: Option<f64>,
    #[serde(default)]
    pub max: Option<f64>,
    /// Reference value (comparisons).
    #[serde(default)]
    pub expected: Option<f64>,
    /// Condition selectors.
    #[serde(default)]
    pub range: Option<String>,
    #[serde(default)]
    pub gamma: Option<f64>,
    #[serde(default)]
    pub diameters_from: Option<f64>,
    #[serde(default)]
    pub diameters_to: Option<f64>,
    /// Which area ratio a raking claim reads: `whole` (the platform, the paper's definition;
    /// default) or `deposited` (the deposited region alone).
    #[serde(default)]
    pub region: Option<String>,
}

/// The outcome of one entry.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub id: String,
    pub kind: Kind,
    pub value: String,
    pub band: String,
    pub source: String,
    /// `Some(true/false)` for bands; `None` for comparisons.
    pub pass: Option<bool>,
    /// The gap of a comparison, in words (degrees, factor, σ).
    pub gap: String,
    /// The gap in units of the combined uncertainty (for a claim of an order: its least
    /// margin, negative when reversed); `None` without an uncertainty (one seed).
    pub sigma: Option<f64>,
    /// The stages the entry reads that have no stored summary (a profile part-way through).
    pub missing_stages: Vec<String>,
    /// Whether the entry was evaluated: false when none of the stages it reads has a summary,
    /// and then `pass` is `None`, also for a band (it neither holds nor fails).
    pub evaluated: bool,
}

/// Margin [σ] from which a difference counts as significant: 2σ (about 95 % for a normal
/// error; with 3 seeds a t-distribution would ask for more, so "significant" is generous).
pub const SIGNIFICANT_SIGMA: f64 = 2.0;

/// A value with its standard error (`None`: unknown, e.g. one seed).
#[derive(Debug, Clone, Copy)]
pub struct Measured {
    pub value: f64,
    pub se: Option<f64>,
}

/// `a − b` in units of their combined standard error.
pub fn margin_sigma(a: Measured, b: Measured) -> Option<f64> {
    let s = (a.se? * a.se? + b.se? * b.se?).sqrt();
    (s > 0.0).then(|| (a.value - b.value) / s)
}

/// The verdict on a claim made of inequalities `a > b`: whether all hold on the means, the
/// least margin in σ (`None` when an uncertainty is missing), and the words: "holds" only when
/// every step is at least [`SIGNIFICANT_SIGMA`], "does not hold" (significantly) only when a
/// reversal is, and "within noise" otherwise.
pub fn order_verdict(steps: &[(Measured, Measured)]) -> (bool, Option<f64>, String) {
    let holds = !steps.is_empty() && steps.iter().all(|(a, b)| a.value > b.value);
    let margins: Option<Vec<f64>> = steps.iter().map(|(a, b)| margin_sigma(*a, *b)).collect();
    let least = margins
        .as_ref()
        .filter(|m| !m.is_empty())
        .map(|m| m.iter().cloned().fold(f64::INFINITY, f64::min));
    let words = match (holds, least) {
        (_, None) => format!(
            "{} (no seed uncertainty: one seed)",
            if holds { "holds" } else { "does not hold" }
        ),
        (true, Some(m)) if m >= SIGNIFICANT_SIGMA => {
            format!("holds: every step significant (least {m:.1}σ)")
        }
        (true, Some(m)) => {
            format!(
                "holds on the means, within noise only (least step {m:.1}σ < {SIGNIFICANT_SIGMA}σ)"
            )
        }
        (false, Some(m)) if m <= -SIGNIFICANT_SIGMA => {
            format!("does not hold: reversed by {:.1}σ", -m)
        }
        (false, Some(m)) => format!(
            "does not hold on the means, but within noise (worst step {m:+.1}σ, |·| < {SIGNIFICANT_SIGMA}σ)"
        ),
    };
    (holds, least, words)
}

/// Why a bands file cannot be loaded.
#[derive(Debug, thiserror::Error)]
pub enum BandsError {
    /// The file cannot be read, or does not fit the bands format.
    #[error(transparent)]
    File(#[from] crate::yaml::FileError),
    /// An entry reads, but cannot be checked as written (an unknown check, profile or
    /// condition, a band without bounds, …): the line of its `id`, the entry and what to do.
    #[error("{}:{line}: entries[{index}] (id {id}): {problem}", .path.display())]
    Entry {
        path: std::path::PathBuf,
        line: usize,
        index: usize,
        id: String,
        problem: String,
    },
}

/// Every check [`evaluate`] knows: its name, the selectors it needs (`range`, `gamma`,
/// `expected`), whether it reads an area ratio (and so takes `region`) and whether it compares a
/// value with `min`/`max` (the others are yes/no claims, which take neither).
pub const CHECKS: &[Check] = &[
    Check::new("mass_accounted", &[], false, false, RAKING),
    Check::new("lowest_bottom_over_d", &[], false, true, RAKING),
    Check::new("min_mean_z_over_d", &[], false, true, RAKING),
    Check::new(
        "area_ratio_decreasing_with_size",
        &[],
        true,
        false,
        &["rake_size_ranges"],
    ),
    Check::new("fig10_extremes", &[], true, false, &["rake_speed_gap"]),
    Check::new("fig10_middle", &[], true, false, &["rake_speed_gap"]),
    Check::new(
        "mean_z_over_d_in",
        &[],
        false,
        true,
        &["monodisperse_sweep"],
    ),
    Check::new("sweep_threshold", &[], false, true, &["gap_analysis"]),
    Check::new("contact_angle_peak", &[], false, true, &["contact_angles"]),
    Check::new("repose_rises_with_gamma", &[], false, false, CALIBRATION),
    Check::new(
        "table1_angle",
        &["range", "gamma", "expected"],
        false,
        false,
        CALIBRATION,
    ),
    Check::new("table1_size_independence", &[], false, false, CALIBRATION),
    Check::new("calibrated_gamma", &[], false, false, CALIBRATION),
    Check::new("experimental_angle", &["range"], false, false, CALIBRATION),
];

/// The stages whose raking rows the physical invariants read.
const RAKING: &[&str] = &["rake_size_ranges", "rake_speed_gap", "monodisperse_sweep"];
/// The stage Table 1's checks read.
const CALIBRATION: &[&str] = &["calibrate_gamma"];

/// What a check of [`CHECKS`] reads.
#[derive(Debug, Clone, Copy)]
pub struct Check {
    pub name: &'static str,
    pub needs: &'static [&'static str],
    pub reads_area: bool,
    pub bounded: bool,
    /// The stage summaries it reads: with none of them stored the entry is not run (a
    /// profile part-way through), which is said as such rather than as a failed band.
    pub reads: &'static [&'static str],
}

impl Check {
    const fn new(
        name: &'static str,
        needs: &'static [&'static str],
        reads_area: bool,
        bounded: bool,
        reads: &'static [&'static str],
    ) -> Check {
        Check {
            name,
            needs,
            reads_area,
            bounded,
            reads,
        }
    }
}

/// What the pipeline file defines that entries may name: its profiles, size ranges and the
/// calibration's grid of surface energies.
#[derive(Debug, Clone, Default)]
pub struct Known {
    pub profiles: Vec<String>,
    pub ranges: Vec<String>,
    pub gammas: Vec<f64>,
}

/// Loads `bands.yaml`, and checks that every entry can be evaluated as written: each problem
/// names the entry's line, its index and id, and what to write instead (an unknown check
/// would otherwise be a failed band, an unknown profile a band silently never checked).
pub fn load(path: &Path, known: &Known) -> Result<BandsFile, BandsError> {
    let bands: BandsFile = crate::yaml::load(path)?;
    if let Some((index, problem)) = first_problem(&bands, known) {
        let id = bands.entries[index].id.clone();
        let earlier = bands.entries[..index].iter().filter(|e| e.id == id).count();
        let line = std::fs::read_to_string(path)
            .ok()
            .and_then(|text| line_of_id(&text, &id, earlier))
            .unwrap_or(0);
        return Err(BandsError::Entry {
            path: path.to_path_buf(),
            line,
            index,
            id,
            problem,
        });
    }
    Ok(bands)
}

/// The 1-based line of the entry whose `id` is `id`, after `skip` earlier entries of that id.
fn line_of_id(text: &str, id: &str, skip: usize) -> Option<usize> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| {
            l.split("id:").skip(1).any(|rest| {
                let token = rest.trim_start().trim_start_matches(['"', '\'']);
                let end = token
                    .find(|c: char| {
                        c == ',' || c == '}' || c == '"' || c == '\'' || c.is_whitespace()
                    })
                    .unwrap_or(token.len());
                &token[..end] == id
            })
        })
        .nth(skip)
        .map(|(i, _)| i + 1)
}

/// The first entry that cannot be evaluated as written, and why.
fn first_problem(bands: &BandsFile, known: &Known) -> Option<(usize, String)> {
    let list = |xs: &[String]| xs.join(", ");
    let mut seen = std::collections::BTreeSet::new();
    for (i, e) in bands.entries.iter().enumerate() {
        let problem = if !seen.insert(e.id.as_str()) {
            Some(format!(
                "the id `{}` is used twice; give each entry its own",
                e.id
            ))
        } else if let Some(c) = CHECKS.iter().find(|c| c.name == e.check) {
            let given = |k: &str| match k {
                "range" => e.range.is_some(),
                "gamma" => e.gamma.is_some(),
                _ => e.expected.is_some(),
            };
            let bounds = e.min.is_some() || e.max.is_some();
            if let Some(k) = c.needs.iter().find(|k| !given(k)) {
                Some(format!("check `{}` needs `{k}`", e.check))
            } else if c.bounded && e.kind == Kind::Band && !bounds {
                Some(format!(
                    "a band of check `{}` needs `min`, `max` or both",
                    e.check
                ))
            } else if !c.bounded && bounds {
                Some(format!(
                    "check `{}` is a yes/no claim: it takes no `min` or `max`",
                    e.check
                ))
            } else if let Some((a, b)) = e.min.zip(e.max).filter(|(a, b)| a > b) {
                Some(format!("min {a} is above max {b}"))
            } else if let Some(r) = e
                .region
                .as_deref()
                .filter(|r| !["whole", "deposited"].contains(r))
            {
                Some(format!(
                    "region `{r}`: write `whole` (the default) or `deposited`"
                ))
            } else if e.region.is_some() && !c.reads_area {
                Some(format!(
                    "check `{}` reads no area ratio, so `region` means nothing there",
                    e.check
                ))
            } else if let Some(p) = e.profiles.iter().find(|p| !known.profiles.contains(p)) {
                Some(format!(
                    "profile `{p}` is not in the pipeline file (profiles: {})",
                    list(&known.profiles)
                ))
            } else if let Some(r) = e.range.as_ref().filter(|r| !known.ranges.contains(r)) {
                Some(format!(
                    "range `{r}` is not a size range of the pipeline file ({})",
                    list(&known.ranges)
                ))
            } else if let Some(g) = e.gamma.filter(|g| {
                !known
                    .gammas
                    .iter()
                    .any(|x| (x - g).abs() <= 1e-12 * x.abs().max(1e-30))
            }) {
                Some(format!(
                    "gamma {g} is not on calibrate_gamma's grid ({})",
                    known
                        .gammas
                        .iter()
                        .map(|x| x.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            } else if let Some((k, v)) = [
                ("diameters_from", e.diameters_from),
                ("diameters_to", e.diameters_to),
            ]
            .into_iter()
            .find_map(|(k, v)| v.filter(|d| !(*d > 0.0)).map(|d| (k, d)))
            {
                Some(format!("{k} {v} is not a diameter: give it in metres, > 0"))
            } else {
                None
            }
        } else {
            Some(format!(
                "unknown check `{}`; the checks: {}",
                e.check,
                CHECKS.iter().map(|c| c.name).collect::<Vec<_>>().join(", ")
            ))
        };
        if let Some(p) = problem {
            return Some((i, p));
        }
    }
    None
}

/// The raking rows of `stage` (none if it has no summary).
fn rake_rows(s: &BTreeMap<String, Summary>, stage: &str) -> Vec<RakeRow> {
    s.get(stage).map(Summary::rake_rows).unwrap_or_default()
}

/// The drop rows of calibrate_gamma.
fn drop_rows(s: &BTreeMap<String, Summary>) -> Vec<DropRow> {
    s.get("calibrate_gamma")
        .map(Summary::drop_rows)
        .unwrap_or_default()
}

/// The raking rows of every raking stage.
fn all_rake_rows(s: &BTreeMap<String, Summary>) -> Vec<RakeRow> {
    ["rake_size_ranges", "rake_speed_gap", "monodisperse_sweep"]
        .iter()
        .flat_map(|st| rake_rows(s, st))
        .collect()
}

/// The area ratio of a raking row that an entry reads (its `region`), with its seed error.
fn area_of(e: &Entry, r: &RakeRow) -> Option<Measured> {
    let (v, se) = match e.region.as_deref() {
        Some("deposited") => (
            r.stats.deposited_area_ratio,
            r.stats.deposited_area_ratio_seed_se,
        ),
        _ => (r.stats.area_ratio, r.stats.area_ratio_seed_se),
    };
    Some(Measured { value: v?, se })
}

fn fmt_band(e: &Entry) -> String {
    match (e.min, e.max) {
        (Some(a), Some(b)) => format!("[{a}, {b}]"),
        (Some(a), None) => format!(">= {a}"),
        (None, Some(b)) => format!("<= {b}"),
        _ => "as stated".into(),
    }
}

/// Evaluates every entry that applies to `profile` against the stage summaries.
pub fn evaluate(bands: &BandsFile, profile: &str, s: &BTreeMap<String, Summary>) -> Vec<Outcome> {
    let mut out = Vec::new();
    for e in &bands.entries {
        if !e.profiles.is_empty() && !e.profiles.iter().any(|p| p == profile) {
            continue;
        }
        let reads = CHECKS
            .iter()
            .find(|c| c.name == e.check)
            .map_or(&[][..], |c| c.reads);
        let missing_stages: Vec<String> = reads
            .iter()
            .filter(|st| !s.contains_key(**st))
            .map(|st| st.to_string())
            .collect();
        if !reads.is_empty() && missing_stages.len() == reads.len() {
            out.push(Outcome {
                id: e.id.clone(),
                kind: e.kind,
                value: "not run".into(),
                band: outcome_band(e),
                source: e.source.clone(),
                pass: None,
                gap: format!(
                    "not run: no summary of {} is stored for this profile",
                    missing_stages.join(", ")
                ),
                sigma: None,
                missing_stages,
                evaluated: false,
            });
            continue;
        }
        let within = |x: f64| e.min.is_none_or(|a| x >= a) && e.max.is_none_or(|b| x <= b);
        let mut sigma: Option<f64> = None;
        let (value, pass, gap): (String, Option<bool>, String) = match e.check.as_str() {
            // Physical invariants over every raking stage.
            "mass_accounted" => {
                let all: Vec<bool> = all_rake_rows(s)
                    .iter()
                    .map(|r| r.stats.mass_accounted)
                    .collect();
                let ok = !all.is_empty() && all.iter().all(|b| *b);
                (
                    format!(
                        "{} of {} runs",
                        all.iter().filter(|b| **b).count(),
                        all.len()
                    ),
                    Some(ok),
                    String::new(),
                )
            }
            "lowest_bottom_over_d" => {
                let v = all_rake_rows(s)
                    .iter()
                    .filter_map(|r| r.stats.lowest_bottom_over_d)
                    .fold(f64::INFINITY, f64::min);
                (
                    format!("{v:.4}"),
                    Some(v.is_finite() && within(v)),
                    String::new(),
                )
            }
            "min_mean_z_over_d" => {
                let v = all_rake_rows(s)
                    .iter()
                    .filter_map(|r| r.stats.mean_z_over_d)
                    .fold(f64::INFINITY, f64::min);
                (
                    format!("{v:.4}"),
                    Some(v.is_finite() && within(v)),
                    String::new(),
                )
            }
            // Fig. 9: area ratio falls as the mean particle size rises.
            "area_ratio_decreasing_with_size" => {
                let mut pts: Vec<(f64, Measured)> = rake_rows(s, "rake_size_ranges")
                    .iter()
                    .filter_map(|r| Some((r.stats.mean_diameter?, area_of(e, r)?)))
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                let steps: Vec<(Measured, Measured)> =
                    pts.windows(2).map(|w| (w[0].1, w[1].1)).collect();
                let (ok, m, words) = order_verdict(&steps);
                sigma = m;
                if pts.len() < 2 {
                    (
                        "missing".into(),
                        Some(false),
                        "not measured (the stored results have no such values)".into(),
                    )
                } else {
                    (
                        pts.iter()
                            .map(|p| fmt_measured(p.1, 3))
                            .collect::<Vec<_>>()
                            .join(" > "),
                        Some(ok && pts.len() >= 2),
                        if e.kind == Kind::Comparison {
                            words
                        } else {
                            String::new()
                        },
                    )
                }
            }
            // Fig. 10 ordering.
            "fig10_extremes" | "fig10_middle" => {
                let rows = rake_rows(s, "rake_speed_gap");
                let get = |v: f64, g: f64| {
                    rows.iter()
                        .find(|r| {
                            r.at.speed.is_some_and(|x| (x - v).abs() < 1e-9)
                                && r.at.gap.is_some_and(|x| (x - g).abs() < 1e-12)
                        })
                        .and_then(|r| area_of(e, r))
                };
                match (
                    get(0.04, 150e-6),
                    get(0.04, 80e-6),
                    get(0.15, 150e-6),
                    get(0.15, 80e-6),
                ) {
                    (Some(a), Some(b), Some(c), Some(d)) => {
                        let v = format!(
                            "(40,150) {}, (40,80) {}, (150,150) {}, (150,80) {}",
                            fmt_measured(a, 3),
                            fmt_measured(b, 3),
                            fmt_measured(c, 3),
                            fmt_measured(d, 3)
                        );
                        // (40,150) densest, (150,80) sparsest; or (40,80) > (150,150).
                        let steps = if e.check == "fig10_extremes" {
                            vec![(a, b), (a, c), (a, d), (b, d), (c, d)]
                        } else {
                            vec![(b, c)]
                        };
                        let (ok, m, words) = order_verdict(&steps);
                        sigma = m;
                        (v, Some(ok), words)
                    }
                    _ => (
                        "missing".into(),
                        Some(false),
                        "not measured (the stored results have no such values)".into(),
                    ),
                }
            }
            // Fig. 11(c): mean z/d over a range of diameters.
            "mean_z_over_d_in" => {
                let sel: Vec<(f64, f64)> = rake_rows(s, "monodisperse_sweep")
                    .iter()
                    .filter_map(|r| Some((r.at.diameter?, r.stats.mean_z_over_d?)))
                    .filter(|(d, _)| {
                        e.diameters_from.is_none_or(|a| *d >= a - 1e-12)
                            && e.diameters_to.is_none_or(|b| *d <= b + 1e-12)
                    })
                    .collect();
                let ok = !sel.is_empty() && sel.iter().all(|(_, z)| within(*z));
                (
                    sel.iter()
                        .map(|(d, z)| format!("{:.0} µm: {z:.3}", d * 1e6))
                        .collect::<Vec<_>>()
                        .join(", "),
                    Some(ok),
                    String::new(),
                )
            }
            "sweep_threshold" => {
                let t = s
                    .get("gap_analysis")
                    .and_then(Summary::gap_analysis)
                    .and_then(|g| g.threshold);
                match t {
                    Some((lo, hi)) => (
                        format!("between {:.0} and {:.0} µm", lo * 1e6, hi * 1e6),
                        Some(within(lo) && within(hi)),
                        String::new(),
                    ),
                    None => (
                        "no threshold (the sweep has no single step from piled to single layer)"
                            .into(),
                        Some(false),
                        String::new(),
                    ),
                }
            }
            "contact_angle_peak" => {
                let p = s
                    .get("contact_angles")
                    .and_then(Summary::contact_angles)
                    .and_then(|c| c.peak_deg);
                match p {
                    Some(p) => (format!("{p:.1}°"), Some(within(p)), String::new()),
                    None => ("no angles".into(), Some(false), String::new()),
                }
            }
            // Table 1: the angle rises with γ in every size range.
            // Table 1: the angle rises with γ in every size range. With seeds, a step that goes
            // down by less than 2σ is noise, not a contradiction: the band holds when, in every
            // range, the angle at the largest γ that formed a pile exceeds the angle at the
            // smallest, and no step between neighbouring γ is reversed by 2σ or more
            // ([`SIGNIFICANT_SIGMA`]); the value says which steps rise only within noise.
            "repose_rises_with_gamma" => {
                let mut by: BTreeMap<String, Vec<(f64, Measured)>> = BTreeMap::new();
                for r in drop_rows(s) {
                    if let (Some(rg), Some(g), Some(a)) =
                        (r.at.range, r.at.gamma, r.stats.angle_deg)
                    {
                        by.entry(rg).or_default().push((
                            g,
                            Measured {
                                value: a,
                                se: r.stats.angle_seed_se,
                            },
                        ));
                    }
                }
                // Over the surface energies that formed a pile; at least two per range.
                let mut ok = !by.is_empty();
                let mut txt = Vec::new();
                let mut least: Option<f64> = None;
                for (rg, mut v) in by {
                    v.sort_by(|a, b| a.0.total_cmp(&b.0));
                    let steps: Vec<(Measured, Measured)> =
                        v.windows(2).map(|w| (w[1].1, w[0].1)).collect();
                    let (_, m, words) = order_verdict(&steps);
                    let reversed = steps.iter().any(|(hi, lo)| {
                        margin_sigma(*hi, *lo)
                            .map_or(hi.value <= lo.value, |z| z <= -SIGNIFICANT_SIGMA)
                    });
                    let overall = v.len() >= 2 && v[v.len() - 1].1.value > v[0].1.value;
                    ok &= overall && !reversed;
                    if let Some(m) = m {
                        least = Some(least.map_or(m, |l: f64| l.min(m)));
                    }
                    txt.push(format!(
                        "{rg}: {} ({words})",
                        v.iter()
                            .map(|p| fmt_measured(p.1, 1))
                            .collect::<Vec<_>>()
                            .join(" → ")
                    ));
                }
                sigma = least;
                (txt.join("; "), Some(ok), String::new())
            }
            // Comparisons with the paper's numbers.
            "table1_angle" => {
                let rows = drop_rows(s);
                let v = rows.iter().find(|r| {
                    r.at.range.as_deref() == e.range.as_deref()
                        && r.at
                            .gamma
                            .zip(e.gamma)
                            .is_some_and(|(a, b)| (a - b).abs() <= 1e-12 * b.abs().max(1e-30))
                });
                match (v.and_then(|r| r.stats.angle_deg), e.expected) {
                    (Some(a), Some(x)) => {
                        // The paper's Table 1 is one simulation per cell with no stated
                        // uncertainty: σ is our seed standard error alone.
                        let se = v.and_then(|r| r.stats.angle_seed_se);
                        sigma = margin_sigma(
                            Measured { value: a, se },
                            Measured {
                                value: x,
                                se: Some(0.0),
                            },
                        );
                        (
                            format!("{}°", fmt_measured(Measured { value: a, se }, 1)),
                            None,
                            format!(
                                "{:+.1}° vs paper {x}°{}",
                                a - x,
                                sigma.map_or(String::new(), |z| format!(" ({z:+.1}σ)"))
                            ),
                        )
                    }
                    (None, _) => ("no pile".into(), None, "not measured".into()),
                    _ => ("?".into(), None, String::new()),
                }
            }
            "table1_size_independence" => {
                let mut by: BTreeMap<String, Vec<f64>> = BTreeMap::new();
                for r in drop_rows(s) {
                    if let (Some(g), Some(a)) = (r.at.gamma, r.stats.angle_deg) {
                        by.entry(format!("{g:e}")).or_default().push(a);
                    }
                }
                let spread: Vec<String> = by
                    .iter()
                    .map(|(g, v)| {
                        format!(
                            "γ={g}: {:.1}°",
                            v.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
                                - v.iter().cloned().fold(f64::INFINITY, f64::min)
                        )
                    })
                    .collect();
                ("max − min over ranges".into(), None, spread.join(", "))
            }
            "calibrated_gamma" => {
                let cal = s.get("calibrate_gamma").and_then(Summary::calibration);
                let c = cal.as_ref().and_then(|c| c.calibrated_gamma);
                match c {
                    Some(g) => {
                        let meier = (2.5e-5..=4.0e-4).contains(&g);
                        let (lo, hi) = cal.as_ref().map_or((None, None), |c| {
                            (c.calibrated_gamma_low, c.calibrated_gamma_high)
                        });
                        let fmt_end = |x: Option<f64>| {
                            x.map_or("off the grid".to_string(), |x| format!("{x:.2e}"))
                        };
                        let paper_inside = match (lo, hi) {
                            (Some(l), Some(h)) => {
                                if (l.min(h)..=l.max(h)).contains(&1e-4) {
                                    "the paper's 1e-4 inside it"
                                } else {
                                    "the paper's 1e-4 outside it"
                                }
                            }
                            _ => "open-ended",
                        };
                        (
                            format!("{g:.3e} J/m² (1σ: {} – {})", fmt_end(lo), fmt_end(hi)),
                            None,
                            format!(
                                "{:.2}× the paper's 1e-4, {paper_inside}; {} Meier's 2.5e-5–4e-4",
                                g / 1e-4,
                                if meier { "inside" } else { "outside" }
                            ),
                        )
                    }
                    None => (
                        "not bracketed by the grid".into(),
                        None,
                        "the simulated angles do not reach the experimental ones".into(),
                    ),
                }
            }
            "experimental_angle" => {
                // The angle at the calibrated γ, per range, against the experiment.
                let per = s
                    .get("calibrate_gamma")
                    .and_then(Summary::calibration)
                    .and_then(|c| c.per_range.get(e.range.as_deref().unwrap_or("")).cloned());
                match per.as_ref().and_then(|p| p.gamma) {
                    Some(g) => (
                        format!(
                            "γ = {g:.3e} J/m² reproduces it{}",
                            per.as_ref()
                                .and_then(|p| p.sigma_deg)
                                .map_or(String::new(), |sg| format!(" (match σ {sg:.2}°)"))
                        ),
                        None,
                        format!("{:.2}× the paper's 1e-4", g / 1e-4),
                    ),
                    None => (
                        "not reached on the grid".into(),
                        None,
                        "the model's angles stay off the experiment's".into(),
                    ),
                }
            }
            other => (
                format!("unknown check `{other}`"),
                Some(false),
                String::new(),
            ),
        };
        // A comparison made of a yes/no claim reports whether the claim holds.
        let gap = if e.kind == Kind::Comparison && gap.is_empty() {
            match pass {
                Some(true) => "holds, as the paper says".to_string(),
                Some(false) => "does not hold".to_string(),
                None => String::new(),
            }
        } else {
            gap
        };
        // An invariant over several stages states which of them it could not read.
        let value = if missing_stages.is_empty() {
            value
        } else {
            format!("{value} (not run: {})", missing_stages.join(", "))
        };
        out.push(Outcome {
            id: e.id.clone(),
            kind: e.kind,
            value,
            band: outcome_band(e),
            source: e.source.clone(),
            pass: if e.kind == Kind::Band {
                pass.or(Some(false))
            } else {
                None
            },
            gap,
            sigma,
            missing_stages,
            evaluated: true,
        });
    }
    out
}

/// The band column of an entry: its bounds, or a comparison's paper value.
fn outcome_band(e: &Entry) -> String {
    if e.kind == Kind::Band {
        fmt_band(e)
    } else {
        e.expected
            .map(|x| format!("paper {x}"))
            .unwrap_or_else(|| "—".into())
    }
}

/// The ids of the entries that were not run (none of their stages has a summary), in table
/// order.
pub fn not_run(outcomes: &[Outcome]) -> Vec<&str> {
    outcomes
        .iter()
        .filter(|o| !o.evaluated)
        .map(|o| o.id.as_str())
        .collect()
}

/// A value with its standard error: `0.175 ± 0.021` (the value alone without one).
pub fn fmt_measured(m: Measured, decimals: usize) -> String {
    match m.se {
        Some(se) => format!("{:.*} ± {:.*}", decimals, m.value, decimals, se),
        None => format!("{:.*}", decimals, m.value),
    }
}

/// The ids of the bands that failed (comparisons never fail), in table order.
pub fn failed(outcomes: &[Outcome]) -> Vec<&str> {
    outcomes
        .iter()
        .filter(|o| o.pass == Some(false))
        .map(|o| o.id.as_str())
        .collect()
}

/// The table `replicate check` prints.
pub fn table(outcomes: &[Outcome]) -> String {
    let mut t = String::from(
        "| entry | kind | value | band | source | result |\n|---|---|---|---|---|---|\n",
    );
    for o in outcomes {
        let result = match o.pass {
            _ if !o.evaluated => "NOT RUN".to_string(),
            Some(true) => "pass".to_string(),
            Some(false) => "FAIL".to_string(),
            None => format!("gap: {}", o.gap),
        };
        t += &format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            o.id,
            if o.kind == Kind::Band {
                "band"
            } else {
                "comparison"
            },
            o.value,
            o.band,
            o.source,
            result
        );
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_failed_bands_are_listed() {
        let o = |id: &str, kind: Kind, pass: Option<bool>| Outcome {
            id: id.into(),
            kind,
            value: String::new(),
            band: String::new(),
            source: String::new(),
            pass,
            gap: String::new(),
            sigma: None,
            missing_stages: Vec::new(),
            evaluated: true,
        };
        let out = [
            o("a", Kind::Band, Some(true)),
            o("b", Kind::Band, Some(false)),
            o("c", Kind::Comparison, None),
            o("d", Kind::Band, Some(false)),
        ];
        assert_eq!(failed(&out), ["b", "d"]);
    }

    /// A profile part-way through: an entry whose stages have no summary is not run (neither
    /// a pass nor a failure, and said so), an invariant over several stages is judged on the
    /// stages that are stored and names the others, and every check says what it reads.
    #[test]
    fn entries_whose_stages_are_not_stored_are_not_run() {
        let bands: BandsFile = serde_yaml::from_str(
            "entries:
  - {id: contacts, kind: band, check: contact_angle_peak, min: 55, max: 65, source: s}
  - {id: mass, kind: band, check: mass_accounted, source: s}
  - {id: fig9, kind: comparison, check: area_ratio_decreasing_with_size, source: s}
",
        )
        .unwrap();
        let none = BTreeMap::new();
        let out = evaluate(&bands, "default", &none);
        assert_eq!(not_run(&out), ["contacts", "mass", "fig9"]);
        assert!(failed(&out).is_empty());
        assert!(out.iter().all(|o| o.pass.is_none() && o.value == "not run"));
        assert_eq!(
            out[1].missing_stages,
            ["rake_size_ranges", "rake_speed_gap", "monodisperse_sweep"]
        );
        assert!(table(&out).contains("| NOT RUN |"));
        assert!(
            CHECKS.iter().all(|c| !c.reads.is_empty()),
            "a check without its stages"
        );
    }

    #[test]
    fn an_order_holds_only_when_every_step_is_significant() {
        let m = |value: f64, se: f64| Measured {
            value,
            se: Some(se),
        };
        // Steps of 3σ and 4.2σ (σ of a step: the two errors in quadrature, √2·0.1).
        let s = 0.1 * 2f64.sqrt();
        let (ok, least, w) = order_verdict(&[
            (m(1.0, 0.1), m(1.0 - 3.0 * s, 0.1)),
            (m(2.0, 0.1), m(2.0 - 4.2 * s, 0.1)),
        ]);
        assert!(ok && w.starts_with("holds: every step significant"), "{w}");
        assert!((least.unwrap() - 3.0).abs() < 1e-9);
        // One step of 1σ: holds on the means only.
        let (ok, _, w) = order_verdict(&[(m(1.0, 0.1), m(1.0 - s, 0.1))]);
        assert!(ok && w.contains("within noise"), "{w}");
        // Reversed by 1σ: not significantly; by 3σ: significantly.
        let (ok, least, w) = order_verdict(&[(m(1.0, 0.1), m(1.0 + s, 0.1))]);
        assert!(!ok && w.contains("within noise"), "{w}");
        assert!((least.unwrap() + 1.0).abs() < 1e-9);
        let (ok, _, w) = order_verdict(&[(m(1.0, 0.1), m(1.0 + 3.0 * s, 0.1))]);
        assert!(
            !ok && w.starts_with("does not hold: reversed by 3.0σ"),
            "{w}"
        );
        // Without an uncertainty it says so.
        let one = Measured {
            value: 1.0,
            se: None,
        };
        let (ok, least, w) = order_verdict(&[(
            one,
            Measured {
                value: 0.5,
                se: None,
            },
        )]);
        assert!(ok && least.is_none() && w.contains("one seed"), "{w}");
        assert_eq!(fmt_measured(m(0.17512, 0.0213), 3), "0.175 ± 0.021");
    }

    #[test]
    fn the_repose_band_fails_only_on_a_significant_reversal_or_no_overall_rise() {
        use serde_json::json;
        let summary = |angles: &[(f64, f64, f64)]| {
            let rows = angles
                .iter()
                .map(|(g, a, se)| {
                    [
                        ("range", json!("45-75")),
                        ("gamma", json!(g)),
                        ("angle_deg", json!(a)),
                        ("angle_seed_se", json!(se)),
                    ]
                    .into_iter()
                    .map(|(k, v)| (k.to_string(), v))
                    .collect()
                })
                .collect();
            let s = Summary {
                stage: "calibrate_gamma".into(),
                kind: "calibrate_gamma".into(),
                profile: "default".into(),
                rows,
                extra: serde_json::Value::Null,
                calibrated_gamma: None,
                particles: vec![],
                seeds: vec![1, 2, 3],
                job_keys: vec![],
                borrowed: Default::default(),
                hash: String::new(),
                engines: Vec::new(),
            };
            [("calibrate_gamma".to_string(), s)].into_iter().collect()
        };
        let bands = BandsFile {
            entries: vec![Entry {
                id: "r".into(),
                kind: Kind::Band,
                check: "repose_rises_with_gamma".into(),
                ..blank_entry()
            }],
        };
        let pass = |a: &[(f64, f64, f64)]| evaluate(&bands, "default", &summary(a))[0].pass;
        // A dip of 0.3σ inside an overall rise: noise, the band holds.
        assert_eq!(
            pass(&[(0.0, 18.4, 0.4), (1e-4, 18.1, 0.9), (1e-3, 21.1, 1.3)]),
            Some(true)
        );
        // A dip of 3σ: a contradiction.
        assert_eq!(
            pass(&[(0.0, 18.4, 0.2), (1e-4, 17.2, 0.2), (1e-3, 21.1, 0.2)]),
            Some(false)
        );
        // No overall rise: fails even within noise.
        assert_eq!(pass(&[(0.0, 18.4, 1.0), (1e-4, 18.3, 1.0)]), Some(false));
    }

    fn repo_known() -> Known {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        crate::pipeline::bands_known(
            &crate::pipeline::config::Pipeline::load(&root.join("pipeline.yaml")).unwrap(),
        )
    }

    /// The list `load` accepts and the checks `evaluate` knows are the same.
    #[test]
    fn every_listed_check_is_one_evaluate_knows() {
        let entries = CHECKS
            .iter()
            .map(|c| Entry {
                id: c.name.into(),
                check: c.name.into(),
                expected: Some(1.0),
                range: Some("45-75".into()),
                gamma: Some(1e-4),
                ..blank_entry()
            })
            .collect();
        let out = evaluate(&BandsFile { entries }, "default", &BTreeMap::new());
        assert_eq!(out.len(), CHECKS.len());
        for o in &out {
            assert!(
                !o.value.starts_with("unknown check"),
                "{}: {}",
                o.id,
                o.value
            );
        }
        let unknown = Entry {
            id: "x".into(),
            check: "no_such_check".into(),
            ..blank_entry()
        };
        let out = evaluate(
            &BandsFile {
                entries: vec![unknown],
            },
            "default",
            &BTreeMap::new(),
        );
        assert!(
            out[0].value.starts_with("unknown check"),
            "{}",
            out[0].value
        );
    }

    fn blank_entry() -> Entry {
        Entry {
            id: String::new(),
            kind: Kind::Comparison,
            check: String::new(),
            source: String::new(),
            profiles: vec![],
            min: None,
            max: None,
            expected: None,
            range: None,
            gamma: None,
            diameters_from: None,
            diameters_to: None,
            region: None,
        }
    }

    #[test]
    fn an_entry_that_cannot_be_checked_as_written_is_refused_with_its_line_and_the_fix() {
        let known = repo_known();
        assert_eq!(known.gammas, vec![0.0, 1e-4, 1e-3, 1e-2]);
        let head = "entries:\n  - {id: mass, kind: band, check: mass_accounted, source: s}\n";
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bands.yaml");
        let refused = |entry: &str| -> String {
            std::fs::write(&path, format!("{head}  - {entry}\n")).unwrap();
            load(&path, &known).unwrap_err().to_string()
        };
        let cases = [
            (
                "{id: x, kind: comparison, check: fig10_midle, source: s}",
                "unknown check `fig10_midle`; the checks: mass_accounted,",
            ),
            (
                "{id: x, kind: comparison, check: fig10_middle, profiles: [defualt], source: s}",
                "profile `defualt` is not in the pipeline file (profiles: ci, default, paper)",
            ),
            (
                "{id: x, kind: comparison, check: fig10_middle, min: 0.1, source: s}",
                "check `fig10_middle` is a yes/no claim: it takes no `min` or `max`",
            ),
            (
                "{id: x, kind: comparison, check: fig10_extremes, region: deposit, source: s}",
                "region `deposit`: write `whole` (the default) or `deposited`",
            ),
            (
                "{id: x, kind: band, check: min_mean_z_over_d, region: deposited, min: 1, source: s}",
                "reads no area ratio",
            ),
            (
                "{id: x, kind: band, check: min_mean_z_over_d, source: s}",
                "a band of check `min_mean_z_over_d` needs `min`, `max` or both",
            ),
            (
                "{id: x, kind: band, check: min_mean_z_over_d, min: 65, max: 55, source: s}",
                "min 65 is above max 55",
            ),
            (
                "{id: x, kind: comparison, check: table1_angle, range: 45-75, gamma: 1.0e-4, source: s}",
                "check `table1_angle` needs `expected`",
            ),
            (
                "{id: x, kind: comparison, check: table1_angle, range: 45-57, gamma: 1.0e-4, expected: 25.4, source: s}",
                "range `45-57` is not a size range of the pipeline file (106-150, 45-75, 75-106)",
            ),
            (
                "{id: x, kind: comparison, check: table1_angle, range: 45-75, gamma: 0.5, expected: 25.4, source: s}",
                "gamma 0.5 is not on calibrate_gamma's grid (0, 0.0001, 0.001, 0.01)",
            ),
            (
                "{id: x, kind: band, check: mean_z_over_d_in, diameters_from: -1.0e-4, min: 1, source: s}",
                "diameters_from -0.0001 is not a diameter",
            ),
            (
                "{id: mass, kind: band, check: lowest_bottom_over_d, min: 0, source: s}",
                "the id `mass` is used twice",
            ),
        ];
        for (entry, says) in cases {
            let e = refused(entry);
            assert!(
                e.starts_with(&format!("{}:3: entries[1] (id ", path.display())),
                "{entry}: {e}"
            );
            assert!(e.contains(says), "{entry}: {e}");
        }
        // Written as the repository's file is, every entry is accepted.
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        assert!(load(&root.join("bands.yaml"), &known).is_ok());
    }

    #[test]
    fn table1_of_the_bands_and_of_the_recordings_is_the_paper_table() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let bands = load(&root.join("bands.yaml"), &repo_known()).unwrap();
        let mut from_bands: Vec<(String, f64, f64)> = bands
            .entries
            .iter()
            .filter(|e| e.check == "table1_angle")
            .map(|e| {
                (
                    e.range.clone().unwrap(),
                    e.gamma.unwrap(),
                    e.expected.unwrap(),
                )
            })
            .collect();
        let text =
            std::fs::read_to_string(root.join("examples/recordings/paper-table1.yaml")).unwrap();
        let rec: serde_yaml::Value = serde_yaml::from_str(&text).unwrap();
        let mut from_recordings: Vec<(String, f64, f64)> = rec["observations"]
            .as_sequence()
            .unwrap()
            .iter()
            .map(|o| {
                let r = &o["conditions"]["range"];
                let um = |i: usize| (r[i].as_f64().unwrap() * 1e6).round();
                (
                    format!("{}-{}", um(0), um(1)),
                    o["conditions"]["surface_energy"].as_f64().unwrap(),
                    o["value"].as_f64().unwrap(),
                )
            })
            .collect();
        let mut paper: Vec<(String, f64, f64)> = PAPER_TABLE1
            .iter()
            .filter_map(|(r, g, a)| Some((r.to_string(), *g, (*a)?)))
            .collect();
        let order = |a: &(String, f64, f64), b: &(String, f64, f64)| {
            a.0.cmp(&b.0).then(a.1.total_cmp(&b.1))
        };
        paper.sort_by(order);
        from_bands.sort_by(order);
        from_recordings.sort_by(order);
        assert_eq!(from_bands, paper);
        assert_eq!(from_recordings, paper);
    }
}
