//! Three-particle contact angles (the paper's Fig. 12).

use serde::Serialize;

use super::Sphere;
use super::geometry::angle_between;

/// Histogram of contact angles over 0–180° in 1° bins.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct ContactAngles {
    /// Counts per 1° bin: bin k holds angles in [k°, k+1°).
    pub histogram: Vec<u64>,
    /// Sum of the angles [°] per bin (for the peak estimate).
    pub sums: Vec<f64>,
    /// Number of angles counted.
    pub angles: u64,
    /// Particles that served as the vertex (inside the window, with ≥ 2 contacts).
    pub vertices: u64,
}

impl Default for ContactAngles {
    fn default() -> Self {
        ContactAngles {
            histogram: vec![0; 180],
            sums: vec![0.0; 180],
            angles: 0,
            vertices: 0,
        }
    }
}

impl ContactAngles {
    /// Adds another sample (a later snapshot of the same run).
    pub fn merge(&mut self, o: &ContactAngles) {
        for k in 0..180 {
            self.histogram[k] += o.histogram[k];
            self.sums[k] += o.sums[k];
        }
        self.angles += o.angles;
        self.vertices += o.vertices;
    }

    /// The peak [°]: the mean angle of the modal bin and its two neighbours (so a distribution
    /// concentrated at exactly 60° reports 60°, not a bin edge). `None` for an empty histogram.
    pub fn peak_deg(&self) -> Option<f64> {
        if self.angles == 0 {
            return None;
        }
        let modal = (0..180).max_by_key(|&k| (self.histogram[k], std::cmp::Reverse(k)))?;
        let (lo, hi) = (modal.saturating_sub(1), (modal + 1).min(179));
        let n: u64 = self.histogram[lo..=hi].iter().sum();
        let s: f64 = self.sums[lo..=hi].iter().sum();
        Some(s / n as f64)
    }
}

/// Default contact tolerance of [`contact_angles`]: centres closer than (R_i + R_j)·(1 + 0.005).
pub const CONTACT_TOLERANCE: f64 = 0.005;

/// **Contact angles**: for every particle i whose centre lies in the x window (all particles
/// when `window` is `None`) and every pair (j, k) of particles in contact with it, the angle at i
/// between the contact vectors x_j − x_i and x_k − x_i. Two particles are in contact when their
/// centres are closer than (R_i + R_j)(1 + `tolerance`) (a snapshot carries no contact list; the
/// default 0.5 % admits JKR contacts in tension and excludes neighbours a visible gap apart).
/// Three mutually touching equal spheres give 60°; a regular tetrahedron gives 60° at every
/// vertex for every pair.
pub fn contact_angles(
    spheres: &[Sphere],
    window: Option<(f64, f64)>,
    tolerance: f64,
) -> ContactAngles {
    let mut out = ContactAngles::default();
    if spheres.is_empty() {
        return out;
    }
    // A uniform grid with cells of the largest contact distance.
    let rmax = spheres.iter().map(|s| s.r).fold(0.0, f64::max);
    let size = 2.0 * rmax * (1.0 + tolerance);
    let lo = [0, 1, 2].map(|k| spheres.iter().map(|s| s.c[k]).fold(f64::INFINITY, f64::min));
    let key = |c: &[f64; 3]| [0, 1, 2].map(|k| ((c[k] - lo[k]) / size).floor() as i64);
    let mut grid: std::collections::HashMap<[i64; 3], Vec<usize>> =
        std::collections::HashMap::new();
    for (i, s) in spheres.iter().enumerate() {
        grid.entry(key(&s.c)).or_default().push(i);
    }
    let mut contacts: Vec<[f64; 3]> = Vec::new();
    for (i, s) in spheres.iter().enumerate() {
        if let Some((x0, x1)) = window
            && !(s.c[0] >= x0 && s.c[0] <= x1)
        {
            continue;
        }
        contacts.clear();
        let k = key(&s.c);
        // Visit neighbour cells in a fixed order so the result is deterministic.
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if let Some(v) = grid.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                        for &j in v {
                            if j == i {
                                continue;
                            }
                            let o = &spheres[j];
                            let d = [o.c[0] - s.c[0], o.c[1] - s.c[1], o.c[2] - s.c[2]];
                            let lim = (s.r + o.r) * (1.0 + tolerance);
                            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < lim * lim {
                                contacts.push(d);
                            }
                        }
                    }
                }
            }
        }
        if contacts.len() >= 2 {
            out.vertices += 1;
        }
        for a in 0..contacts.len() {
            for b in a + 1..contacts.len() {
                let deg = angle_between(contacts[a], contacts[b]).to_degrees();
                let bin = (deg.floor() as usize).min(179);
                out.histogram[bin] += 1;
                out.sums[bin] += deg;
                out.angles += 1;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regular_tetrahedron_gives_sixty_degrees() {
        let d = 80e-6;
        let r = 0.5 * d;
        let h = (2.0f64 / 3.0).sqrt() * d;
        let s = [
            Sphere {
                c: [0.0, 0.0, r],
                r,
            },
            Sphere { c: [d, 0.0, r], r },
            Sphere {
                c: [0.5 * d, 0.75f64.sqrt() * d, r],
                r,
            },
            Sphere {
                c: [0.5 * d, 0.75f64.sqrt() * d / 3.0, r + h],
                r,
            },
        ];
        let a = contact_angles(&s, None, CONTACT_TOLERANCE);
        // Each vertex has 3 contacts → 3 pairs; 4 vertices → 12 angles, all 60°.
        assert_eq!(a.angles, 12);
        let mean = a.sums.iter().sum::<f64>() / a.angles as f64;
        assert!((mean - 60.0).abs() < 1e-9);
        assert!((a.peak_deg().unwrap() - 60.0).abs() < 1e-9);
    }

    #[test]
    fn square_lattice_gives_ninety_and_one_eighty() {
        // A 3×3 square monolayer. The window holds the middle column: (1,0) and (1,2) have 3
        // contacts (2 right angles, 1 straight each), the centre (1,1) has 4 (4 right, 2 straight).
        let d = 1.0;
        let mut s = Vec::new();
        for i in 0..3 {
            for j in 0..3 {
                s.push(Sphere {
                    c: [i as f64 * d, j as f64 * d, 0.5],
                    r: 0.5,
                });
            }
        }
        let a = contact_angles(&s, Some((0.9, 1.1)), CONTACT_TOLERANCE);
        assert_eq!(a.histogram[90], 2 + 4 + 2);
        assert_eq!(a.histogram[179], 1 + 2 + 1);
        assert_eq!(a.vertices, 3);
    }

    #[test]
    fn a_visible_gap_is_not_a_contact() {
        let s = [
            Sphere {
                c: [0.0, 0.0, 0.0],
                r: 0.5,
            },
            Sphere {
                c: [1.01, 0.0, 0.0],
                r: 0.5,
            },
            Sphere {
                c: [0.0, 1.0, 0.0],
                r: 0.5,
            },
        ];
        assert_eq!(contact_angles(&s, None, CONTACT_TOLERANCE).angles, 0);
    }
}
