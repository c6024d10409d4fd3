//! The report page (`replicate report`): one self-contained HTML file beside the figures
//! (`figures/<profile>/index.html`) that a physicist reads next to the paper — the profile and
//! its scale, the engine the results were made with, Table 1 (ours ± seed standard error beside
//! the paper's), the band and comparison table of `replicate check`, and every figure of the
//! directory with its caption and a link to its CSV.
//!
//! Everything on the page is computed from the repository's files (pipeline.yaml, bands.yaml,
//! the stored summaries and job manifests, the SVGs); nothing depends on the clock, so the same
//! inputs give the same bytes. The figures are embedded by relative name, so the directory can
//! be opened in place or copied. A small inline script writes into the DOM how many images
//! loaded (`<body data-images-ok="N/M">`) and how many Table 1 cells hold a measurement
//! (`data-table1-values`); `ci/check-report.sh` reads them from headless Chromium.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::pipeline::check::{self, BandsError, BandsFile, Kind, Outcome, PAPER_TABLE1};
use crate::pipeline::config::{
    ConfigError, PAPER_BOX, Pipeline, Profile, StageDef, UnknownProfile,
};
use crate::pipeline::store::Store;
use crate::pipeline::summary::{DropRow, Summary};

/// Why the report page cannot be made. A variant that wraps another error says its text in
/// its own message and does not also give it as its `source`; a transparent variant is the
/// inner error unchanged.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The figures directory cannot be read (it has not been drawn yet, most likely).
    #[error(
        "reading the figures directory {}: draw the figures first (`replicate figures --figures {}`): {error}",
        .dir.display(),
        .dir.display()
    )]
    FiguresDir { dir: PathBuf, error: std::io::Error },
    /// An entry of the figures directory cannot be read.
    #[error("listing {}: {error}", .dir.display())]
    Listing { dir: PathBuf, error: std::io::Error },
    /// A figure that cannot be read.
    #[error("reading {}: {error}", .path.display())]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A figures directory without any SVG.
    #[error(
        "{}: no figure (*.svg) in it; draw them first with `replicate figures --profile PROFILE --figures {}` (or `replicate all`)",
        .dir.display(),
        .dir.display()
    )]
    NoFigures { dir: PathBuf },
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Bands(#[from] BandsError),
    #[error(transparent)]
    Profile(#[from] UnknownProfile),
    #[error(transparent)]
    Atomic(#[from] crate::atomic::AtomicError),
}

type Result<T, E = ReportError> = std::result::Result<T, E>;

/// The file name of the page inside the figures directory.
pub const PAGE: &str = "index.html";

/// Where `replicate report` reads and writes.
pub struct ReportPaths<'a> {
    pub pipeline: &'a Path,
    pub results: &'a Path,
    pub figures: &'a Path,
    pub bands: &'a Path,
}

/// Writes `<figures>/index.html` for `profile`; returns its path.
pub fn write_report(profile: &str, paths: &ReportPaths) -> Result<PathBuf> {
    let pipe = Pipeline::load(paths.pipeline)?;
    // With the summaries the profile borrows (`borrow`), as `replicate check` judges them; if
    // a lender has none yet, the page says so in its section.
    let sums = crate::pipeline::planning_summaries(&pipe, paths.results, profile)
        .unwrap_or_else(|_| crate::pipeline::summaries(&pipe, paths.results, profile));
    let bands = check::load(paths.bands, &crate::pipeline::bands_known(&pipe))?;
    let store = Store::open_read(paths.results);
    let html = page(&Inputs {
        pipe: &pipe,
        profile,
        summaries: &sums,
        bands: &bands,
        store: &store,
        figures: paths.figures,
    })?;
    let out = paths.figures.join(PAGE);
    crate::atomic::write(&out, |w| std::io::Write::write_all(w, html.as_bytes()))?;
    Ok(out)
}

/// What the page is made of.
pub struct Inputs<'a> {
    pub pipe: &'a Pipeline,
    pub profile: &'a str,
    pub summaries: &'a BTreeMap<String, Summary>,
    pub bands: &'a BandsFile,
    /// The results store (for the job manifests: the engine fingerprint).
    pub store: &'a Store,
    /// The directory of the SVGs and CSVs (and of the page).
    pub figures: &'a Path,
}

/// The page as HTML.
pub fn page(i: &Inputs) -> Result<String> {
    let prof = i.pipe.profile(i.profile)?;
    let figs = figures_in(i.figures)?;
    let engines = engines(i.store, i.summaries);
    let outcomes = check::evaluate(i.bands, i.profile, i.summaries);

    let mut h = String::new();
    h += "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n";
    let _ = writeln!(
        h,
        "<title>rakedem replication report: profile {}</title>",
        esc(i.profile)
    );
    h += STYLE;
    h += "</head>\n<body>\n";
    let _ = writeln!(
        h,
        "<h1>rakedem: replication report, profile <code>{}</code></h1>",
        esc(i.profile)
    );
    h += "<p class=\"paper\">Replicating “Raking Process for Powder Bed Fusion of Ti-6Al-4V Alloy \
          Powder Analyzed by Discrete Element Method”, Materials Transactions, \
          doi:10.2320/matertrans.MT-MLA2022010.</p>\n";
    header(&mut h, i, prof, &engines);
    table1(&mut h, i);
    checks(&mut h, i.bands, &outcomes);
    figures_section(&mut h, &figs, &engines);
    h += SCRIPT;
    h += "</body>\n</html>\n";
    Ok(h)
}

