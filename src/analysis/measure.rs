//! A measurement of a snapshot file as `replicate measure` prints it ([`measure`]), and the bed
//! measurement of the raking experiment ([`measure_bed`]), which that command can repeat on a
//! snapshot from elsewhere (e.g. LAMMPS).

use std::path::Path;

use serde_json::Value;

use super::{CellStats, MeasureError, Region, ReposeOptions, SnapshotMeasureError, Sphere};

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
    /// The same over the deposited region ([`super::bed::deposited_columns`]); `None` when no
    /// column is covered to [`super::bed::DEPOSIT_COVERAGE`].
    pub deposited: Option<DepositedBed>,
}

/// The bed over its deposited region: x from the region's start over `columns` cell columns.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DepositedBed {
    /// Cell columns and their length along x [m].
    pub columns: usize,
    pub length: f64,
    /// Area ratio and volume fraction over its cells: mean and standard deviation [-].
    pub area_ratio_mean: f64,
    pub area_ratio_std: f64,
    pub volume_fraction_mean: f64,
    pub volume_fraction_std: f64,
}

/// Measures a bed on a platform at z = 0, periodic across the region's y extent: area ratio,
/// volume fraction in `cell × [0, layer_height]`, and the mean height over diameter of the
/// particles whose centres lie over the region.
pub fn measure_bed(
    spheres: &[Sphere],
    region: &Region,
    layer_height: f64,
) -> Result<BedMeasure, MeasureError> {
    let over: Vec<Sphere> = spheres
        .iter()
        .filter(|s| s.c[0] >= region.x0 && s.c[0] <= region.x1)
        .copied()
        .collect();
    let imaged = super::bed::with_periodic_images(spheres, Some((region.y0, region.y1)));
    let area = super::area_ratio(&imaged, region, BED_CELL, super::bed::AREA_RESOLUTION)?;
    let volume = super::volume_fraction(&imaged, region, BED_CELL, 0.0, layer_height)?;
    let columns = super::bed::deposited_columns(&area, super::bed::DEPOSIT_COVERAGE);
    let deposited = area
        .first_columns(columns)
        .zip(volume.first_columns(columns))
        .map(|(a, v)| DepositedBed {
            columns,
            length: columns as f64 * BED_CELL[0],
            area_ratio_mean: a.mean,
            area_ratio_std: a.std,
            volume_fraction_mean: v.mean,
            volume_fraction_std: v.std,
        });
    Ok(BedMeasure {
        area,
        volume,
        mean_z_over_d: super::mean_height_over_diameter(&over, 0.0),
        particles: over.len(),
        deposited,
    })
}

/// One measurement of `replicate measure`, with its parameters (SI units).
#[derive(Debug, Clone)]
pub enum Measurement {
    /// Area ratio in cells of `cell` over `region`, optionally periodic across its y extent.
    AreaRatio {
        region: Region,
        cell: [f64; 2],
        periodic_y: bool,
        resolution: f64,
    },
    /// Volume fraction in cells over `[platform_z, platform_z + height]`.
    VolumeFraction {
        region: Region,
        height: f64,
        cell: [f64; 2],
        platform_z: f64,
        periodic_y: bool,
    },
    /// Mean height over diameter.
    MeanHeight { platform_z: f64 },
    /// Three-particle contact angles, vertices within an optional x window.
    ContactAngles {
        window: Option<[f64; 2]>,
        tolerance: f64,
    },
    /// The raking experiment's bed ([`measure_bed`]) over `region` with the layer height.
    Bed { region: Region, layer_height: f64 },
    /// The angle of repose of a pile.
    Repose(ReposeOptions),
}

impl Region {
    /// The region `[xmin, xmax] × [ymin, ymax]` from `[xmin, xmax, ymin, ymax]`.
    pub fn from_bounds(b: [f64; 4]) -> Region {
        Region {
            x0: b[0],
            x1: b[1],
            y0: b[2],
            y1: b[3],
        }
    }
}

/// Measures the particles of a snapshot file ([`crate::snapshot::read_particles`]) and returns
/// the JSON object `replicate measure` prints.
pub fn measure(input: &Path, m: &Measurement) -> Result<Value, SnapshotMeasureError> {
    let all: Vec<Sphere> = crate::snapshot::read_particles(input)?
        .iter()
        .map(Sphere::from)
        .collect();
    measure_spheres(&all, m)
}

