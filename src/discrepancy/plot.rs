//! The discovery figure (`DIR/fit.svg` of `replicate discover`), drawn with plotters.

use plotters::prelude::*;
use std::path::{Path, PathBuf};

type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// The figure could not be drawn into `path`. `message` is the drawing backend's error as text:
/// plotters' errors are neither `Send` nor `Sync`, so they cannot be kept themselves.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("drawing {}: {message}", .path.display())]
pub struct PlotError {
    pub path: PathBuf,
    pub message: String,
}

/// The discovery figure: for each recorded observation (x), the baseline's and the improved
/// model's residual in units of σ (recordings at 0 with a band of ±1).
/// `rows`: (observation id, baseline z, improved z).
pub fn discovery_svg(
    path: &Path,
    rows: &[(String, f64, f64)],
    title: &str,
) -> Result<(), PlotError> {
    let draw = || -> DrawResult {
        let n = rows.len().max(1);
        let root = SVGBackend::new(path, (120 + 60 * n as u32, 480)).into_drawing_area();
        root.fill(&WHITE)?;
        let lim = rows
            .iter()
            .flat_map(|r| [r.1.abs(), r.2.abs()])
            .fold(3.0, f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(110)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..n as f64, -lim..lim)?;
        let labels: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
        chart
            .configure_mesh()
            .x_labels(2 * n + 1)
            .x_label_formatter(&|x| crate::figures::category_label(&labels, *x))
            .x_label_style(
                ("sans-serif", 11)
                    .into_font()
                    .transform(FontTransform::Rotate90),
            )
            .y_desc("(model − recording) / σ")
            .disable_x_mesh()
            .draw()?;
        chart.draw_series(std::iter::once(Rectangle::new(
            [(0.0, -1.0), (n as f64, 1.0)],
            BLACK.mix(0.08).filled(),
        )))?;
        chart
            .draw_series(
                rows.iter()
                    .enumerate()
                    .map(|(i, r)| Circle::new((i as f64 + 0.4, r.1), 5, RED.filled())),
            )?
            .label("baseline (calibrated model)")
            .legend(|(x, y)| Circle::new((x, y), 5, RED.filled()));
        chart
            .draw_series(
                rows.iter()
                    .enumerate()
                    .map(|(i, r)| TriangleMarker::new((i as f64 + 0.6, r.2), 6, BLUE.filled())),
            )?
            .label("after the fit")
            .legend(|(x, y)| TriangleMarker::new((x, y), 6, BLUE.filled()));
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| PlotError {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}