/// One figure of the directory.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// The SVG's file name.
    pub svg: String,
    /// The title drawn on it (its largest text).
    pub title: String,
    /// The caption line (profile, particles, seeds, engine).
    pub caption: Option<String>,
    /// The CSV of its data, if there is one in the directory.
    pub csv: Option<String>,
}

/// Every `*.svg` of `dir`, by name, with its title, caption and CSV; an error naming the
/// directory when it has none.
pub fn figures_in(dir: &Path) -> Result<Vec<Figure>> {
    let rd = std::fs::read_dir(dir).map_err(|error| ReportError::FiguresDir {
        dir: dir.to_path_buf(),
        error,
    })?;
    let mut names: Vec<String> = Vec::new();
    for e in rd {
        let e = e.map_err(|error| ReportError::Listing {
            dir: dir.to_path_buf(),
            error,
        })?;
        if let Some(n) = e.file_name().to_str() {
            names.push(n.to_string());
        }
    }
    names.sort();
    let csvs: Vec<&String> = names.iter().filter(|n| n.ends_with(".csv")).collect();
    let mut out = Vec::new();
    for svg in names.iter().filter(|n| n.ends_with(".svg")) {
        let p = dir.join(svg);
        let text = std::fs::read_to_string(&p).map_err(|error| ReportError::Read {
            path: p.clone(),
            error,
        })?;
        let texts = svg_texts(&text);
        let title = texts
            .iter()
            .filter(|t| !t.1.is_empty())
            .fold(None::<&(f64, String)>, |best, t| match best {
                Some(b) if b.0 >= t.0 => Some(b),
                _ => Some(t),
            })
            .map(|t| t.1.clone())
            .unwrap_or_else(|| svg.clone());
        let caption = texts
            .iter()
            .find(|t| caption_engine(&t.1).is_some())
            .map(|t| t.1.clone());
        out.push(Figure {
            svg: svg.clone(),
            title,
            caption,
            csv: csv_of(svg, &csvs),
        });
    }
    if out.is_empty() {
        return Err(ReportError::NoFigures {
            dir: dir.to_path_buf(),
        });
    }
    Ok(out)
}

/// The CSV of a figure: the one with the same stem, else the one whose first word is the
/// figure's without a panel letter (`fig11a_…` → `fig11_…`).
fn csv_of(svg: &str, csvs: &[&String]) -> Option<String> {
    let stem = svg.trim_end_matches(".svg");
    let same = format!("{stem}.csv");
    if csvs.iter().any(|c| **c == same) {
        return Some(same);
    }
    let word = |s: &str| s.split('_').next().unwrap_or("").to_string();
    let mut w = word(stem);
    let b = w.as_bytes();
    if b.len() >= 2 && b[b.len() - 1].is_ascii_lowercase() && b[b.len() - 2].is_ascii_digit() {
        w.pop();
    }
    csvs.iter()
        .find(|c| word(c.trim_end_matches(".csv")) == w)
        .map(|c| c.to_string())
}

/// The `<text>` elements of an SVG: (font size, text with XML entities decoded and whitespace
/// trimmed), in document order.
pub fn svg_texts(svg: &str) -> Vec<(f64, String)> {
    let mut out = Vec::new();
    let mut rest = svg;
    while let Some(start) = rest.find("<text") {
        let after = &rest[start + 5..];
        // `<text` must be the whole element name (not `<textPath`).
        if !after.starts_with([' ', '>', '\n', '\t', '\r']) {
            rest = after;
            continue;
        }
        let Some(open_end) = after.find('>') else {
            break;
        };
        let attrs = &after[..open_end];
        let body = &after[open_end + 1..];
        let Some(close) = body.find("</text>") else {
            break;
        };
        let size = attr(attrs, "font-size")
            .and_then(|v| v.trim_end_matches("px").parse::<f64>().ok())
            .unwrap_or(0.0);
        out.push((size, unescape_xml(strip_tags(&body[..close]).trim())));
        rest = &body[close + 7..];
    }
    out
}

/// The value of attribute `name` in an element's attribute text.
fn attr<'a>(attrs: &'a str, name: &str) -> Option<&'a str> {
    let pat = format!("{name}=\"");
    let mut from = 0;
    while let Some(k) = attrs[from..].find(&pat) {
        let at = from + k;
        let before = attrs[..at].chars().last();
        if before.is_none_or(char::is_whitespace) {
            let v = &attrs[at + pat.len()..];
            return v.find('"').map(|e| &v[..e]);
        }
        from = at + pat.len();
    }
    None
}

/// Text without nested elements (`<tspan>` and the like).
fn strip_tags(s: &str) -> String {
    let mut out = String::new();
    let mut inside = false;
    for c in s.chars() {
        match c {
            '<' => inside = true,
            '>' if inside => inside = false,
            _ if !inside => out.push(c),
            _ => {}
        }
    }
    out
}

