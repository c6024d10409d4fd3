//! Figures: Table 1 and Figs. 9, 10, 11(a–c), 12 and the gap analysis, as SVG (plotters) with
//! the CSV of their data beside each (polars). Every figure carries a caption line with the
//! profile, the particle counts, the seeds and the engine fingerprint of the runs behind it, and
//! the paper's numbers where it gives them.

use plotters::prelude::*;
use polars::prelude::{Column, CsvWriter, DataFrame, SerWriter};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::pipeline::check::PAPER_TABLE1;
use crate::pipeline::key::ENGINE_FINGERPRINT;
use crate::pipeline::summary::{
    ContactAngles, ConvergencePoint, Critical, DropRow, PileSizeConvergence, PileSizeRow,
    PileSizeSeries, RakeRow, SizeExtrapolation, Summary,
};

/// Why a figure or its CSV was not written. Each message includes the underlying error's text,
/// so no variant gives it as its `source` (the crate's convention, see [`crate::atomic`]).
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// The figures directory could not be created.
    #[error("creating {}: {error}", .dir.display())]
    Dir { dir: PathBuf, error: std::io::Error },
    /// polars refused the columns of a CSV (e.g. of unequal lengths).
    #[error("{message}")]
    Table { path: PathBuf, message: String },
    /// The CSV could not be written.
    #[error(transparent)]
    Write(#[from] crate::atomic::AtomicError),
    /// plotters failed to draw an SVG (its error kept as text: plotters' errors are not `Send`).
    #[error("drawing {}: {message}", .path.display())]
    Draw { path: PathBuf, message: String },
}

type Result<T, E = FigureError> = std::result::Result<T, E>;

/// The [`FigureError::Draw`] of a failed drawing of `path`.
fn drawing(path: &Path) -> impl FnOnce(Box<dyn std::error::Error>) -> FigureError + '_ {
    move |e| FigureError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// A column of a figure's data table.
