//! Scenarios: the paper's experiments in silico, and the files `replicate sim` reads.
//!
//! - [`file`]: the explicit scenario file (materials, particles, walls, run control);
//! - [`rake`]: the raking experiment (Figs. 9–12);
//! - [`drop`]: the angle-of-repose experiment (Table 1), by funnel or lifted cylinder.
//!
//! A scenario file with `kind: rake` or `kind: drop` holds a [`rake::RakeSpec`] or
//! [`drop::DropSpec`] (besides `kind`); without `kind` it is an explicit [`file::SimFile`].

pub mod checkpoint;
pub mod drop;
pub mod file;
pub mod rake;

pub use checkpoint::Checkpointer;
pub use drop::{DropResult, DropSpec, PourMethod};
pub use file::{KeyError, Scenario, SimFile, parse};
pub use rake::{RakeResult, RakeSpec};

use crate::analysis::{self, CellStats, Region, Sphere};

/// Cells of the area-ratio and volume-fraction measurements: 400 µm (x) × 500 µm (y), the
/// paper's §2.2 (its Fig. 11 caption writes 500 µm × 400 µm; the same cells are used for both).
pub const BED_CELL: [f64; 2] = [400e-6, 500e-6];

/// The bed measurements of one snapshot.
#[derive(Debug, Clone)]
pub struct BedMeasure {
    pub area: CellStats,
    pub volume: CellStats,
    pub mean_z_over_d: Option<f64>,
    /// Particles whose centre lies over the region.
    pub particles: usize,
}

/// Measures a bed on a platform at z = 0, periodic across the region's y extent: area ratio,
/// volume fraction in `cell × [0, layer_height]`, and the mean height over diameter of the
/// particles whose centres lie over the region.
pub fn measure_bed(
    spheres: &[Sphere],
    region: &Region,
    layer_height: f64,
) -> Result<BedMeasure, String> {
    let over: Vec<Sphere> = spheres
        .iter()
        .filter(|s| s.c[0] >= region.x0 && s.c[0] <= region.x1)
        .copied()
        .collect();
    let imaged = analysis::bed::with_periodic_images(spheres, Some((region.y0, region.y1)));
    Ok(BedMeasure {
        area: analysis::area_ratio(&imaged, region, BED_CELL, analysis::bed::AREA_RESOLUTION)?,
        volume: analysis::volume_fraction(&imaged, region, BED_CELL, 0.0, layer_height)?,
        mean_z_over_d: analysis::mean_height_over_diameter(&over, 0.0),
        particles: over.len(),
    })
}

/// A scenario file of any kind.
pub enum AnyScenario {
    Explicit(Box<SimFile>),
    Rake(Box<RakeSpec>),
    Drop(Box<DropSpec>),
}

fn typed<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, KeyError> {
    let de = serde_yaml::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let key = e.path().to_string();
        KeyError {
            message: e.into_inner().to_string(),
            key,
        }
    })
}

/// Parses a scenario file, dispatching on its `kind` key.
pub fn parse_any(text: &str) -> Result<AnyScenario, KeyError> {
    let value: serde_yaml::Value = serde_yaml::from_str(text).map_err(|e| KeyError {
        key: "(top level)".into(),
        message: e.to_string(),
    })?;
    let kind = value
        .get("kind")
        .and_then(|k| k.as_str())
        .map(str::to_string);
    let strip = |mut v: serde_yaml::Value| {
        if let Some(m) = v.as_mapping_mut() {
            m.remove("kind");
        }
        serde_yaml::to_string(&v).expect("re-serialising parsed YAML")
    };
    match kind.as_deref() {
        None => Ok(AnyScenario::Explicit(Box::new(parse(text)?))),
        Some("rake") => Ok(AnyScenario::Rake(Box::new(typed(&strip(value))?))),
        Some("drop") => Ok(AnyScenario::Drop(Box::new(typed(&strip(value))?))),
        Some(other) => Err(KeyError {
            key: "kind".into(),
            message: format!(
                "`{other}` is not a scenario kind: use rake, drop, or no `kind` for an explicit file"
            ),
        }),
    }
}
