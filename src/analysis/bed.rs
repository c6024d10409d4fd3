//! Measurements of a powder bed seen from above and from the side: the area ratio and the
//! volume fraction in cells, and the mean particle height over diameter.

use super::geometry::sphere_box_volume;
use super::{MeasureError, Sphere};

/// An axis-aligned rectangle of the platform [m]: x from `x0` to `x1`, y from `y0` to `y1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region {
    pub x0: f64,
    pub x1: f64,
    pub y0: f64,
    pub y1: f64,
}

/// Per-cell values over a region, in row-major order (x fastest).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CellStats {
    /// Mean over cells.
    pub mean: f64,
    /// Standard deviation over cells (population, divisor = number of cells).
    pub std: f64,
    /// Number of cells along x and y.
    pub nx: usize,
    pub ny: usize,
    /// The value in each cell.
    pub cells: Vec<f64>,
}

impl CellStats {
    fn from_cells(nx: usize, ny: usize, cells: Vec<f64>) -> Self {
        let n = cells.len() as f64;
        let mean = cells.iter().sum::<f64>() / n;
        let var = cells.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / n;
        CellStats {
            mean,
            std: var.sqrt(),
            nx,
            ny,
            cells,
        }
    }
}

impl CellStats {
    /// The mean over the cells of each column (cells of the same x), in x order.
    pub fn column_means(&self) -> Vec<f64> {
        (0..self.nx)
            .map(|i| {
                (0..self.ny)
                    .map(|j| self.cells[j * self.nx + i])
                    .sum::<f64>()
                    / self.ny as f64
            })
            .collect()
    }

    /// The statistics of the first `columns` columns alone (x from the region's start); `None`
    /// when `columns` is 0 or more than there are.
    pub fn first_columns(&self, columns: usize) -> Option<CellStats> {
        if columns == 0 || columns > self.nx {
            return None;
        }
        let cells = (0..self.ny)
            .flat_map(|j| (0..columns).map(move |i| (j, i)))
            .map(|(j, i)| self.cells[j * self.nx + i])
            .collect();
        Some(CellStats::from_cells(columns, self.ny, cells))
    }
}

/// Coverage above which a cell column counts as deposited: 10 % of its area. One particle of
/// the paper's largest size (150 µm) covers 4.4 % of a 400 µm × 1 mm column and one of 45 µm
/// 0.4 %, so a column above it holds a layer's beginnings, not a few particles rolled ahead.
pub const DEPOSIT_COVERAGE: f64 = 0.1;

/// **The deposited region**: the columns from the platform's start (the region's x0, where the
/// blade starts) to the last column whose area ratio (mean over its cells across y) is at least
/// `threshold`. Columns below it inside that length are gaps of the layer and belong to it; the
/// bare platform beyond the powder's reach does not. Returns the number of columns (0 when no
/// column reaches the threshold).
pub fn deposited_columns(area: &CellStats, threshold: f64) -> usize {
    area.column_means()
        .iter()
        .rposition(|&c| c >= threshold)
        .map_or(0, |k| k + 1)
}

/// Splits a region into whole cells; a region that is not a whole number of cells is an error.
fn cell_counts(region: &Region, cell: [f64; 2]) -> Result<(usize, usize), MeasureError> {
    let w = [region.x1 - region.x0, region.y1 - region.y0];
    let mut n = [0usize; 2];
    for k in 0..2 {
        if !(w[k] > 0.0 && cell[k] > 0.0) {
            return Err(MeasureError::NotPositive { axis: k });
        }
        let q = w[k] / cell[k];
        let r = q.round();
        if r < 1.0 || (q - r).abs() > 1e-6 * r {
            return Err(MeasureError::NotWholeCells {
                axis: ["x", "y"][k],
                extent: w[k],
                cell: cell[k],
            });
        }
        n[k] = r as usize;
    }
    Ok((n[0], n[1]))
}