pub enum Col {
    Num(&'static str, Vec<Option<f64>>),
    Text(&'static str, Vec<String>),
}

/// Writes a CSV through polars.
pub fn write_csv(path: &Path, cols: Vec<Col>) -> Result<()> {
    let columns: Vec<Column> = cols
        .into_iter()
        .map(|c| match c {
            Col::Num(n, v) => Column::new(n.into(), v),
            Col::Text(n, v) => Column::new(n.into(), v),
        })
        .collect();
    let mut df = DataFrame::new_infer_height(columns).map_err(|e| FigureError::Table {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(crate::atomic::write(path, |w| {
        CsvWriter::new(w)
            .finish(&mut df)
            .map_err(std::io::Error::other)
    })?)
}

/// The caption line: profile, counts, seeds and the engine of the jobs behind the figure (its
/// summary's `engines`, read from the jobs' manifests: a figure redrawn by another build names
/// the engine its results were made with; this build's where the summary knows none), then
/// what was borrowed.
fn caption(s: &Summary) -> String {
    let engine = match s.engines.as_slice() {
        [] => ENGINE_FINGERPRINT[..12].to_string(),
        [one] => one.clone(),
        [first, rest @ ..] => format!("{first} and {}", rest.join(", ")),
    };
    let mut c = format!(
        "profile {}, particles {:?}, seeds {:?}, engine {engine}",
        s.profile, s.particles, s.seeds,
    );
    for (stage, from) in &s.borrowed {
        c.push_str(&format!("; {stage} from profile {from}"));
    }
    c
}

/// A CSV column read from a stage summary's typed rows `R`: a number times `scale` (the unit
/// change, e.g. 1e6 for m → µm), or a text.
enum RowCol<R> {
    Num {
        header: &'static str,
        get: fn(&R) -> Option<f64>,
        scale: f64,
    },
    Text {
        header: &'static str,
        get: fn(&R) -> Option<&str>,
    },
}

const fn num<R>(header: &'static str, get: fn(&R) -> Option<f64>) -> RowCol<R> {
    RowCol::Num {
        header,
        get,
        scale: 1.0,
    }
}

const fn scaled<R>(header: &'static str, get: fn(&R) -> Option<f64>, scale: f64) -> RowCol<R> {
    RowCol::Num { header, get, scale }
}

/// The columns of the CSVs that are one row per summary row: Table 1 (without the paper's
/// values, added by [`write_all`]), Fig. 9, Fig. 10 and Fig. 11.
const TABLE1_CSV: &[RowCol<DropRow>] = &[
    RowCol::Text {
        header: "range",
        get: |r| r.at.range.as_deref(),
    },
    num("surface_energy_J_m2", |r| r.at.gamma),
    num("angle_deg", |r| r.stats.angle_deg),
    num("angle_seed_se_deg", |r| r.stats.angle_seed_se),
    num("angle_seed_std_deg", |r| r.stats.angle_seed_std),
    num("seeds", |r| Some(r.stats.seeds as f64)),
    num("piles", |r| Some(r.stats.piles as f64)),
    num("sector_spread_deg", |r| r.stats.sector_spread_deg),
];
const FIG09_CSV: &[RowCol<RakeRow>] = &[
    RowCol::Text {
        header: "range",
        get: |r| r.at.range.as_deref(),
    },
    scaled("mean_diameter_um", |r| r.stats.mean_diameter, 1e6),
    num("seeds", |r| Some(r.stats.seeds as f64)),
    num("area_ratio", |r| r.stats.area_ratio),
    num("area_ratio_seed_se", |r| r.stats.area_ratio_seed_se),
    num("area_ratio_seed_std", |r| r.stats.area_ratio_seed_std),
    num("area_ratio_cell_std", |r| r.stats.area_ratio_cell_std),
    scaled("deposited_length_mm", |r| r.stats.deposited_length, 1e3),
    scaled(
        "deposited_length_seed_se_mm",
        |r| r.stats.deposited_length_seed_se,
        1e3,
    ),
    num("deposited_area_ratio", |r| r.stats.deposited_area_ratio),
    num("deposited_area_ratio_seed_se", |r| {
        r.stats.deposited_area_ratio_seed_se
    }),
    num("deposited_area_ratio_cell_std", |r| {
        r.stats.deposited_area_ratio_cell_std
    }),
    num("deposited_volume_fraction", |r| {
        r.stats.deposited_volume_fraction
    }),
    num("deposited_volume_fraction_seed_se", |r| {
        r.stats.deposited_volume_fraction_seed_se
    }),
];
const FIG10_CSV: &[RowCol<RakeRow>] = &[
    scaled("speed_mm_s", |r| r.at.speed, 1e3),
    scaled("gap_um", |r| r.at.gap, 1e6),
    num("seeds", |r| Some(r.stats.seeds as f64)),
    num("area_ratio", |r| r.stats.area_ratio),
    num("area_ratio_seed_se", |r| r.stats.area_ratio_seed_se),
    num("area_ratio_cell_std", |r| r.stats.area_ratio_cell_std),
    scaled("deposited_length_mm", |r| r.stats.deposited_length, 1e3),
    num("deposited_area_ratio", |r| r.stats.deposited_area_ratio),
    num("deposited_area_ratio_seed_se", |r| {
        r.stats.deposited_area_ratio_seed_se
    }),
    num("deposited_area_ratio_cell_std", |r| {
        r.stats.deposited_area_ratio_cell_std
    }),
];
const FIG11_CSV: &[RowCol<RakeRow>] = &[
    scaled("diameter_um", |r| r.at.diameter, 1e6),
    num("seeds", |r| Some(r.stats.seeds as f64)),
    num("volume_fraction", |r| r.stats.volume_fraction),
    num("volume_fraction_seed_se", |r| {
        r.stats.volume_fraction_seed_se
    }),
    num("volume_fraction_cell_std", |r| {
        r.stats.volume_fraction_cell_std
    }),
    num("mean_z_over_d", |r| r.stats.mean_z_over_d),
    num("mean_z_over_d_seed_se", |r| r.stats.mean_z_over_d_seed_se),
    // The area ratio at equal powder volume (README: why Fig. 9 is a comparison).
    num("area_ratio", |r| r.stats.area_ratio),
    num("area_ratio_seed_se", |r| r.stats.area_ratio_seed_se),
];

/// Fig. 12's CSV: one row per 1° bin of the histogram, (its lower edge, its count).
const FIG12_CSV: &[RowCol<(usize, u64)>] = &[
    num("angle_deg_from", |r| Some(r.0 as f64)),
    num("count", |r| Some(r.1 as f64)),
];
const GAP_CSV: &[RowCol<Critical>] = &[
    scaled("gap_um", |c| Some(c.gap), 1e6),
    scaled("tetrahedron_critical_um", |c| Some(c.tetrahedron), 1e6),
    scaled("triangle_critical_um", |c| Some(c.triangle), 1e6),
];

/// A row of the time-step convergence CSV: one job's observable at one step.
struct ConvRow {
    of: String,
    conditions: String,
    observable: String,
    fraction: f64,
    mean: Option<f64>,
    se: Option<f64>,
    /// The change from the smallest step.
    change: Option<f64>,
    /// The change in units of the seed error at the pipeline's step.
    change_in_se: Option<f64>,
}
const TSC_CSV: &[RowCol<ConvRow>] = &[
    RowCol::Text {
        header: "stage",
        get: |r| Some(r.of.as_str()),
    },
    RowCol::Text {
        header: "conditions",
        get: |r| Some(r.conditions.as_str()),
    },
    RowCol::Text {
        header: "observable",
        get: |r| Some(r.observable.as_str()),
    },
    num("rayleigh_fraction", |r| Some(r.fraction)),
    num("seed_mean", |r| r.mean),
    num("seed_se", |r| r.se),
    num("change_from_smallest_step", |r| r.change),
    num("change_in_seed_se_at_stage_step", |r| r.change_in_se),
];

/// The time-step rule's decision on each observable (`stages::TIMESTEP_RULE`).
const TSC_DECISION_CSV: &[RowCol<ConvergencePoint>] = &[
    RowCol::Text {
        header: "stage",
        get: |p| Some(p.of.as_str()),
    },
    RowCol::Text {
        header: "conditions",
        get: |p| Some(p.conditions.as_str()),
    },
    RowCol::Text {
        header: "observable",
        get: |p| Some(p.observable.as_str()),
    },
    num("stage_step", |p| Some(p.step)),
    num("smallest_step", |p| p.values.last().map(|v| v.0)),
    num("seed_se_at_stage_step", |p| {
        p.values
            .iter()
            .find(|v| (v.0 - p.step).abs() < 1e-12)
            .and_then(|v| v.2)
    }),
    num("change", |p| p.change),
    num("change_sigma", |p| p.change_sigma),
    num("welch_dof", |p| p.change_dof),
    num("p_value", |p| p.change_p_value),
    num("change_ci95_lo", |p| p.change_ci95.map(|c| c.0)),
    num("change_ci95_hi", |p| p.change_ci95.map(|c| c.1)),
    RowCol::Text {
        header: "lowers_step",
        get: |p| p.lowers_step.map(|b| if b { "true" } else { "false" }),
    },
];

/// A row of the pile-size CSV: one (range, method, count) with its series' verdict.
struct PscRow {
    row: PileSizeRow,
    converged: Option<usize>,
    first_all_piled: Option<usize>,
}
const PSC_CSV: &[RowCol<PscRow>] = &[
    RowCol::Text {
        header: "range",
        get: |r| r.row.at.range.as_deref(),
    },
    RowCol::Text {
        header: "method",
        get: |r| r.row.size.method.as_deref(),
    },
    num("count", |r| r.row.size.count.map(|n| n as f64)),
    num("angle_deg", |r| r.row.stats.angle_deg),
    num("angle_seed_se_deg", |r| r.row.stats.angle_seed_se),
    num("angle_seed_std_deg", |r| r.row.stats.angle_seed_std),
    num("seeds", |r| Some(r.row.stats.seeds as f64)),
    num("piles", |r| Some(r.row.stats.piles as f64)),
    num("failures", |r| Some(r.row.stats.failures.len() as f64)),
    num("mean_simulated_time_s", |r| r.row.run.mean_simulated_time),
    num("mean_steps", |r| r.row.run.mean_steps),
    num("series_converged_count", |r| r.converged.map(|n| n as f64)),
    num("series_first_all_piled_count", |r| {
        r.first_all_piled.map(|n| n as f64)
    }),
];

/// The pile-size figure's rows (one per summary row, with its series' verdict), its series
/// (label, (log₁₀ count, angle, seed error) of the counts with a pile) and the caption's verdict
/// line.
fn pile_size_data(
    rows: Vec<PileSizeRow>,
    c: &PileSizeConvergence,
) -> (Vec<PscRow>, Vec<(String, Points)>, String) {
    let n = |x: Option<usize>| x.map_or("none".to_string(), |n| n.to_string());
    let mut table = Vec::new();
    for row in rows {
        let v = c.series.iter().find(|x| {
            Some(x.range.as_str()) == row.at.range.as_deref()
                && Some(x.method.as_str()) == row.size.method.as_deref()
        });
        table.push(PscRow {
            row,
            converged: v.and_then(|x| x.verdict.converged_count),
            first_all_piled: v.and_then(|x| x.verdict.first_all_piled),
        });
    }
    let series = c
        .series
        .iter()
        .map(|x| {
            let piled = match x.verdict.first_all_piled {
                Some(m) if Some(m) == x.points.first().map(|p| p.count) => String::new(),
                Some(m) => format!(", every seed piled from {m}"),
                None => ", no count with every seed piled".to_string(),
            };
            let pts = x
                .points
                .iter()
                .filter_map(|p| {
                    Some((
                        (p.count as f64).log10(),
                        p.angle_deg?,
                        p.angle_seed_se.unwrap_or(0.0),
                    ))
                })
                .collect();
            (format!("{} µm, {}{piled}", x.range, x.method), pts)
        })
        .collect();
    let verdicts = c
        .series
        .iter()
        .map(|x| {
            // Where a series has not converged, its last doubling's change in angle.
            let last = x
                .verdict
                .comparisons
                .last()
                .filter(|_| x.verdict.converged_count.is_none())
                .and_then(|c| Some((c.next, c.change?, c.sigma?)))
                .map(|(b, d, sg)| format!(" ({d:+.1} ± {sg:.1}° up to {b})"))
                .unwrap_or_default();
            format!(
                "{} {} {}{last}",
                x.range,
                x.method,
                n(x.verdict.converged_count)
            )
        })
        .collect::<Vec<_>>()
        // Two series to a caption line.
        .chunks(2)
        .map(|c| c.join("; "))
        .collect::<Vec<_>>()
        .join(";\n");
    (table, series, format!("converged count: {verdicts}"))
}

/// A seed mean with its standard error as an error bar (0: none), and the spread over cells
/// around it as a band clipped to [0, 1] (a fraction cannot leave it; the spread is how uneven
/// one bed is, not the uncertainty of the mean).
fn mean_se_band(
    x: f64,
    mean: Option<f64>,
    se: Option<f64>,
    cell: Option<f64>,
) -> Option<(Point, Point)> {
    let m = mean?;
    let c = cell.unwrap_or(0.0);
    Some((
        (x, m, se.unwrap_or(0.0)),
        (x, (m - c).max(0.0), (m + c).min(1.0)),
    ))
}

/// The columns `cols` of a summary's rows (a missing number is empty, a missing text "").
fn row_cols<R>(rows: &[R], cols: &[RowCol<R>]) -> Vec<Col> {
    cols.iter()
        .map(|c| match *c {
            RowCol::Num { header, get, scale } => Col::Num(
                header,
                rows.iter().map(|r| get(r).map(|v| v * scale)).collect(),
            ),
            RowCol::Text { header, get } => Col::Text(
                header,
                rows.iter().map(|r| get(r).unwrap_or("").into()).collect(),
            ),
        })
        .collect()
}

/// The label of a category axis at x: category i's label at its centre i + 0.5, nothing at the
/// ticks between (bar charts and the discovery figure draw one category per unit).
pub fn category_label(labels: &[String], x: f64) -> String {
    let i = (x - 0.5).round();
    if (x - 0.5 - i).abs() < 1e-6 && i >= 0.0 {
        labels.get(i as usize).cloned().unwrap_or_default()
    } else {
        String::new()
    }
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// A point (x, y, error bar half-height), or a band's (x, low, high).
type Point = (f64, f64, f64);
/// The points of one series or band.
type Points = Vec<Point>;

/// A scatter/line plot of y against x with optional error bars and reference points.
struct XY<'a> {
    path: PathBuf,
    title: &'a str,
    xlabel: &'a str,
    ylabel: &'a str,
    caption: String,
    series: Vec<(&'a str, RGBColor, Points)>,
    /// Shaded bands (x, low, high) behind the series, e.g. the spread over cells.
    bands: Vec<(String, RGBColor, Points)>,
    reference: Vec<(String, f64, f64)>,
    vlines: Vec<(String, f64)>,
    y_range: Option<(f64, f64)>,
    /// Where the legend goes (plotters' default when `None`).
    legend: Option<SeriesLabelPosition>,
}

impl XY<'_> {
    fn draw(&self) -> DrawResult {
        let root = SVGBackend::new(&self.path, (760, 520)).into_drawing_area();
        root.fill(&WHITE)?;
        // The caption: one line under the chart, or more (one per '\n'), each 20 px.
        let lines: Vec<&str> = self.caption.lines().collect();
        let (upper, lower) = root.split_vertically(match lines.len() {
            0 | 1 => 490,
            n => 518 - 20 * n as i32,
        });
        for (k, line) in lines.iter().enumerate() {
            lower.draw_text(
                line,
                &("sans-serif", 13).into_font().color(&BLACK.mix(0.7)),
                (
                    10,
                    if lines.len() > 1 {
                        4 + 20 * k as i32
                    } else {
                        8
                    },
                ),
            )?;
        }
        let pts: Vec<(f64, f64)> = self
            .series
            .iter()
            .flat_map(|s| s.2.iter().map(|p| (p.0, p.1)))
            .chain(self.reference.iter().map(|r| (r.1, r.2)))
            .collect();
        let (mut x0, mut x1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| {
            (a.0.min(p.0), a.1.max(p.0))
        });
        for v in &self.vlines {
            x0 = x0.min(v.1);
            x1 = x1.max(v.1);
        }
        let (y0, y1) = self.y_range.unwrap_or_else(|| {
            let err: Vec<(f64, f64)> = self
                .series
                .iter()
                .flat_map(|s| s.2.iter().map(|p| (p.1 - p.2, p.1 + p.2)))
                .chain(
                    self.bands
                        .iter()
                        .flat_map(|b| b.2.iter().map(|p| (p.1, p.2))),
                )
                .collect();
            let lo = err
                .iter()
                .map(|e| e.0)
                .chain(pts.iter().map(|p| p.1))
                .fold(f64::INFINITY, f64::min);
            let hi = err
                .iter()
                .map(|e| e.1)
                .chain(pts.iter().map(|p| p.1))
                .fold(f64::NEG_INFINITY, f64::max);
            let pad = 0.1 * (hi - lo).max(1e-6);
            (lo - pad, hi + pad)
        });
        let xpad = 0.08 * (x1 - x0).max(1e-9);
        let mut chart = ChartBuilder::on(&upper)
            .caption(self.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(65)
            .build_cartesian_2d((x0 - xpad)..(x1 + xpad), y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(self.xlabel)
            .y_desc(self.ylabel)
            .draw()?;
        for (name, c, band) in &self.bands {
            let c = c.mix(0.18);
            if band.len() > 1 {
                let poly: Vec<(f64, f64)> = band
                    .iter()
                    .map(|p| (p.0, p.2))
                    .chain(band.iter().rev().map(|p| (p.0, p.1)))
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(poly, c.filled())))?
                    .label(name.clone())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 18, y + 5)], c.filled())
                    });
            }
        }
        for (name, c, pts) in &self.series {
            let c = *c;
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|p| (p.0, p.1)),
                    c.stroke_width(2),
                ))?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
            chart.draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 4, c.filled())))?;
            chart.draw_series(
                pts.iter()
                    .filter(|p| p.2 > 0.0)
                    .map(|p| ErrorBar::new_vertical(p.0, p.1 - p.2, p.1, p.1 + p.2, c, 8)),
            )?;
        }
        if !self.reference.is_empty() {
            chart
                .draw_series(
                    self.reference
                        .iter()
                        .map(|r| TriangleMarker::new((r.1, r.2), 7, RED.filled())),
                )?
                .label("paper")
                .legend(|(x, y)| TriangleMarker::new((x + 9, y), 6, RED.filled()));
            for r in &self.reference {
                chart.draw_series(std::iter::once(Text::new(
                    r.0.clone(),
                    (r.1, r.2),
                    ("sans-serif", 12).into_font().color(&RED),
                )))?;
            }
        }
        for (i, (name, x)) in self.vlines.iter().enumerate() {
            let c = Palette99::pick(i + 3).to_rgba();
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(*x, y0), (*x, y1)],
                    c.stroke_width(1),
                )))?
                .label(name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(1))
                });
        }
        let mut labels = chart.configure_series_labels();
        if let Some(pos) = &self.legend {
            labels.position(pos.clone());
        }
        labels
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
        Ok(())
    }
}