/// XML's five named entities and numeric character references decoded.
fn unescape_xml(s: &str) -> String {
    let mut out = String::new();
    let mut rest = s;
    while let Some(a) = rest.find('&') {
        out += &rest[..a];
        let tail = &rest[a..];
        let decoded = tail.find(';').and_then(|e| {
            let ent = &tail[1..e];
            let c = match ent {
                "amp" => Some('&'),
                "lt" => Some('<'),
                "gt" => Some('>'),
                "quot" => Some('"'),
                "apos" => Some('\''),
                _ => {
                    let n = if let Some(h) = ent.strip_prefix("#x").or(ent.strip_prefix("#X")) {
                        u32::from_str_radix(h, 16).ok()
                    } else {
                        ent.strip_prefix('#').and_then(|d| d.parse().ok())
                    };
                    n.and_then(char::from_u32)
                }
            };
            c.map(|c| (c, e + 1))
        });
        match decoded {
            Some((c, len)) => {
                out.push(c);
                rest = &tail[len..];
            }
            None => {
                out.push('&');
                rest = &tail[1..];
            }
        }
    }
    out + rest
}

/// The engine a figure's caption line names (the 12 hex digits after `engine `; the first
/// where it names several).
pub fn caption_engine_of(s: &str) -> Option<&str> {
    caption_engine(s)
}

/// The 12 hex digits after `engine ` in a caption line.
fn caption_engine(s: &str) -> Option<&str> {
    let mut from = 0;
    while let Some(k) = s[from..].find("engine ") {
        let v = &s[from + k + 7..];
        if v.len() >= 12 && v.as_bytes()[..12].iter().all(|b| b.is_ascii_hexdigit()) {
            let end = v.as_bytes().get(12);
            if end.is_none_or(|b| !b.is_ascii_hexdigit()) {
                return Some(&v[..12]);
            }
        }
        from += k + 7;
    }
    None
}

/// The engine fingerprints of the jobs behind the summaries (`inputs.engine` of each job's
/// manifest): fingerprint → (jobs, stages); jobs without a readable manifest under "".
type Engines = BTreeMap<String, (usize, BTreeSet<String>)>;

fn engines(store: &Store, sums: &BTreeMap<String, Summary>) -> Engines {
    let mut out = Engines::new();
    for (stage, s) in sums {
        for key in &s.job_keys {
            // A borrowed stage's jobs are stored under the profile that ran them.
            let engine = store
                .manifest(&s.profile, stage, key)
                .and_then(|m| m.inputs.get("engine")?.as_str().map(str::to_string))
                .unwrap_or_default();
            let e = out.entry(engine).or_default();
            e.0 += 1;
            e.1.insert(stage.clone());
        }
    }
    out
}

/// HTML-escaped text.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o += "&amp;",
            '<' => o += "&lt;",
            '>' => o += "&gt;",
            '"' => o += "&quot;",
            '\'' => o += "&#39;",
            _ => o.push(c),
        }
    }
    o
}

/// A number in the shortest form that reads back as itself (as the YAML files write it).
fn num(x: f64) -> String {
    format!("{x}")
}

/// A length [m] in mm, to at most 6 decimals without trailing zeros (4.0e-3 → "4").
fn mm(x: f64) -> String {
    let s = format!("{:.6}", x * 1e3);
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn header(h: &mut String, i: &Inputs, prof: &Profile, engines: &Engines) {
    let r = &prof.rake;
    let area = (r.length * r.width) / (PAPER_BOX[0] * PAPER_BOX[1]);
    *h += "<section id=\"profile\">\n<h2>Profile and scale</h2>\n";
    let _ = writeln!(h, "<p>{}</p>", esc(&prof.description));
    *h += "<table class=\"kv\">\n";
    let _ = writeln!(
        h,
        "<tr><th>raking box</th><td>{} × {} × {} mm (length × width × height); {:.4} of the paper's {} × {} mm platform area</td></tr>",
        mm(r.length),
        mm(r.width),
        mm(r.height),
        area,
        mm(PAPER_BOX[0]),
        mm(PAPER_BOX[1]),
    );
    let _ = writeln!(
        h,
        "<tr><th>drops</th><td>count scale {} of the paper's counts; at most {} s simulated</td></tr>",
        num(prof.drop.count_scale),
        num(prof.drop.max_time)
    );
    let _ = writeln!(
        h,
        "<tr><th>seeds</th><td>{} ({} per condition)</td></tr>",
        prof.seeds
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        prof.seeds.len()
    );
    let stages: Vec<String> = i
        .summaries
        .iter()
        .map(|(st, s)| {
            format!(
                "{} ({} jobs, particles {:?}, seeds {:?})",
                esc(st),
                s.job_keys.len(),
                s.particles,
                s.seeds
            )
        })
        .collect();
    let _ = writeln!(
        h,
        "<tr><th>stage summaries</th><td>{}</td></tr>",
        if stages.is_empty() {
            "none in the results directory".to_string()
        } else {
            stages.join("<br>")
        }
    );
    let eng: Vec<String> = engines
        .iter()
        .map(|(e, (n, st))| {
            let which = st.iter().map(|s| esc(s)).collect::<Vec<_>>().join(", ");
            if e.is_empty() {
                format!("no readable manifest: {n} jobs ({which})")
            } else {
                format!(
                    "<code title=\"{}\">{}</code>: {n} jobs ({which})",
                    esc(e),
                    esc(&e[..e.len().min(12)])
                )
            }
        })
        .collect();
    let _ = writeln!(
        h,
        "<tr><th>engine of the results</th><td>{}</td></tr>",
        if eng.is_empty() {
            "no jobs".to_string()
        } else {
            eng.join("<br>")
        }
    );
    *h += "</table>\n</section>\n";
}

/// Ours at one Table 1 cell: the mean angle [°], its seed standard error and the seeds behind
/// it. The error is the summary's `angle_seed_se` where it has one, else `angle_seed_std / √n`
/// with n the seeds that formed a pile (the summary's seeds less the failures); none for n < 2.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    pub angle_deg: Option<f64>,
    pub se_deg: Option<f64>,
    pub seeds: usize,
}