/// Adds the periodic images of spheres that cross a periodic y boundary [y_lo, y_hi).
pub fn with_periodic_images(spheres: &[Sphere], periodic_y: Option<(f64, f64)>) -> Vec<Sphere> {
    let mut out = spheres.to_vec();
    if let Some((lo, hi)) = periodic_y {
        let w = hi - lo;
        for s in spheres {
            if s.c[1] - s.r < lo {
                out.push(Sphere {
                    c: [s.c[0], s.c[1] + w, s.c[2]],
                    r: s.r,
                });
            }
            if s.c[1] + s.r > hi {
                out.push(Sphere {
                    c: [s.c[0], s.c[1] - w, s.c[2]],
                    r: s.r,
                });
            }
        }
    }
    out
}

/// Default scan-line spacing of [`area_ratio`] [m].
pub const AREA_RESOLUTION: f64 = 0.25e-6;

/// **Area ratio**: the fraction of each cell of `region` (cells of `cell` = [Δx, Δy] m; the
/// paper: 400 µm × 500 µm) covered by the union of the particles' top-view projections (disks of
/// the particle radius), and its mean and standard deviation over the cells.
///
/// Computed on horizontal scan lines `resolution` apart (midpoints of strips): on each line the
/// covered intervals (chords of the disks) are merged exactly, so overlapping particles are not
/// counted twice and the x direction is exact; the y integration is the midpoint rule, whose
/// error for a disk of radius R is about 0.2·(Δy/R)^{3/2} of its area (2e-4 for R = 22.5 µm at
/// the default 0.25 µm).
pub fn area_ratio(
    spheres: &[Sphere],
    region: &Region,
    cell: [f64; 2],
    resolution: f64,
) -> Result<CellStats, MeasureError> {
    let (nx, ny) = cell_counts(region, cell)?;
    if !(resolution > 0.0) {
        return Err(MeasureError::Resolution);
    }
    let lines_per_cell = (cell[1] / resolution).ceil() as usize;
    let dy = cell[1] / lines_per_cell as f64;
    let n_lines = lines_per_cell * ny;
    // Bucket the disks by the scan lines they cross.
    let mut by_line: Vec<Vec<usize>> = vec![Vec::new(); n_lines];
    for (k, s) in spheres.iter().enumerate() {
        let (cx, cy) = (s.c[0], s.c[1]);
        if cx + s.r < region.x0 || cx - s.r > region.x1 {
            continue;
        }
        let first = ((cy - s.r - region.y0) / dy - 0.5).ceil().max(0.0) as usize;
        let last = ((cy + s.r - region.y0) / dy - 0.5).floor();
        if last < 0.0 {
            continue;
        }
        let last = (last as usize).min(n_lines.saturating_sub(1));
        for line in by_line.iter_mut().take(last + 1).skip(first) {
            line.push(k);
        }
    }
    let mut covered = vec![0.0f64; nx * ny];
    let mut chords: Vec<(f64, f64)> = Vec::new();
    for (l, members) in by_line.iter().enumerate() {
        let y = region.y0 + (l as f64 + 0.5) * dy;
        chords.clear();
        for &k in members {
            let s = &spheres[k];
            let h2 = s.r * s.r - (y - s.c[1]).powi(2);
            if h2 > 0.0 {
                let h = h2.sqrt();
                chords.push((s.c[0] - h, s.c[0] + h));
            }
        }
        chords.sort_by(|a, b| a.0.total_cmp(&b.0));
        let row = l / lines_per_cell;
        let mut add = |a: f64, b: f64| {
            let (a, b) = (a.max(region.x0), b.min(region.x1));
            if b <= a {
                return;
            }
            let c0 = (((a - region.x0) / cell[0]).floor() as usize).min(nx - 1);
            let c1 = (((b - region.x0) / cell[0]).floor() as usize).min(nx - 1);
            for c in c0..=c1 {
                let lo = region.x0 + c as f64 * cell[0];
                let hi = lo + cell[0];
                let len = b.min(hi) - a.max(lo);
                if len > 0.0 {
                    covered[row * nx + c] += len * dy;
                }
            }
        };
        let mut cur: Option<(f64, f64)> = None;
        for &(a, b) in &chords {
            cur = match cur {
                Some((s, e)) if a <= e => Some((s, e.max(b))),
                Some((s, e)) => {
                    add(s, e);
                    Some((a, b))
                }
                None => Some((a, b)),
            };
        }
        if let Some((s, e)) = cur {
            add(s, e);
        }
    }
    let cell_area = cell[0] * cell[1];
    Ok(CellStats::from_cells(
        nx,
        ny,
        covered.into_iter().map(|c| c / cell_area).collect(),
    ))
}