fn draw(xy: XY) -> Result<()> {
    xy.draw().map_err(drawing(&xy.path))
}

/// The files written into a figure directory, in the order written.
struct Files<'a> {
    dir: &'a Path,
    written: Vec<PathBuf>,
}

impl Files<'_> {
    /// Writes `name` as the CSV of `cols`.
    fn csv(&mut self, name: &str, cols: Vec<Col>) -> Result<()> {
        let path = self.dir.join(name);
        write_csv(&path, cols)?;
        self.written.push(path);
        Ok(())
    }

    /// Draws `name` with `draw`, given its path.
    fn svg(&mut self, name: &str, draw: impl FnOnce(PathBuf) -> Result<()>) -> Result<()> {
        let path = self.dir.join(name);
        draw(path.clone())?;
        self.written.push(path);
        Ok(())
    }
}

/// Draws every figure whose stage summary exists into `dir`; returns the files written.
pub fn write_all(summaries: &BTreeMap<String, Summary>, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|error| FigureError::Dir {
        dir: dir.to_path_buf(),
        error,
    })?;
    let mut files = Files {
        dir,
        written: Vec::new(),
    };

    if let Some(s) = summaries.get("calibrate_gamma") {
        // Table 1 as CSV and as an SVG table, the paper's values beside ours.
        let rows = &s.drop_rows();
        let gammas: Vec<f64> = rows.iter().filter_map(|r| r.at.gamma).collect();
        let ranges: Vec<String> = rows
            .iter()
            .map(|r| r.at.range.clone().unwrap_or_default())
            .collect();
        let paper: Vec<Option<f64>> = gammas
            .iter()
            .zip(&ranges)
            .map(|(g, r)| paper_angle(*g, r))
            .collect();
        let mut cols = row_cols(rows, TABLE1_CSV);
        cols.push(Col::Num("paper_deg", paper));
        files.csv("table1_angle_of_repose.csv", cols)?;
        files.svg("table1_angle_of_repose.svg", |p| {
            draw_table1(s, &p).map_err(drawing(&p))
        })?;
    }
    if let Some(s) = summaries.get("rake_size_ranges") {
        let rows = &s.rake_rows();
        files.csv("fig09_area_ratio_vs_size.csv", row_cols(rows, FIG09_CSV))?;
        let mut rows_by_d: Vec<&RakeRow> = rows
            .iter()
            .filter(|r| r.stats.mean_diameter.is_some())
            .collect();
        rows_by_d.sort_by(|a, b| {
            let d = |r: &RakeRow| r.stats.mean_diameter.unwrap_or(0.0);
            d(a).total_cmp(&d(b))
        });
        let (whole, whole_band): (Points, Points) = rows_by_d
            .iter()
            .filter_map(|r| {
                mean_se_band(
                    r.stats.mean_diameter? * 1e6,
                    r.stats.area_ratio,
                    r.stats.area_ratio_seed_se,
                    r.stats.area_ratio_cell_std,
                )
            })
            .unzip();
        let (dep, dep_band): (Points, Points) = rows_by_d
            .iter()
            .filter_map(|r| {
                mean_se_band(
                    r.stats.mean_diameter? * 1e6,
                    r.stats.deposited_area_ratio,
                    r.stats.deposited_area_ratio_seed_se,
                    r.stats.deposited_area_ratio_cell_std,
                )
            })
            .unzip();
        files.svg("fig09_area_ratio_vs_size.svg", |path| {
            draw(XY {
                path,
                title: "Fig. 9: area ratio vs mean particle size (v = 40 mm/s, gap 150 µm)",
                xlabel: "mean particle diameter [µm]",
                ylabel: "area ratio [-] (bars: seed std. error; bands: std over cells)",
                caption: caption(s),
                series: vec![
                    ("whole platform (the paper's definition)", BLUE, whole),
                    ("deposited region", GREEN, dep),
                ],
                bands: vec![
                    ("whole: std over 400×500 µm cells".into(), BLUE, whole_band),
                    ("deposited: std over cells".into(), GREEN, dep_band),
                ],
                reference: vec![],
                vlines: vec![],
                y_range: Some((0.0, 1.0)),
                legend: None,
            })
        })?;
    }
    if let Some(s) = summaries.get("rake_speed_gap") {
        let rows = &s.rake_rows();
        files.csv("fig10_speed_gap.csv", row_cols(rows, FIG10_CSV))?;
        files.svg("fig10_speed_gap.svg", |p| {
            draw_fig10(s, &p).map_err(drawing(&p))
        })?;
    }
    if let Some(s) = summaries.get("monodisperse_sweep") {
        let rows = &s.rake_rows();
        files.csv("fig11_monodisperse_sweep.csv", row_cols(rows, FIG11_CSV))?;
        // (value, its seed standard error) of a row.
        type Get = fn(&RakeRow) -> (Option<f64>, Option<f64>);
        let series = |k: Get| -> Vec<(f64, f64, f64)> {
            let mut v: Vec<(f64, f64, f64)> = rows
                .iter()
                .filter_map(|r| {
                    let (m, se) = k(r);
                    Some((r.at.diameter? * 1e6, m?, se.unwrap_or(0.0)))
                })
                .collect();
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
            v
        };
        let crit = vec![
            ("tetrahedron passes below 82.6 µm".to_string(), 82.58),
            ("triangle passes below 80.4 µm".to_string(), 80.38),
        ];
        for (file, title, ylabel, k, yr) in [
            (
                "fig11a_volume_fraction.svg",
                "Fig. 11(a): volume fraction of the bed (layer = gap)",
                "volume fraction [-] (bars: seed std. error)",
                (|r: &RakeRow| (r.stats.volume_fraction, r.stats.volume_fraction_seed_se)) as Get,
                None,
            ),
            (
                "fig11b_volume_fraction_std.svg",
                "Fig. 11(b): std of the volume fraction over cells",
                "std over 400×500 µm cells [-] (seed mean)",
                |r: &RakeRow| (r.stats.volume_fraction_cell_std, None),
                None,
            ),
            (
                "fig11c_mean_height.svg",
                "Fig. 11(c): mean height over diameter (1 = one layer)",
                "mean z / d [-] (bars: seed std. error)",
                |r: &RakeRow| (r.stats.mean_z_over_d, r.stats.mean_z_over_d_seed_se),
                None,
            ),
        ] {
            files.svg(file, |path| {
                draw(XY {
                    path,
                    title,
                    xlabel: "particle diameter [µm] (v = 40 mm/s, gap 150 µm)",
                    ylabel,
                    caption: caption(s),
                    series: vec![("rakedem", BLUE, series(k))],
                    bands: vec![],
                    reference: vec![],
                    vlines: crit.clone(),
                    y_range: yr,
                    legend: None,
                })
            })?;
        }
    }
    if let Some(s) = summaries.get("contact_angles") {
        let angles = s.contact_angles();
        let h: Vec<u64> = angles
            .as_ref()
            .map(|a| a.histogram.clone())
            .unwrap_or_default();
        let bins: Vec<(usize, u64)> = h.iter().copied().enumerate().collect();
        files.csv("fig12_contact_angles.csv", row_cols(&bins, FIG12_CSV))?;
        files.svg("fig12_contact_angles.svg", |p| {
            draw_fig12(s, angles.as_ref(), &h, &p).map_err(drawing(&p))
        })?;
    }
    if let Some(s) = summaries.get("gap_analysis") {
        let ga = s.gap_analysis();
        let crit = ga.as_ref().map(|g| g.critical.clone()).unwrap_or_default();
        files.csv("gap_analysis.csv", row_cols(&crit, GAP_CSV))?;
        let tet: Vec<(f64, f64, f64)> = crit
            .iter()
            .map(|c| (c.gap * 1e6, c.tetrahedron * 1e6, 0.0))
            .collect();
        let tri: Vec<(f64, f64, f64)> = crit
            .iter()
            .map(|c| (c.gap * 1e6, c.triangle * 1e6, 0.0))
            .collect();
        let mut series = vec![
            (
                "tetrahedron H = (1 + √6/3)d (paper's Eq. 4 corrected)",
                BLUE,
                tet,
            ),
            ("triangle H = (1 + √3/2)d (Eq. 5)", GREEN, tri),
        ];
        let threshold = ga.as_ref().and_then(|g| g.threshold);
        let sweep_gap = ga.as_ref().and_then(|g| g.sweep_gap).unwrap_or(150e-6) * 1e6;
        if let Some((lo, hi)) = threshold {
            series.push((
                "sweep threshold (bar: the two diameters around it)",
                BLACK,
                vec![(sweep_gap, 0.5 * (lo + hi) * 1e6, 0.5 * (hi - lo) * 1e6)],
            ));
        }
        files.svg("gap_analysis.svg", |path| {
            draw(XY {
                path,
                title: "Critical diameter for a cluster to pass under the blade",
                xlabel: "gap [µm]",
                ylabel: "critical diameter [µm]",
                caption: caption(s),
                series,
                bands: vec![],
                reference: vec![("82.6".into(), 150.0, 82.6), ("80.4".into(), 150.0, 80.4)],
                vlines: vec![],
                y_range: None,
                legend: None,
            })
        })?;
    }
    if let Some((s, c)) = summaries
        .get("timestep_convergence")
        .and_then(|s| Some((s, s.convergence()?)))
        .filter(|(_, c)| !c.points.is_empty())
    {
        // One row per job, observable and step: the value, its seed error, and its change from
        // the smallest step in units of the seed error at the pipeline's step.
        let mut rows = Vec::new();
        let mut series = Vec::new();
        let mut not_drawn = Vec::new();
        for p in &c.points {
            let finest = p.values.last().and_then(|v| v.1);
            let unit = p
                .values
                .iter()
                .find(|v| (v.0 - p.step).abs() < 1e-12)
                .and_then(|v| v.2)
                .filter(|u| *u > 0.0);
            // An observable whose seed error is below 0.1 % of its value (the mean height of a
            // single layer, fixed at 1 by geometry) is in the CSV only: in units of that error
            // its rounding-level changes would dwarf every other curve.
            let at_pipeline = p
                .values
                .iter()
                .find(|v| (v.0 - p.step).abs() < 1e-12)
                .and_then(|v| v.1);
            let flat = unit
                .zip(at_pipeline)
                .is_some_and(|(u, v)| u < 1e-3 * v.abs());
            if flat {
                not_drawn.push(format!("{}: {}", p.of, p.observable));
            }
            let mut pts = Vec::new();
            for &(f, m, se) in &p.values {
                let z = m.zip(finest).zip(unit).map(|((m, fi), u)| (m - fi) / u);
                rows.push(ConvRow {
                    of: p.of.clone(),
                    conditions: p.conditions.clone(),
                    observable: p.observable.clone(),
                    fraction: f,
                    mean: m,
                    se,
                    change: m.zip(finest).map(|(m, fi)| m - fi),
                    change_in_se: z,
                });
                if let (Some(z), Some(u), false) = (z, unit, flat) {
                    pts.push((f, z, se.unwrap_or(0.0) / u));
                }
            }
            if !pts.is_empty() {
                series.push((format!("{}: {}", p.of, p.observable), pts));
            }
        }
        files.csv("tsc_timestep_convergence.csv", row_cols(&rows, TSC_CSV))?;
        files.csv(
            "tsc_timestep_decision.csv",
            row_cols(&c.points, TSC_DECISION_CSV),
        )?;
        let tested = c.points.iter().filter(|p| p.lowers_step.is_some()).count();
        let lowering: Vec<String> = c
            .points
            .iter()
            .filter(|p| p.lowers_step == Some(true))
            .map(|p| format!("{}: {}", p.of, p.observable))
            .collect();
        let names: Vec<String> = series.iter().map(|s| s.0.clone()).collect();
        // The data in the lower half, the legend (one row per series) above it.
        let (lo, hi) = series
            .iter()
            .flat_map(|s| s.1.iter().map(|p| (p.1 - p.2, p.1 + p.2)))
            .fold((-1.0f64, 1.0f64), |a, e| (a.0.min(e.0), a.1.max(e.1)));
        let span = hi - lo;
        files.svg("tsc_timestep_convergence.svg", |path| {
            draw(XY {
            path,
            title: "Time-step convergence: change from the smallest step",
            xlabel: "time step [Rayleigh times]",
            ylabel: "change / seed std. error at the stage's step",
            caption: format!(
                "{}; pipeline step {} Rayleigh times{}\nin the CSV only (seed error < 0.1 % of the value): {}\nlowers a step (Welch p < {}, change > seed error and > 0.1 % of the value): {}; {} tested, {:.1} expected by chance",
                caption(s),
                c.pipeline_fraction,
                {
                    // Stages with a step of their own.
                    let mut own: Vec<String> = c
                        .points
                        .iter()
                        .filter(|p| (p.step - c.pipeline_fraction).abs() > 1e-12)
                        .map(|p| format!("{} {}", p.of, p.step))
                        .collect();
                    own.dedup();
                    if own.is_empty() {
                        String::new()
                    } else {
                        format!(" ({})", own.join(", "))
                    }
                },
                if not_drawn.is_empty() {
                    "none".to_string()
                } else {
                    not_drawn.join(", ")
                },
                c.alpha,
                if lowering.is_empty() {
                    "none".to_string()
                } else {
                    lowering.join(", ")
                },
                tested,
                c.alpha * tested as f64,
            ),
            series: series
                .into_iter()
                .zip(&names)
                .enumerate()
                .map(|(i, ((_, pts), n))| {
                    let c = Palette99::pick(i).to_rgba();
                    (n.as_str(), RGBColor(c.0, c.1, c.2), pts)
                })
                .collect(),
            bands: vec![(
                "±1 seed std. error".into(),
                BLACK,
                c.points
                    .first()
                    .map(|p| p.values.iter().map(|v| (v.0, -1.0, 1.0)).collect())
                    .unwrap_or_default(),
            )],
            reference: vec![],
            vlines: vec![],
            y_range: Some((lo - 0.05 * span, hi + 1.15 * span)),
            legend: Some(SeriesLabelPosition::UpperRight),
        })
        })?;
    }
    let mut pile_size = None;
    if let Some((s, c)) = summaries
        .values()
        .find(|s| s.kind == "pile_size_convergence")
        .and_then(|s| Some((s, s.pile_size_convergence()?)))
        .filter(|(_, c)| !c.series.is_empty())
    {
        let (table, series, verdicts) = pile_size_data(s.pile_size_rows(), &c);
        files.csv("pile_size_convergence.csv", row_cols(&table, PSC_CSV))?;
        // Each series' large-pile angle under the three finite-size laws, where it has them.
        let fits: Vec<(&PileSizeSeries, &SizeExtrapolation)> = c
            .series
            .iter()
            .flat_map(|x| x.verdict.extrapolations.iter().map(move |e| (x, e)))
            .collect();
        if !fits.is_empty() {
            let num = |name, f: fn(&SizeExtrapolation) -> f64| {
                Col::Num(name, fits.iter().map(|(_, e)| Some(f(e))).collect())
            };
            files.csv(
                "pile_size_extrapolation.csv",
                vec![
                    Col::Text("range", fits.iter().map(|(x, _)| x.range.clone()).collect()),
                    Col::Text(
                        "method",
                        fits.iter().map(|(x, _)| x.method.clone()).collect(),
                    ),
                    num("exponent", |e| e.exponent),
                    num("angle_inf_deg", |e| e.angle_inf_deg),
                    num("angle_inf_se_deg", |e| e.angle_inf_se_deg),
                    num("slope_deg", |e| e.slope_deg),
                    num("chi2", |e| e.chi2),
                    num("dof", |e| e.dof as f64),
                ],
            )?;
        }
        pile_size = Some((s, c, series, verdicts));
    }
    // The plot, where some count formed a pile (the CSV above says where none did).
    if let Some((s, c, series, verdicts)) =
        pile_size.filter(|(_, _, series, _)| series.iter().any(|x| !x.1.is_empty()))
    {
        files.svg("pile_size_convergence.svg", |path| {
            draw(XY {
                path,
                title: &format!(
                    "Angle of repose vs pile size (γ = {:.1e} J/m²)",
                    c.surface_energy
                ),
                xlabel: &{
                    let mut n: Vec<usize> = c
                        .series
                        .iter()
                        .flat_map(|x| x.points.iter().map(|p| p.count))
                        .collect();
                    n.sort_unstable();
                    n.dedup();
                    let ticks: Vec<String> = n
                        .iter()
                        .map(|&n| format!("{:.2}: {n}", (n as f64).log10()))
                        .collect();
                    format!("log₁₀ particle count ({})", ticks.join(", "))
                },
                ylabel: "angle of repose [°] (bars: seed std. error)",
                caption: format!("{}\n{verdicts}", caption(s)),
                series: series
                    .iter()
                    .enumerate()
                    .map(|(i, (name, pts))| {
                        let c = Palette99::pick(i).to_rgba();
                        (name.as_str(), RGBColor(c.0, c.1, c.2), pts.clone())
                    })
                    .collect(),
                bands: vec![],
                reference: vec![],
                vlines: vec![],
                y_range: None,
                legend: Some(SeriesLabelPosition::LowerRight),
            })
        })?;
    }
    Ok(files.written)
}