/// Table 1's cell of `row` in summary `s` (whose `rows[k]` is `row`'s JSON).
pub fn table1_cell(s: &Summary, row: &DropRow) -> Cell {
    // Summaries before seed counts were written (`seeds` = 0): the summary's seeds less the
    // failures.
    let n = if row.stats.seeds > 0 {
        row.stats.piles
    } else {
        s.seeds.len().saturating_sub(row.stats.failures.len())
    };
    let se = row.stats.angle_seed_se.or_else(|| {
        (n >= 2)
            .then_some(row.stats.angle_seed_std)
            .flatten()
            .map(|sd| sd / (n as f64).sqrt())
    });
    Cell {
        angle_deg: row.stats.angle_deg,
        se_deg: se,
        seeds: n,
    }
}

fn same_gamma(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1e-30)
}

/// A surface energy [J/m²] as Table 1 prints it: 0, 1.0e-4, …
fn gamma(g: f64) -> String {
    if g == 0.0 {
        "0".into()
    } else {
        format!("{g:.1e}")
    }
}

/// `x` to one decimal, or two when it would read 0.0.
fn deg(x: f64) -> String {
    if x != 0.0 && x.abs() < 0.05 {
        format!("{x:.2}")
    } else {
        format!("{x:.1}")
    }
}

fn table1(h: &mut String, i: &Inputs) {
    *h += "<section id=\"table1-section\">\n<h2>Table 1: angle of repose [°]</h2>\n";
    let stage = i
        .pipe
        .topological_order()
        .into_iter()
        .find(|s| i.pipe.file.stages[s].kind() == "calibrate_gamma");
    let def = stage.as_ref().map(|s| &i.pipe.file.stages[s]);
    let sum = stage.as_ref().and_then(|st| i.summaries.get(st));
    let mut ranges: Vec<String> = Vec::new();
    let mut gammas: Vec<f64> = Vec::new();
    if let Some(StageDef::CalibrateGamma {
        surface_energies,
        ranges: r,
        ..
    }) = def
    {
        ranges.extend(r.iter().cloned());
        gammas.extend(surface_energies.iter().copied());
    }
    for (r, g, _) in PAPER_TABLE1 {
        if !ranges.iter().any(|x| x == r) {
            ranges.push(r.to_string());
        }
        if !gammas.iter().any(|x| same_gamma(*x, *g)) {
            gammas.push(*g);
        }
    }
    gammas.sort_by(f64::total_cmp);
    let rows: Vec<(usize, DropRow)> = sum
        .map(|s| s.drop_rows().into_iter().enumerate().collect())
        .unwrap_or_default();
    match (&stage, sum) {
        (Some(st), Some(s)) => {
            let _ = writeln!(
                h,
                "<p>Ours: the mean over the seeds that formed a pile ± its standard error over seeds (stage <code>{}</code>, seeds {:?}); the paper's simulated value (its LAMMPS runs, <code>PAPER_TABLE1</code>) beside it; – is the paper's dash (no pile).</p>",
                esc(st),
                s.seeds
            );
            if s.profile != i.profile {
                let _ = writeln!(
                    h,
                    "<p class=\"borrowed\">Taken from profile <code>{}</code> (<code>profiles.{}.borrow</code> in pipeline.yaml): this profile does not run the stage, and its jobs use that calibration's γ.</p>",
                    esc(&s.profile),
                    esc(i.profile)
                );
            }
        }
        (Some(st), None)
            if i.pipe
                .profile(i.profile)
                .is_ok_and(|p| p.borrow.contains_key(st)) =>
        {
            let from = &i.pipe.profile(i.profile).unwrap().borrow[st];
            let _ = writeln!(
                h,
                "<p class=\"missing\">Stage <code>{}</code> is taken from profile <code>{}</code>, which has no summary of it in the results directory: run <code>replicate run {} --profile {}</code>.</p>",
                esc(st),
                esc(from),
                esc(st),
                esc(from)
            );
        }
        (Some(st), None) => {
            let _ = writeln!(
                h,
                "<p class=\"missing\">No summary of stage <code>{}</code> in the results directory: run <code>replicate run {} --profile {}</code>.</p>",
                esc(st),
                esc(st),
                esc(i.profile)
            );
        }
        (None, _) => {
            *h += "<p class=\"missing\">The pipeline has no calibrate_gamma stage.</p>\n";
        }
    }
    *h += "<table id=\"table1\">\n<thead>\n<tr><th rowspan=\"2\">surface energy γ [J/m²]</th>";
    for r in &ranges {
        let _ = write!(h, "<th colspan=\"2\">{} µm</th>", esc(r));
    }
    *h += "</tr>\n<tr>";
    for _ in &ranges {
        *h += "<th>ours</th><th>paper</th>";
    }
    *h += "</tr>\n</thead>\n<tbody>\n";
    for g in &gammas {
        let _ = write!(h, "<tr><th>{}</th>", gamma(*g));
        for r in &ranges {
            let ours = rows.iter().find(|(_, row)| {
                row.at.range.as_deref() == Some(r.as_str())
                    && row.at.gamma.is_some_and(|x| same_gamma(x, *g))
            });
            match (ours, sum) {
                (Some((_, row)), Some(s)) => {
                    let c = table1_cell(s, row);
                    match c.angle_deg {
                        Some(a) => {
                            let err = match c.se_deg {
                                Some(se) => format!(" ± {}", deg(se)),
                                None => String::new(),
                            };
                            let _ = write!(
                                h,
                                "<td class=\"ours\" data-value=\"{a}\">{}{err} <span class=\"n\">(n = {})</span></td>",
                                deg(a),
                                c.seeds
                            );
                        }
                        None => h.push_str("<td class=\"ours\">no pile</td>"),
                    }
                }
                _ => h.push_str("<td class=\"ours missing\">not run</td>"),
            }
            let paper = PAPER_TABLE1
                .iter()
                .find(|(pr, pg, _)| pr == r && same_gamma(*pg, *g));
            match paper {
                Some((_, _, Some(p))) => {
                    let _ = write!(h, "<td class=\"paper\">{p:.1}</td>");
                }
                Some((_, _, None)) => h.push_str("<td class=\"paper\">–</td>"),
                None => h.push_str("<td class=\"paper\"></td>"),
            }
        }
        *h += "</tr>\n";
    }
    if let Some(StageDef::CalibrateGamma { experiment_deg, .. }) = def {
        *h += "<tr class=\"experiment\"><th>experiment (paper, 3 repeats)</th>";
        for r in &ranges {
            match experiment_deg.get(r) {
                Some([m, sd]) => {
                    let _ = write!(h, "<td colspan=\"2\">{m:.1} ± {sd:.1}</td>");
                }
                None => h.push_str("<td colspan=\"2\"></td>"),
            }
        }
        *h += "</tr>\n";
    }
    *h += "</tbody>\n</table>\n";
    if let Some(s) = sum {
        let cal = s.calibration();
        let txt = match cal.as_ref().and_then(|c| c.calibrated_gamma) {
            Some(g) => format!("{g:.3e} J/m²"),
            None => match cal.as_ref().and_then(|c| c.used_downstream) {
                Some(u) => format!(
                    "not bracketed by the grid; the raking stages use the fallback {u:.1e} J/m²"
                ),
                None => "not bracketed by the grid".into(),
            },
        };
        let paper = cal
            .as_ref()
            .map(|c| {
                format!(
                    " (paper: {:.1e} J/m²; Meier et al.: {:.1e} – {:.1e} J/m²)",
                    c.paper_gamma, c.meier_range[0], c.meier_range[1]
                )
            })
            .unwrap_or_default();
        let _ = writeln!(
            h,
            "<p>Calibrated surface energy: {}{}</p>",
            esc(&txt),
            esc(&paper)
        );
    }
    *h += "</section>\n";
}