/// **Volume fraction**: the particle volume inside each box `cell × [z0, z0 + height]` (cells of
/// `cell` = [Δx, Δy] m; the paper's Fig. 11: 500 µm × 400 µm) over the box volume, with the
/// exact sphere–box intersection (`geometry::sphere_box_volume`), and its mean and standard
/// deviation over the cells. Overlaps between touching particles (below 1 % of a radius) are
/// counted twice; they are negligible at that size.
pub fn volume_fraction(
    spheres: &[Sphere],
    region: &Region,
    cell: [f64; 2],
    z0: f64,
    height: f64,
) -> Result<CellStats, MeasureError> {
    let (nx, ny) = cell_counts(region, cell)?;
    if !(height > 0.0) {
        return Err(MeasureError::Height);
    }
    let mut vol = vec![0.0f64; nx * ny];
    for s in spheres {
        let (x, y) = (s.c[0] - region.x0, s.c[1] - region.y0);
        let cx0 = ((x - s.r) / cell[0]).floor().max(0.0) as usize;
        let cx1 = ((x + s.r) / cell[0]).floor();
        let cy0 = ((y - s.r) / cell[1]).floor().max(0.0) as usize;
        let cy1 = ((y + s.r) / cell[1]).floor();
        if cx1 < 0.0 || cy1 < 0.0 {
            continue;
        }
        for cy in cy0..=(cy1 as usize).min(ny - 1) {
            for cx in cx0..=(cx1 as usize).min(nx - 1) {
                let lo = [
                    region.x0 + cx as f64 * cell[0],
                    region.y0 + cy as f64 * cell[1],
                    z0,
                ];
                let hi = [lo[0] + cell[0], lo[1] + cell[1], z0 + height];
                vol[cy * nx + cx] += sphere_box_volume(s.c, s.r, lo, hi);
            }
        }
    }
    let v_cell = cell[0] * cell[1] * height;
    Ok(CellStats::from_cells(
        nx,
        ny,
        vol.into_iter().map(|v| v / v_cell).collect(),
    ))
}