/// The paper's Table 1 angle [°] at γ `g` (as printed) in size range `range`.
fn paper_angle(g: f64, range: &str) -> Option<f64> {
    let g = format!("{g}");
    PAPER_TABLE1
        .iter()
        .find(|(r, pg, _)| *r == range && format!("{pg}") == g)
        .and_then(|p| p.2)
}

fn draw_table1(s: &Summary, path: &Path) -> DrawResult {
    let root = SVGBackend::new(path, (860, 380)).into_drawing_area();
    root.fill(&WHITE)?;
    let font: TextStyle = ("sans-serif", 16).into_font().into();
    let bold: TextStyle = ("sans-serif", 16).into_font().style(FontStyle::Bold).into();
    let title: TextStyle = ("sans-serif", 19).into_font().into();
    root.draw_text(
        "Table 1: angle of repose [°], rakedem seed mean ± std. error (paper's value in brackets)",
        &title,
        (20, 15),
    )?;
    let ranges = ["45-75", "75-106", "106-150"];
    let rows = s.drop_rows();
    let mut gammas: Vec<f64> = rows.iter().filter_map(|r| r.at.gamma).collect();
    gammas.sort_by(f64::total_cmp);
    gammas.dedup();
    let x = [20, 260, 460, 660];
    root.draw_text("surface energy γ [J/m²]", &bold, (x[0], 60))?;
    for (k, r) in ranges.iter().enumerate() {
        root.draw_text(&format!("{r} µm"), &bold, (x[k + 1], 60))?;
    }
    for (i, g) in gammas.iter().enumerate() {
        let y = 95 + 35 * i as i32;
        root.draw_text(&format!("{g:.1e}"), &font, (x[0], y))?;
        for (k, r) in ranges.iter().enumerate() {
            let ours = rows
                .iter()
                .find(|row| row.at.range.as_deref() == Some(r) && row.at.gamma == Some(*g));
            let a = ours.and_then(|row| row.stats.angle_deg);
            let se = ours.and_then(|row| row.stats.angle_seed_se);
            let p = paper_angle(*g, r);
            let txt = format!(
                "{} ({})",
                a.map(|v| match se {
                    Some(e) => format!("{v:.1} ± {e:.1}"),
                    None => format!("{v:.1}"),
                })
                .unwrap_or_else(|| "no pile".into()),
                p.map(|v| format!("{v:.1}")).unwrap_or_else(|| "–".into())
            );
            root.draw_text(&txt, &font, (x[k + 1], y))?;
        }
    }
    let y = 95 + 35 * gammas.len() as i32 + 10;
    root.draw_text("experiment (paper, 3 repeats)", &bold, (x[0], y))?;
    for (k, t) in ["25.6 ± 0.7", "26.2 ± 0.2", "25.7 ± 0.3"]
        .iter()
        .enumerate()
    {
        root.draw_text(t, &font, (x[k + 1], y))?;
    }
    let c = s.calibration();
    let end = |x: Option<f64>| x.map_or("off the grid".to_string(), |x| format!("{x:.2e}"));
    let cal = match c.as_ref().and_then(|c| c.calibrated_gamma) {
        Some(g) => format!(
            "{g:.3e} J/m² (1σ {} – {})",
            end(c.as_ref().and_then(|c| c.calibrated_gamma_low)),
            end(c.as_ref().and_then(|c| c.calibrated_gamma_high))
        ),
        None => format!(
            "not bracketed by the grid (raking uses the fallback {:.1e})",
            s.calibrated_gamma.unwrap_or(f64::NAN)
        ),
    };
    root.draw_text(
        &format!("calibrated γ: {cal} (paper: 1.0e-4; Meier et al.: 2.5e-5 – 4e-4)"),
        &font,
        (x[0], y + 40),
    )?;
    root.draw_text(
        &caption(s),
        &("sans-serif", 13).into_font().color(&BLACK.mix(0.7)),
        (x[0], y + 75),
    )?;
    root.present()?;
    Ok(())
}