/// [`measure`] on spheres already read.
pub fn measure_spheres(all: &[Sphere], m: &Measurement) -> Result<Value, SnapshotMeasureError> {
    let periodic = |reg: &Region, on: bool| {
        super::bed::with_periodic_images(all, on.then_some((reg.y0, reg.y1)))
    };
    Ok(match *m {
        Measurement::AreaRatio {
            region,
            cell,
            periodic_y,
            resolution,
        } => {
            let s = periodic(&region, periodic_y);
            let a = super::area_ratio(&s, &region, cell, resolution)?;
            serde_json::json!({"mean": a.mean, "std": a.std, "cells": a.cells, "nx": a.nx, "ny": a.ny, "cell": cell, "resolution": resolution})
        }
        Measurement::VolumeFraction {
            region,
            height,
            cell,
            platform_z,
            periodic_y,
        } => {
            let s = periodic(&region, periodic_y);
            let v = super::volume_fraction(&s, &region, cell, platform_z, height)?;
            serde_json::json!({"mean": v.mean, "std": v.std, "cells": v.cells, "nx": v.nx, "ny": v.ny, "cell": cell, "height": height})
        }
        Measurement::MeanHeight { platform_z } => {
            serde_json::json!({"mean_z_over_d": super::mean_height_over_diameter(all, platform_z)})
        }
        Measurement::ContactAngles { window, tolerance } => {
            let a = super::contact_angles(all, window.map(|w| (w[0], w[1])), tolerance);
            serde_json::json!({"histogram": a.histogram, "peak_deg": a.peak_deg(), "angles": a.angles, "vertices": a.vertices})
        }
        Measurement::Bed {
            region,
            layer_height,
        } => {
            let b = measure_bed(all, &region, layer_height)?;
            serde_json::json!({
                "area_ratio_mean": b.area.mean, "area_ratio_std": b.area.std,
                "volume_fraction_mean": b.volume.mean, "volume_fraction_std": b.volume.std,
                "mean_z_over_d": b.mean_z_over_d, "in_bed": b.particles,
                "particles": all.len(), "cells": [b.area.nx, b.area.ny],
                "deposited": b.deposited
            })
        }
        Measurement::Repose(ref o) => {
            let r = super::angle_of_repose(all, o)?;
            serde_json::to_value(&r)?
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize, d: f64) -> Vec<Sphere> {
        // n × n spheres of diameter d touching in a square grid on the platform.
        let mut v = Vec::new();
        for i in 0..n {
            for j in 0..n {
                v.push(Sphere {
                    c: [(i as f64 + 0.5) * d, (j as f64 + 0.5) * d, 0.5 * d],
                    r: 0.5 * d,
                });
            }
        }
        v
    }

    #[test]
    fn a_single_layer_has_mean_height_one_and_the_bed_counts_it() {
        let s = grid(4, 1e-4);
        let h = measure_spheres(&s, &Measurement::MeanHeight { platform_z: 0.0 }).unwrap();
        assert!((h["mean_z_over_d"].as_f64().unwrap() - 1.0).abs() < 1e-12);
        let b = measure_spheres(
            &s,
            &Measurement::Bed {
                region: Region::from_bounds([0.0, 4e-4, 0.0, 5e-4]),
                layer_height: 1.5e-4,
            },
        )
        .unwrap();
        assert_eq!(b["in_bed"], 16);
        assert_eq!(b["particles"], 16);
        assert_eq!(b["cells"], serde_json::json!([1, 1]));
    }

    #[test]
    fn periodic_images_fill_the_region_across_y() {
        // One sphere straddling y = 0 of a periodic region: its image covers the far edge, so
        // the covered area is the whole disk either way; without imaging only half lies inside.
        let s = vec![Sphere {
            c: [2e-4, 0.0, 1e-4],
            r: 1e-4,
        }];
        let region = Region::from_bounds([0.0, 4e-4, 0.0, 5e-4]);
        let area = |periodic_y| {
            measure_spheres(
                &s,
                &Measurement::AreaRatio {
                    region,
                    cell: [4e-4, 5e-4],
                    periodic_y,
                    resolution: 1e-6,
                },
            )
            .unwrap()["mean"]
                .as_f64()
                .unwrap()
        };
        let disk = std::f64::consts::PI * 1e-8 / (4e-4 * 5e-4);
        assert!((area(true) - disk).abs() < 0.01 * disk, "{}", area(true));
        assert!(
            (area(false) - 0.5 * disk).abs() < 0.01 * disk,
            "{}",
            area(false)
        );
    }
}