/// **Mean height over diameter**: the mean over particles of `(z_i − z_platform + R_i)/(2R_i)`,
/// the height of each particle's top above the platform in units of its diameter. A single layer
/// resting on the platform gives exactly 1 (the paper's Fig. 11c: "1 = no particle on another");
/// particles on others raise it. `None` when there are no particles.
pub fn mean_height_over_diameter(spheres: &[Sphere], z_platform: f64) -> Option<f64> {
    if spheres.is_empty() {
        return None;
    }
    let sum: f64 = spheres
        .iter()
        .map(|s| (s.c[2] - z_platform + s.r) / (2.0 * s.r))
        .sum();
    Some(sum / spheres.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn hex_monolayer(d: f64, nx: usize, ny: usize) -> (Vec<Sphere>, Region) {
        // Rows along x with spacing d, rows √3/2·d apart, odd rows shifted by d/2; the region is
        // a whole number of the rectangular period (d × √3·d, two disks).
        let h = 3f64.sqrt() / 2.0 * d;
        let mut s = Vec::new();
        for j in -1..=(2 * ny as i64) {
            for i in -1..=(nx as i64) {
                let x = i as f64 * d + if j.rem_euclid(2) == 1 { 0.5 * d } else { 0.0 };
                s.push(Sphere {
                    c: [x, j as f64 * h, 0.5 * d],
                    r: 0.5 * d,
                });
            }
        }
        (
            s,
            Region {
                x0: 0.0,
                x1: nx as f64 * d,
                y0: 0.0,
                y1: 2.0 * ny as f64 * h,
            },
        )
    }

    #[test]
    fn hexagonal_monolayer_covers_pi_over_two_root_three() {
        let d = 60e-6;
        let (s, reg) = hex_monolayer(d, 20, 10);
        let cell = [reg.x1 - reg.x0, reg.y1 - reg.y0];
        let a = area_ratio(&s, &reg, cell, AREA_RESOLUTION).unwrap();
        let expect = PI / (2.0 * 3f64.sqrt());
        // Midpoint-rule error bound 0.2·(Δy/R)^{3/2} = 6e-5 relative: assert 2e-4.
        assert!(
            (a.mean - expect).abs() < 2e-4 * expect,
            "{} vs {expect}",
            a.mean
        );
    }

    #[test]
    fn square_monolayer_covers_pi_over_four_in_every_cell() {
        let d = 50e-6;
        let mut s = Vec::new();
        for i in 0..40 {
            for j in 0..20 {
                s.push(Sphere {
                    c: [(i as f64 + 0.5) * d, (j as f64 + 0.5) * d, 0.5 * d],
                    r: 0.5 * d,
                });
            }
        }
        let reg = Region {
            x0: 0.0,
            x1: 40.0 * d,
            y0: 0.0,
            y1: 20.0 * d,
        };
        let a = area_ratio(&s, &reg, [4.0 * d, 5.0 * d], AREA_RESOLUTION).unwrap();
        assert_eq!((a.nx, a.ny), (10, 4));
        for c in &a.cells {
            assert!((c - PI / 4.0).abs() < 2e-4, "{c}");
        }
        assert!(a.std < 1e-4);
    }

    #[test]
    fn a_disk_cut_by_cell_borders_gives_its_exact_clipped_areas() {
        // One disk over the corner of four cells; each cell must hold the exact clipped area.
        let r = 30e-6;
        let s = [Sphere {
            c: [410e-6, 480e-6, r],
            r,
        }];
        let reg = Region {
            x0: 0.0,
            x1: 800e-6,
            y0: 0.0,
            y1: 1000e-6,
        };
        let cell = [400e-6, 500e-6];
        let a = area_ratio(&s, &reg, cell, AREA_RESOLUTION).unwrap();
        for cy in 0..2 {
            for cx in 0..2 {
                let (x0, y0) = (cx as f64 * cell[0], cy as f64 * cell[1]);
                let exact = crate::analysis::geometry::disk_rect_area(
                    410e-6,
                    480e-6,
                    r,
                    x0,
                    x0 + cell[0],
                    y0,
                    y0 + cell[1],
                );
                let got = a.cells[cy * 2 + cx] * cell[0] * cell[1];
                // Midpoint error of a disk: 0.2·(Δy/R)^{3/2}·πR² ≈ 1.1e-3·πR²·0.2 → 1e-3 of πR².
                assert!(
                    (got - exact).abs() < 1e-3 * PI * r * r,
                    "cell ({cx},{cy}): {got} vs {exact}"
                );
            }
        }
    }

    #[test]
    fn overlapping_disks_are_not_counted_twice() {
        let r = 20e-6;
        let s = [
            Sphere {
                c: [100e-6, 100e-6, r],
                r,
            },
            Sphere {
                c: [100e-6, 100e-6, 3.0 * r],
                r,
            },
        ];
        let reg = Region {
            x0: 0.0,
            x1: 200e-6,
            y0: 0.0,
            y1: 200e-6,
        };
        let a = area_ratio(&s, &reg, [200e-6, 200e-6], AREA_RESOLUTION).unwrap();
        let expect = PI * r * r / (200e-6 * 200e-6);
        assert!((a.mean - expect).abs() < 1e-3 * expect);
    }

    #[test]
    fn fcc_block_fills_0_7405() {
        // FCC with lattice constant a: spheres of radius a/(2√2) at the 4 basis sites; a box
        // that is a whole number of unit cells holds exactly π/(3√2) of its volume.
        let a = 100e-6;
        let r = a / (2.0 * 2f64.sqrt());
        let basis = [
            [0.0, 0.0, 0.0],
            [0.5, 0.5, 0.0],
            [0.5, 0.0, 0.5],
            [0.0, 0.5, 0.5],
        ];
        let mut s = Vec::new();
        for i in -1..7 {
            for j in -1..7 {
                for k in -1..5 {
                    for b in &basis {
                        s.push(Sphere {
                            c: [
                                (i as f64 + b[0]) * a,
                                (j as f64 + b[1]) * a,
                                (k as f64 + b[2]) * a,
                            ],
                            r,
                        });
                    }
                }
            }
        }
        let reg = Region {
            x0: 0.0,
            x1: 6.0 * a,
            y0: 0.0,
            y1: 6.0 * a,
        };
        let v = volume_fraction(&s, &reg, [3.0 * a, 2.0 * a], 0.0, 4.0 * a).unwrap();
        let expect = PI / (3.0 * 2f64.sqrt());
        assert!((v.mean - expect).abs() < 1e-5, "{} vs {expect}", v.mean);
        assert!(v.std < 1e-5);
    }

    #[test]
    fn monolayer_on_the_platform_has_mean_height_one() {
        let s: Vec<Sphere> = (0..10)
            .map(|i| Sphere {
                c: [i as f64, 0.0, 0.3],
                r: 0.3,
            })
            .collect();
        assert_eq!(mean_height_over_diameter(&s, 0.0), Some(1.0));
        let mut two = s.clone();
        two.push(Sphere {
            c: [0.5, 0.0, 0.3 + 0.6 * 0.75f64.sqrt() * 1.0 + 0.3],
            r: 0.3,
        });
        assert!(mean_height_over_diameter(&two, 0.0).unwrap() > 1.0);
    }

    #[test]
    fn the_deposited_region_ends_at_the_last_covered_column() {
        // A square monolayer (π/4 covered) over columns 0-3 and 5 of 10, column 4 bare (a gap of
        // the layer), one lone particle in column 8 (below the threshold): 6 columns deposited.
        let d = 50e-6;
        let cell = [8.0 * d, 10.0 * d];
        let mut s = Vec::new();
        for col in [0usize, 1, 2, 3, 5] {
            for i in 0..8 {
                for j in 0..10 {
                    s.push(Sphere {
                        c: [
                            (col * 8 + i) as f64 * d + 0.5 * d,
                            (j as f64 + 0.5) * d,
                            0.5 * d,
                        ],
                        r: 0.5 * d,
                    });
                }
            }
        }
        s.push(Sphere {
            c: [8.5 * cell[0], 0.5 * cell[1], 0.5 * d],
            r: 0.5 * d,
        });
        let reg = Region {
            x0: 0.0,
            x1: 10.0 * cell[0],
            y0: 0.0,
            y1: cell[1],
        };
        let a = area_ratio(&s, &reg, cell, AREA_RESOLUTION).unwrap();
        assert_eq!(deposited_columns(&a, DEPOSIT_COVERAGE), 6);
        let dep = a.first_columns(6).unwrap();
        // Five of six columns at π/4, one bare: mean 5π/24, population std over the cells.
        let expect = 5.0 * PI / 24.0;
        assert!((dep.mean - expect).abs() < 2e-4, "{} vs {expect}", dep.mean);
        let sd = ((5.0 * (PI / 4.0 - expect).powi(2) + expect * expect) / 6.0).sqrt();
        assert!((dep.std - sd).abs() < 2e-4, "{} vs {sd}", dep.std);
        assert_eq!(deposited_columns(&a, 0.9), 0);
        assert_eq!(a.first_columns(0), None);
        assert_eq!(a.first_columns(11), None);
    }

    #[test]
    fn regions_must_be_whole_cells() {
        let reg = Region {
            x0: 0.0,
            x1: 1.0e-3,
            y0: 0.0,
            y1: 1.0e-3,
        };
        let e = area_ratio(&[], &reg, [3e-4, 5e-4], AREA_RESOLUTION).unwrap_err();
        assert!(e.to_string().contains("whole number"));
    }
}