fn draw_fig10(s: &Summary, path: &Path) -> DrawResult {
    let root = SVGBackend::new(path, (760, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let (upper, lower) = root.split_vertically(490);
    lower.draw_text(
        &caption(s),
        &("sans-serif", 13).into_font().color(&BLACK.mix(0.7)),
        (10, 8),
    )?;
    // Per condition: (label, [(mean, seed se, cell std)] for the whole platform and the
    // deposited region).
    type Bar = (f64, f64, f64);
    let bars: Vec<(String, [Option<Bar>; 2])> = s
        .rake_rows()
        .iter()
        .filter_map(|r| {
            let st = &r.stats;
            let bar = |m: Option<f64>, se: Option<f64>, c: Option<f64>| {
                Some((m?, se.unwrap_or(0.0), c.unwrap_or(0.0)))
            };
            Some((
                format!("{:.0} mm/s, {:.0} µm", r.at.speed? * 1e3, r.at.gap? * 1e6),
                [
                    bar(st.area_ratio, st.area_ratio_seed_se, st.area_ratio_cell_std),
                    bar(
                        st.deposited_area_ratio,
                        st.deposited_area_ratio_seed_se,
                        st.deposited_area_ratio_cell_std,
                    ),
                ],
            ))
        })
        .collect();
    let mut chart = ChartBuilder::on(&upper)
        .caption(
            "Fig. 10: area ratio by blade speed and gap (45–75 µm)",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(0f64..bars.len() as f64, 0f64..1.0f64)?;
    let labels: Vec<String> = bars.iter().map(|b| b.0.clone()).collect();
    chart
        .configure_mesh()
        .x_labels(bars.len() * 2 + 1)
        .x_label_formatter(&|x| category_label(&labels, *x))
        .x_desc("condition (speed, gap)")
        .y_desc("area ratio [-] (bars: seed std. error; pale: std over cells)")
        .disable_x_mesh()
        .draw()?;
    for (k, (name, colour)) in [("whole platform", BLUE), ("deposited region", GREEN)]
        .into_iter()
        .enumerate()
    {
        let left = |i: usize| i as f64 + 0.1 + 0.4 * k as f64;
        let mine: Vec<(usize, Bar)> = bars
            .iter()
            .enumerate()
            .filter_map(|(i, b)| Some((i, b.1[k]?)))
            .collect();
        // The spread over cells, clipped to [0, 1], behind the bar.
        chart.draw_series(mine.iter().map(|(i, b)| {
            Rectangle::new(
                [
                    (left(*i) + 0.05, (b.0 - b.2).max(0.0)),
                    (left(*i) + 0.35, (b.0 + b.2).min(1.0)),
                ],
                colour.mix(0.15).filled(),
            )
        }))?;
        chart
            .draw_series(mine.iter().map(|(i, b)| {
                Rectangle::new(
                    [(left(*i), 0.0), (left(*i) + 0.4, b.0)],
                    colour.mix(0.6).filled(),
                )
            }))?
            .label(name)
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 18, y + 5)], colour.mix(0.6).filled())
            });
        chart.draw_series(mine.iter().filter(|(_, b)| b.1 > 0.0).map(|(i, b)| {
            ErrorBar::new_vertical(
                left(*i) + 0.2,
                (b.0 - b.1).max(0.0),
                b.0,
                b.0 + b.1,
                BLACK,
                8,
            )
        }))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