fn checks(h: &mut String, bands: &BandsFile, outcomes: &[Outcome]) {
    *h +=
        "<section id=\"checks\">\n<h2>Bands and comparisons (<code>replicate check</code>)</h2>\n";
    *h += "<p>A band must pass; a comparison is reported with its gap and never fails. The paper's value is shown wherever a comparison states one.</p>\n";
    *h += "<table id=\"check-table\">\n<thead><tr><th>entry</th><th>kind</th><th>ours</th><th>paper</th><th>band</th><th>gap</th><th>σ</th><th>result</th><th>source</th></tr></thead>\n<tbody>\n";
    for o in outcomes {
        let expected = bands
            .entries
            .iter()
            .find(|e| e.id == o.id)
            .and_then(|e| e.expected);
        let (kind, result, class) = match (o.kind, o.pass) {
            (Kind::Band, _) if !o.evaluated => ("band", "not run", "missing"),
            (Kind::Comparison, _) if !o.evaluated => ("comparison", "not run", "missing"),
            (Kind::Band, Some(true)) => ("band", "pass", "pass"),
            (Kind::Band, _) => ("band", "FAIL", "fail"),
            (Kind::Comparison, _) => ("comparison", "reported", "comparison"),
        };
        let _ = writeln!(
            h,
            "<tr class=\"{class}\"><td><code>{}</code></td><td>{kind}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{result}</td><td class=\"source\">{}</td></tr>",
            esc(&o.id),
            esc(&o.value),
            expected.map(num).unwrap_or_default(),
            esc(&o.band),
            esc(&o.gap),
            o.sigma.map(|z| format!("{z:+.1}")).unwrap_or_default(),
            esc(&o.source),
        );
    }
    *h += "</tbody>\n</table>\n";
    let failed = check::failed(outcomes);
    let not_run = check::not_run(outcomes);
    let _ = writeln!(
        h,
        "<p>{} entries: {} bands pass, {} fail{}; {} comparisons{}.</p>",
        outcomes.len(),
        outcomes.iter().filter(|o| o.pass == Some(true)).count(),
        failed.len(),
        if failed.is_empty() {
            String::new()
        } else {
            format!(" ({})", esc(&failed.join(", ")))
        },
        outcomes
            .iter()
            .filter(|o| o.kind == Kind::Comparison)
            .count(),
        if not_run.is_empty() {
            String::new()
        } else {
            format!(
                "; <span class=\"missing\">{} not run, their stages have no summary in this profile yet ({})</span>",
                not_run.len(),
                esc(&not_run.join(", "))
            )
        }
    );
    *h += "</section>\n";
}