fn draw_fig12(s: &Summary, a: Option<&ContactAngles>, h: &[u64], path: &Path) -> DrawResult {
    let root = SVGBackend::new(path, (760, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let (upper, lower) = root.split_vertically(490);
    lower.draw_text(
        &caption(s),
        &("sans-serif", 13).into_font().color(&BLACK.mix(0.7)),
        (10, 8),
    )?;
    let ymax = h.iter().copied().max().unwrap_or(1) as f64 * 1.15 + 1.0;
    let peak = a.and_then(|a| a.peak_deg);
    let title = format!(
        "Fig. 12: contact angles near the blade, d = {:.0} µm (peak {})",
        a.map_or(0.0, |a| a.diameter) * 1e6,
        peak.map(|p| format!("{p:.1}°"))
            .unwrap_or_else(|| "–".into())
    );
    let mut chart = ChartBuilder::on(&upper)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(0f64..180f64, 0f64..ymax)?;
    chart
        .configure_mesh()
        .x_desc("angle between two contacts of a particle [°]")
        .y_desc("count (1° bins, over the raking time)")
        .draw()?;
    chart.draw_series(h.iter().enumerate().map(|(k, c)| {
        Rectangle::new(
            [(k as f64, 0.0), (k as f64 + 1.0, *c as f64)],
            BLUE.mix(0.7).filled(),
        )
    }))?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(60.0, 0.0), (60.0, ymax)],
            RED.stroke_width(1),
        )))?
        .label("60°: equilateral triangle (paper's peak)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_caption_names_every_stage_borrowed_from_another_profile() {
        let mut s = Summary {
            stage: "rake_size_ranges".into(),
            kind: "rake_size_ranges".into(),
            profile: "paper".into(),
            rows: vec![],
            extra: serde_json::Value::Null,
            calibrated_gamma: None,
            particles: vec![10_000],
            seeds: vec![1],
            job_keys: vec![],
            borrowed: BTreeMap::new(),
            hash: String::new(),
            engines: Vec::new(),
        };
        assert!(!caption(&s).contains("from profile"));
        s.borrowed
            .insert("calibrate_gamma".into(), "default".into());
        let c = caption(&s);
        assert!(
            c.starts_with("profile paper, particles [10000], seeds [1], engine ")
                && c.ends_with("; calibrate_gamma from profile default"),
            "{c}"
        );
        // Without engines known, this build's; with them, the jobs' (the first where several,
        // which is the one the report page reads).
        assert!(c.contains(&ENGINE_FINGERPRINT[..12]), "{c}");
        s.engines = vec!["6101a8b2aa69".into()];
        assert!(
            caption(&s).contains("engine 6101a8b2aa69;"),
            "{}",
            caption(&s)
        );
        s.engines = vec!["6101a8b2aa69".into(), "e9df52bfd3ec".into()];
        let c = caption(&s);
        assert!(c.contains("engine 6101a8b2aa69 and e9df52bfd3ec;"), "{c}");
        assert_eq!(crate::report::caption_engine_of(&c), Some("6101a8b2aa69"));
    }

    #[test]
    fn the_pile_size_figure_names_each_series_verdict_and_lists_every_count() {
        use crate::pipeline::stages::converged_count;
        use crate::pipeline::summary::{DropStats, PileSizeSeries, RunLength, SizePoint, into_row};
        use serde_json::json;
        // 45-75 cylinder: 23 → 21.5 → 21.4 ± 0.4 (σ 0.57: converged at 1250); funnel: no pile at 625.
        let pts = |v: &[(usize, Option<f64>, usize)]| -> Vec<SizePoint> {
            v.iter()
                .map(|&(count, a, piles)| SizePoint {
                    count,
                    angle_deg: a,
                    angle_seed_se: a.map(|_| 0.4),
                    seeds: 3,
                    piles,
                })
                .collect()
        };
        let series = [
            (
                "cylinder",
                pts(&[
                    (625, Some(23.0), 3),
                    (1250, Some(21.5), 3),
                    (2500, Some(21.4), 3),
                ]),
            ),
            (
                "funnel",
                pts(&[(625, None, 0), (1250, Some(8.0), 3), (2500, Some(12.0), 3)]),
            ),
        ];
        let mut rows = Vec::new();
        for (method, points) in &series {
            for p in points {
                let params: BTreeMap<String, serde_json::Value> = [
                    ("range".to_string(), json!("45-75")),
                    ("method".to_string(), json!(method)),
                    ("count".to_string(), json!(p.count)),
                ]
                .into_iter()
                .collect();
                let stats = DropStats {
                    angle_deg: p.angle_deg,
                    angle_seed_se: p.angle_seed_se,
                    seeds: p.seeds,
                    piles: p.piles,
                    failures: vec!["no pile".into(); p.seeds - p.piles],
                    ..Default::default()
                };
                let run = RunLength {
                    mean_simulated_time: Some(0.5),
                    mean_steps: Some(1e5),
                };
                rows.push(into_row(&into_row(&params, &stats), &run));
            }
        }
        let extra = PileSizeConvergence {
            rule: "r".into(),
            surface_energy: 1e-4,
            series: series
                .iter()
                .map(|(m, points)| PileSizeSeries {
                    range: "45-75".into(),
                    method: m.to_string(),
                    points: points.clone(),
                    verdict: converged_count(points),
                })
                .collect(),
        };
        let s = Summary {
            stage: "pile_size_convergence".into(),
            kind: "pile_size_convergence".into(),
            profile: "paper".into(),
            rows,
            extra: serde_json::to_value(&extra).unwrap(),
            calibrated_gamma: None,
            particles: vec![625, 1250, 2500],
            seeds: vec![1, 2, 3],
            job_keys: vec![],
            borrowed: BTreeMap::new(),
            hash: String::new(),
            engines: Vec::new(),
        };
        let dir = tempfile::tempdir().unwrap();
        // Found by its kind, whatever the stage is called.
        let sums: BTreeMap<String, Summary> = [("sizes".to_string(), s.clone())].into();
        let files = write_all(&sums, dir.path()).unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "pile_size_convergence.csv",
                "pile_size_extrapolation.csv",
                "pile_size_convergence.svg"
            ]
        );
        // The cylinder's three counts give one fit per law; the funnel's two angles none.
        let fits = std::fs::read_to_string(&files[1]).unwrap();
        let rows: Vec<&str> = fits.lines().collect();
        assert_eq!(
            rows[0],
            "range,method,exponent,angle_inf_deg,angle_inf_se_deg,slope_deg,chi2,dof"
        );
        assert_eq!(rows.len(), 4, "{fits}");
        assert!(
            rows[1..]
                .iter()
                .all(|r| r.starts_with("45-75,cylinder,") && r.ends_with(",1.0"))
        );
        let csv = std::fs::read_to_string(&files[0]).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 7, "{csv}");
        assert!(lines[0].starts_with("range,method,count,angle_deg,angle_seed_se_deg"));
        assert!(
            lines[0].ends_with("series_converged_count,series_first_all_piled_count"),
            "{}",
            lines[0]
        );
        // The funnel's 625 has no angle and three failures; its series converges nowhere
        // (8 → 12°) and piles from 1250.
        assert_eq!(
            lines[4],
            "45-75,funnel,625.0,,,,3.0,0.0,3.0,0.5,100000.0,,1250.0"
        );
        assert!(lines[1].ends_with(",1250.0,625.0"), "{}", lines[1]);
        let svg = std::fs::read_to_string(&files[2]).unwrap();
        assert!(
            svg.contains(
                "converged count: 45-75 cylinder 1250; 45-75 funnel none (+4.0 ± 0.6° up to 2500)"
            ),
            "caption"
        );
        assert!(svg.contains("45-75 µm, funnel, every seed piled from 1250"));
        assert!(svg.contains("log₁₀ particle count (2.80: 625, 3.10: 1250, 3.40: 2500)"));
        // No pile at any count: the CSV only (nothing to plot).
        let mut none = s;
        let mut x = extra;
        for sr in &mut x.series {
            for p in &mut sr.points {
                p.angle_deg = None;
            }
            sr.verdict = converged_count(&sr.points);
        }
        none.extra = serde_json::to_value(&x).unwrap();
        let d2 = tempfile::tempdir().unwrap();
        let files = write_all(&[("sizes".to_string(), none)].into(), d2.path()).unwrap();
        assert_eq!(files.len(), 1);
        assert!(files[0].ends_with("pile_size_convergence.csv"));
    }

    #[test]
    fn a_cell_spread_band_is_clipped_to_zero_and_one_and_the_bar_is_the_seed_error() {
        // 0.175 ± 0.32 over cells: the band is [0, 0.495], not [-0.145, 0.495].
        let (bar, band) = mean_se_band(60.0, Some(0.175), Some(0.02), Some(0.32)).unwrap();
        assert_eq!(bar, (60.0, 0.175, 0.02));
        assert_eq!(band.1, 0.0);
        assert!((band.2 - 0.495).abs() < 1e-12);
        let (_, band) = mean_se_band(60.0, Some(0.9), None, Some(0.3)).unwrap();
        assert_eq!(band.2, 1.0);
        assert_eq!(mean_se_band(60.0, None, Some(0.1), Some(0.1)), None);
    }

    #[test]
    fn row_columns_scale_numbers_and_leave_missing_values_empty() {
        let mut rows = vec![RakeRow::default(), RakeRow::default()];
        rows[0].at.speed = Some(0.04);
        rows[1].at.range = Some("45-75".into());
        let cols = row_cols(
            &rows,
            &[
                scaled("speed_mm_s", |r: &RakeRow| r.at.speed, 1e3),
                RowCol::Text {
                    header: "range",
                    get: |r| r.at.range.as_deref(),
                },
            ],
        );
        match &cols[0] {
            Col::Num(h, v) => {
                assert_eq!(*h, "speed_mm_s");
                assert_eq!(v, &vec![Some(0.04 * 1e3), None]);
            }
            Col::Text(..) => panic!("a number column"),
        }
        match &cols[1] {
            Col::Text(h, v) => {
                assert_eq!(*h, "range");
                assert_eq!(v, &vec!["".to_string(), "45-75".to_string()]);
            }
            Col::Num(..) => panic!("a text column"),
        }
    }
}