fn figures_section(h: &mut String, figs: &[Figure], engines: &Engines) {
    *h += "<section id=\"figures\">\n<h2>Figures</h2>\n";
    for f in figs {
        let _ = writeln!(h, "<figure id=\"{}\">", esc(f.svg.trim_end_matches(".svg")));
        let _ = writeln!(h, "<img src=\"{}\" alt=\"{}\">", esc(&f.svg), esc(&f.title));
        *h += "<figcaption>";
        let _ = write!(h, "<strong>{}</strong>", esc(&f.title));
        if let Some(c) = &f.caption {
            let _ = write!(h, "<br>{}", esc(c));
            if let Some(e) = caption_engine(c)
                && !engines.is_empty()
                && !engines.keys().any(|k| k.starts_with(e))
            {
                let _ = write!(
                    h,
                    "<br><span class=\"warn\">The caption's engine {} is not the engine of any stored job behind this page (see Profile and scale): the figure was drawn by a different build than the results were made with.</span>",
                    esc(e)
                );
            }
        }
        let _ = write!(h, "<br><a href=\"{0}\">{0}</a>", esc(&f.svg));
        match &f.csv {
            Some(c) => {
                let _ = write!(h, " · data: <a href=\"{0}\">{0}</a>", esc(c));
            }
            None => h.push_str(" · no CSV in the directory"),
        }
        *h += "</figcaption>\n</figure>\n";
    }
    *h += "</section>\n";
}

const STYLE: &str = "<style>
body { font-family: sans-serif; max-width: 1300px; margin: 1em auto; padding: 0 1em; color: #111; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.5em; text-align: left; vertical-align: top; }
thead th { background: #eee; }
td.paper { color: #a00; }
.n { color: #666; font-size: 0.85em; }
tr.fail td { background: #fdd; }
tr.pass td:nth-child(7) { color: #070; }
td.source { font-size: 0.85em; color: #444; }
.missing, .warn { color: #a00; }
.paper { font-style: italic; }
figure { margin: 1.5em 0; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; margin-top: 0.3em; }
table.kv th { background: #f4f4f4; width: 12em; }
</style>
";

/// Writes into the DOM what `ci/check-report.sh` reads back from headless Chromium.
const SCRIPT: &str = "<script>
window.addEventListener('load', function () {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) {
    if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; }
  }
  document.body.setAttribute('data-images-ok', ok + '/' + imgs.length);
  document.body.setAttribute('data-table1-values',
    String(document.querySelectorAll('#table1 td[data-value]').length));
});
</script>
";

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::summary::{DropStats, into_row};
    use serde_json::json;

    fn repo() -> &'static Path {
        Path::new(env!("CARGO_MANIFEST_DIR"))
    }

    const KEY: &str = "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff";

    /// A drop summary of two seeds with one Table 1 cell, its job's manifest and a results
    /// store under `root`.
    fn drop_summary(root: &Path) -> Summary {
        let params: BTreeMap<String, serde_json::Value> = [
            ("range".to_string(), json!("45-75")),
            ("gamma".to_string(), json!(1e-4)),
        ]
        .into_iter()
        .collect();
        let stats = DropStats {
            angle_deg: Some(19.34),
            angle_seed_std: Some(0.8),
            ..Default::default()
        };
        let s = Summary {
            stage: "calibrate_gamma".into(),
            kind: "calibrate_gamma".into(),
            profile: "ci".into(),
            rows: vec![into_row(&params, &stats)],
            extra: serde_json::Value::Null,
            calibrated_gamma: None,
            particles: vec![700],
            seeds: vec![1, 2],
            job_keys: vec![KEY.into()],
            borrowed: Default::default(),
            hash: String::new(),
            engines: Vec::new(),
        };
        let dir = root.join("ci/calibrate_gamma").join(&KEY[..16]);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("manifest.json"),
            serde_json::to_vec(&json!({
                "key": KEY, "stage": "calibrate_gamma", "label": "x",
                "inputs": {"engine": "abcdef0123456789abcdef"},
                "outputs": {}, "artifacts": {}, "seconds": 1.0, "threads": 1, "versions": {}
            }))
            .unwrap(),
        )
        .unwrap();
        s
    }

    fn tiny_svg(title: &str, caption: &str) -> String {
        format!(
            "<svg width=\"20\" height=\"10\" xmlns=\"http://www.w3.org/2000/svg\">\n\
             <text x=\"1\" y=\"9\" font-size=\"10.5\">\n{caption}\n</text>\n\
             <text x=\"1\" y=\"1\" font-size=\"16.1\">\n{title}\n</text>\n\
             <text x=\"1\" y=\"5\" font-size=\"9.6\">0.2</text>\n</svg>\n"
        )
    }

    fn render(figures: &Path, results: &Path, sums: &BTreeMap<String, Summary>) -> Result<String> {
        let pipe = Pipeline::load(&repo().join("pipeline.yaml")).unwrap();
        let bands = check::load(
            &repo().join("bands.yaml"),
            &crate::pipeline::bands_known(&pipe),
        )
        .unwrap();
        let store = Store::open_read(results);
        page(&Inputs {
            pipe: &pipe,
            profile: "ci",
            summaries: sums,
            bands: &bands,
            store: &store,
            figures,
        })
    }

    #[test]
    fn the_page_lists_every_figure_with_its_escaped_caption_and_csv() {
        let tmp = tempfile::tempdir().unwrap();
        let figs = tmp.path().join("figures");
        std::fs::create_dir_all(&figs).unwrap();
        std::fs::write(
            figs.join("fig11a_volume_fraction.svg"),
            tiny_svg(
                "Fig. 11(a): φ &lt;b&gt;bold&lt;/b&gt; &amp; more",
                "profile ci, particles [3], seeds [1], engine abcdef012345",
            ),
        )
        .unwrap();
        std::fs::write(
            figs.join("table1_angle_of_repose.svg"),
            tiny_svg(
                "Table 1: angle",
                "profile ci, seeds [1], engine 999999999999",
            ),
        )
        .unwrap();
        std::fs::write(figs.join("fig11_monodisperse_sweep.csv"), "a\n1\n").unwrap();
        std::fs::write(figs.join("table1_angle_of_repose.csv"), "a\n1\n").unwrap();
        let results = tmp.path().join("results");
        let sums: BTreeMap<String, Summary> =
            [("calibrate_gamma".to_string(), drop_summary(&results))]
                .into_iter()
                .collect();
        let html = render(&figs, &results, &sums).unwrap();
        // Both figures, by relative name, in name order, each with its CSV.
        let a = html
            .find("<img src=\"fig11a_volume_fraction.svg\"")
            .unwrap();
        let b = html
            .find("<img src=\"table1_angle_of_repose.svg\"")
            .unwrap();
        assert!(a < b);
        assert_eq!(html.matches("<img ").count(), 2);
        assert!(html.contains("data: <a href=\"fig11_monodisperse_sweep.csv\">"));
        assert!(html.contains("data: <a href=\"table1_angle_of_repose.csv\">"));
        // The caption's markup is text on the page, never markup.
        assert!(html.contains("Fig. 11(a): φ &lt;b&gt;bold&lt;/b&gt; &amp; more"));
        assert!(!html.contains("<b>bold"));
        assert!(html.contains("profile ci, particles [3], seeds [1], engine abcdef012345"));
        // The engine of the job behind the summary, and the figure drawn by another one flagged.
        assert!(
            html.contains("<code title=\"abcdef0123456789abcdef\">abcdef012345</code>: 1 jobs")
        );
        assert_eq!(html.matches("class=\"warn\"").count(), 1);
        assert!(html.contains("The caption's engine 999999999999"));
        // Table 1: ours ± std/√2 beside the paper's 25.4 at 45–75 µm, 1e-4 J/m².
        let cell = format!(
            "19.3 ± {} <span class=\"n\">(n = 2)</span>",
            deg(0.8 / 2f64.sqrt())
        );
        assert!(html.contains(&cell), "{cell}");
        assert!(html.contains("<td class=\"paper\">25.4</td>"));
        assert_eq!(html.matches("data-value=").count(), 1);
        // The profile's scale from pipeline.yaml, and no clock.
        assert!(html.contains("<tr><th>raking box</th><td>4 × 1 × 2 mm"));
        assert!(html.contains("count scale 0.07"));
        // Same inputs, same bytes.
        assert_eq!(html, render(&figs, &results, &sums).unwrap());
    }

    #[test]
    fn a_borrowed_table_1_says_where_it_comes_from_and_a_missing_lender_what_to_run() {
        let tmp = tempfile::tempdir().unwrap();
        let figs = tmp.path().join("figures");
        std::fs::create_dir_all(&figs).unwrap();
        std::fs::write(
            figs.join("fig11a_volume_fraction.svg"),
            tiny_svg("Fig. 11(a)", "profile paper, particles [3], seeds [1]"),
        )
        .unwrap();
        let results = tmp.path().join("results");
        let pipe = Pipeline::load(&repo().join("pipeline.yaml")).unwrap();
        assert_eq!(
            pipe.file.profiles["paper"].borrow["calibrate_gamma"],
            "default"
        );
        let bands = check::load(
            &repo().join("bands.yaml"),
            &crate::pipeline::bands_known(&pipe),
        )
        .unwrap();
        let store = Store::open_read(&results);
        let page_of = |sums: &BTreeMap<String, Summary>| {
            page(&Inputs {
                pipe: &pipe,
                profile: "paper",
                summaries: sums,
                bands: &bands,
                store: &store,
                figures: &figs,
            })
            .unwrap()
        };
        let mut lent = drop_summary(&results);
        lent.profile = "default".into();
        let html = page_of(
            &[("calibrate_gamma".to_string(), lent)]
                .into_iter()
                .collect(),
        );
        assert!(
            html.contains(
                "Taken from profile <code>default</code> (<code>profiles.paper.borrow</code>"
            ),
            "{html}"
        );
        assert_eq!(html.matches("data-value=").count(), 1);
        let html = page_of(&BTreeMap::new());
        assert!(html.contains(
            "is taken from profile <code>default</code>, which has no summary of it in the results directory: run <code>replicate run calibrate_gamma --profile default</code>"
        ));
    }

    #[test]
    fn the_seed_error_of_the_summary_wins_over_std_over_root_n() {
        let tmp = tempfile::tempdir().unwrap();
        let mut s = drop_summary(tmp.path());
        let row = s.drop_rows()[0].clone();
        assert_eq!(
            table1_cell(&s, &row),
            Cell {
                angle_deg: Some(19.34),
                se_deg: Some(0.8 / 2f64.sqrt()),
                seeds: 2
            }
        );
        s.rows[0].insert("angle_seed_se".into(), json!(0.3));
        let row = s.drop_rows()[0].clone();
        assert_eq!(table1_cell(&s, &row).se_deg, Some(0.3));
        // One seed: no error to state.
        s.rows[0].remove("angle_seed_se");
        s.seeds = vec![1];
        let row = s.drop_rows()[0].clone();
        assert_eq!(table1_cell(&s, &row).se_deg, None);
    }

    #[test]
    fn a_figures_directory_without_svg_is_an_error_naming_it() {
        let tmp = tempfile::tempdir().unwrap();
        std::fs::write(tmp.path().join("table1_angle_of_repose.csv"), "a\n").unwrap();
        let e = figures_in(tmp.path()).unwrap_err().to_string();
        assert!(e.contains(&tmp.path().display().to_string()), "{e}");
        assert!(e.contains("no figure (*.svg)"), "{e}");
        let missing = tmp.path().join("nope");
        let e = format!("{:#}", figures_in(&missing).unwrap_err());
        assert!(e.contains(&missing.display().to_string()), "{e}");
    }

    #[test]
    fn the_title_and_caption_of_a_drawn_figure_are_read_back() {
        // A figure as `figures::write_all` draws it: the title and the caption line come back.
        let tmp = tempfile::tempdir().unwrap();
        let s = drop_summary(&tmp.path().join("results"));
        let sums: BTreeMap<String, Summary> =
            [("calibrate_gamma".to_string(), s)].into_iter().collect();
        let dir = tmp.path().join("figures");
        crate::figures::write_all(&sums, &dir).unwrap();
        let figs = figures_in(&dir).unwrap();
        assert_eq!(figs.len(), 1);
        let f = &figs[0];
        assert_eq!(f.svg, "table1_angle_of_repose.svg");
        assert!(
            f.title.starts_with("Table 1: angle of repose"),
            "{}",
            f.title
        );
        let engine = &crate::pipeline::key::ENGINE_FINGERPRINT[..12];
        assert_eq!(
            f.caption.as_deref(),
            Some(format!("profile ci, particles [700], seeds [1, 2], engine {engine}").as_str())
        );
        assert_eq!(f.csv.as_deref(), Some("table1_angle_of_repose.csv"));
    }

    #[test]
    fn the_chromium_check_passes_a_complete_page_and_fails_a_broken_image() {
        // ci/check-report.sh on a page of two tiny figures, then with one of them removed.
        // Needs Debian's chromium (`.ci/run` installs it; `scripts/test` runs the check on the
        // ci pipeline's page in any case).
        if !Path::new("/usr/bin/chromium").exists() {
            eprintln!("skipped: /usr/bin/chromium is not installed");
            return;
        }
        let tmp = tempfile::tempdir().unwrap();
        let figs = tmp.path().join("figures");
        std::fs::create_dir_all(&figs).unwrap();
        for name in ["a.svg", "b.svg"] {
            std::fs::write(figs.join(name), tiny_svg("T", "engine abcdef012345")).unwrap();
        }
        let results = tmp.path().join("results");
        let sums: BTreeMap<String, Summary> =
            [("calibrate_gamma".to_string(), drop_summary(&results))]
                .into_iter()
                .collect();
        let page_path = figs.join(PAGE);
        std::fs::write(&page_path, render(&figs, &results, &sums).unwrap()).unwrap();
        let shot = tmp.path().join("shot.png");
        let run = || {
            std::process::Command::new("bash")
                .arg(repo().join("ci/check-report.sh"))
                .arg(&page_path)
                .arg(&shot)
                .output()
                .unwrap()
        };
        let ok = run();
        let said = |o: &std::process::Output| {
            String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr)
        };
        assert!(ok.status.success(), "{}", said(&ok));
        assert!(
            said(&ok).contains("2/2 images loaded, 1 Table 1 values"),
            "{}",
            said(&ok)
        );
        assert!(std::fs::metadata(&shot).unwrap().len() > 0);
        std::fs::remove_file(figs.join("b.svg")).unwrap();
        let broken = run();
        assert!(!broken.status.success(), "{}", said(&broken));
        assert!(
            said(&broken).contains("only 1 of 2 images loaded"),
            "{}",
            said(&broken)
        );
    }

    #[test]
    fn svg_text_is_decoded() {
        let t = svg_texts(
            "<text font-size=\"9\">a &amp; &#176; &#xB5;m &lt;x&gt; &bogus</text><textPath>q</textPath>",
        );
        assert_eq!(t, vec![(9.0, "a & ° µm <x> &bogus".to_string())]);
        assert_eq!(
            caption_engine("seeds [1], engine 0123456789ab"),
            Some("0123456789ab")
        );
        assert_eq!(caption_engine("engine 0123456789abc"), None);
        assert_eq!(caption_engine("engine speed"), None);
    }
}
