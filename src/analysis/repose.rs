//! The angle of repose of a pile (Table 1).

use serde::Serialize;

use super::{MeasureError, Sphere};

/// Angle of repose of one pile.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Repose {
    /// Mean of the sector angles [°].
    pub angle_deg: f64,
    /// Standard deviation of the sector angles [°].
    pub spread_deg: f64,
    /// The angle fitted in each azimuthal sector [°].
    pub sectors_deg: Vec<f64>,
    /// Radial range of the fit [m].
    pub fit_range: [f64; 2],
}

/// Options of [`angle_of_repose`].
#[derive(Debug, Clone, Copy)]
pub struct ReposeOptions {
    /// Pile axis (x, y) [m].
    pub center: [f64; 2],
    /// Height of the base (dish surface) [m].
    pub base_z: f64,
    /// Radius of the base [m]; `None`: the radial extent of the particles resting within one
    /// diameter of the base.
    pub base_radius: Option<f64>,
    /// Number of azimuthal sectors.
    pub sectors: usize,
    /// Fit range as fractions of the base radius.
    pub fit: [f64; 2],
}

impl Default for ReposeOptions {
    fn default() -> Self {
        ReposeOptions {
            center: [0.0, 0.0],
            base_z: 0.0,
            base_radius: None,
            sectors: 8,
            fit: [0.25, 0.85],
        }
    }
}

/// Gap allowed between touching spheres, as a fraction of the sum of their radii, when the pile
/// is traced through its contacts: 2 %, above the overlaps and JKR neck separations of resting
/// contacts (< 1 % of a radius at the profiles' moduli) and far below the spacing of particles
/// that do not touch.
pub const SUPPORT_TOLERANCE: f64 = 0.02;

/// The spheres that rest on the base, directly or through a chain of contacts: the pile. A
/// particle left stuck high on a lifted cylinder, or still in flight, touches nothing that
/// stands on the dish, and would otherwise become the "free surface" of its radial bin (a few
/// such particles turned a 16° pile into −23°). Contacts: centre distance below
/// `(1 + SUPPORT_TOLERANCE)` × the sum of the radii; on the base: bottom within
/// `SUPPORT_TOLERANCE` × diameter of `base_z`. Order is kept.
pub fn supported(spheres: &[Sphere], base_z: f64) -> Vec<Sphere> {
    spheres
        .iter()
        .zip(supported_mask(spheres, base_z))
        .filter(|(_, k)| *k)
        .map(|(s, _)| *s)
        .collect()
}

/// Which of `spheres` are [`supported`] by the base at `base_z` (one flag per sphere, in order).
pub fn supported_mask(spheres: &[Sphere], base_z: f64) -> Vec<bool> {
    let n = spheres.len();
    let r_max = spheres.iter().map(|s| s.r).fold(0.0, f64::max);
    if n == 0 || !(r_max > 0.0) {
        return vec![false; n];
    }
    // Uniform grid of cells 2 r_max (1 + tol): touching spheres are in neighbouring cells.
    let h = 2.0 * r_max * (1.0 + SUPPORT_TOLERANCE);
    let key = |s: &Sphere| {
        [
            (s.c[0] / h).floor() as i64,
            (s.c[1] / h).floor() as i64,
            (s.c[2] / h).floor() as i64,
        ]
    };
    let mut grid: std::collections::HashMap<[i64; 3], Vec<usize>> =
        std::collections::HashMap::new();
    for (i, s) in spheres.iter().enumerate() {
        grid.entry(key(s)).or_default().push(i);
    }
    let mut on = vec![false; n];
    let mut stack: Vec<usize> = (0..n)
        .filter(|&i| {
            spheres[i].c[2] - spheres[i].r < base_z + 2.0 * SUPPORT_TOLERANCE * spheres[i].r
        })
        .collect();
    for &i in &stack {
        on[i] = true;
    }
    while let Some(i) = stack.pop() {
        let (a, k) = (&spheres[i], key(&spheres[i]));
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(cell) = grid.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) else {
                        continue;
                    };
                    for &j in cell {
                        if on[j] {
                            continue;
                        }
                        let b = &spheres[j];
                        let d2 = (0..3).map(|m| (a.c[m] - b.c[m]).powi(2)).sum::<f64>();
                        if d2 < ((a.r + b.r) * (1.0 + SUPPORT_TOLERANCE)).powi(2) {
                            on[j] = true;
                            stack.push(j);
                        }
                    }
                }
            }
        }
    }
    on
}

/// **Angle of repose**, as a side view of the pile measures it: in each of `sectors` azimuthal
/// sectors around the axis, the free surface is the highest particle top (z + R) in radial bins
/// of one mean diameter; a straight line h = h₀ − r·tan θ is fitted by least squares to the bins
/// between `fit[0]` and `fit[1]` of the base radius (leaving out the rounded apex and the toe at
/// the rim), and θ is that sector's angle. Reported: the mean and standard deviation over sectors.
/// Only the pile is measured: the spheres [`supported`] by the base through their contacts.
pub fn angle_of_repose(spheres: &[Sphere], o: &ReposeOptions) -> Result<Repose, MeasureError> {
    let spheres = &supported(spheres, o.base_z);
    if spheres.is_empty() {
        return Err(MeasureError::NoParticles);
    }
    let d_mean = 2.0 * spheres.iter().map(|s| s.r).sum::<f64>() / spheres.len() as f64;
    let rho = |s: &Sphere| ((s.c[0] - o.center[0]).powi(2) + (s.c[1] - o.center[1]).powi(2)).sqrt();
    let base = match o.base_radius {
        Some(b) => b,
        None => spheres
            .iter()
            .filter(|s| s.c[2] - s.r < o.base_z + d_mean)
            .map(|s| rho(s) + s.r)
            .fold(0.0, f64::max),
    };
    if !(base > 4.0 * d_mean) {
        return Err(MeasureError::SmallPile { base });
    }
    let (r0, r1) = (o.fit[0] * base, o.fit[1] * base);
    let nbins = ((r1 - r0) / d_mean).floor().max(3.0) as usize;
    let bw = (r1 - r0) / nbins as f64;
    let mut tops = vec![vec![f64::NEG_INFINITY; nbins]; o.sectors];
    for s in spheres {
        let r = rho(s);
        if r < r0 || r >= r1 {
            continue;
        }
        let phi = (s.c[1] - o.center[1])
            .atan2(s.c[0] - o.center[0])
            .rem_euclid(std::f64::consts::TAU);
        let sec = ((phi / std::f64::consts::TAU * o.sectors as f64) as usize).min(o.sectors - 1);
        let bin = (((r - r0) / bw) as usize).min(nbins - 1);
        let top = s.c[2] + s.r - o.base_z;
        if top > tops[sec][bin] {
            tops[sec][bin] = top;
        }
    }
    let mut angles = Vec::with_capacity(o.sectors);
    for (k, t) in tops.iter().enumerate() {
        let pts: Vec<(f64, f64)> = t
            .iter()
            .enumerate()
            .filter(|(_, h)| h.is_finite())
            .map(|(b, h)| (r0 + (b as f64 + 0.5) * bw, *h))
            .collect();
        if pts.len() < 3 {
            return Err(MeasureError::SparseSector { sector: k });
        }
        let n = pts.len() as f64;
        let (mx, my) = (
            pts.iter().map(|p| p.0).sum::<f64>() / n,
            pts.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
        angles.push((-sxy / sxx).atan().to_degrees());
    }
    let m = angles.iter().sum::<f64>() / angles.len() as f64;
    let sd = (angles.iter().map(|a| (a - m).powi(2)).sum::<f64>() / angles.len() as f64).sqrt();
    Ok(Repose {
        angle_deg: m,
        spread_deg: sd,
        sectors_deg: angles,
        fit_range: [r0, r1],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cone of spheres on a simple cubic lattice: every site under h(r) = H − r·tan θ.
    fn cone(theta_deg: f64, base: f64, d: f64) -> Vec<Sphere> {
        let t = theta_deg.to_radians().tan();
        let height = base * t;
        let n = (base / d).ceil() as i64;
        let mut s = Vec::new();
        for i in -n..=n {
            for j in -n..=n {
                let (x, y) = (i as f64 * d, j as f64 * d);
                let r = (x * x + y * y).sqrt();
                let mut k = 0;
                loop {
                    let z = 0.5 * d + k as f64 * d;
                    if z + 0.5 * d > height - r * t {
                        break;
                    }
                    s.push(Sphere {
                        c: [x, y, z],
                        r: 0.5 * d,
                    });
                    k += 1;
                }
            }
        }
        s
    }

    #[test]
    fn a_cone_of_known_slope_gives_its_angle() {
        for theta in [20.0, 26.0, 35.0] {
            let s = cone(theta, 3.0e-3, 60e-6);
            let o = ReposeOptions {
                base_radius: Some(3.0e-3),
                ..Default::default()
            };
            let r = angle_of_repose(&s, &o).unwrap();
            assert!(
                (r.angle_deg - theta).abs() < 1.0,
                "θ = {theta}: measured {}",
                r.angle_deg
            );
            assert_eq!(r.sectors_deg.len(), 8);
        }
    }

    #[test]
    fn particles_stuck_above_the_pile_do_not_change_its_angle() {
        // A 26° cone, and six particles left high over its flank (as on a lifted cylinder's
        // wall: at 0.5 of the base radius, well above the surface, touching nothing that rests
        // on the dish). Without the support test they are the tops of their bins.
        let (base, d) = (3.0e-3, 60e-6);
        let clean = cone(26.0, base, d);
        let mut s = clean.clone();
        for k in 0..6 {
            let phi = k as f64 * std::f64::consts::TAU / 6.0 + 0.1;
            s.push(Sphere {
                c: [
                    0.5 * base * phi.cos(),
                    0.5 * base * phi.sin(),
                    2.5e-3 + k as f64 * 2.0 * d,
                ],
                r: 0.5 * d,
            });
        }
        let o = ReposeOptions {
            base_radius: Some(base),
            ..Default::default()
        };
        let a = angle_of_repose(&clean, &o).unwrap().angle_deg;
        let b = angle_of_repose(&s, &o).unwrap().angle_deg;
        assert_eq!(a, b);
        assert!((b - 26.0).abs() < 1.0, "{b}");
        assert_eq!(supported(&s, 0.0).len(), clean.len());
    }

    #[test]
    fn a_chain_of_contacts_to_the_base_is_supported_and_a_gap_is_not() {
        let d = 1.0;
        let column = |gap: f64| -> Vec<Sphere> {
            (0..4)
                .map(|k| Sphere {
                    c: [
                        0.0,
                        0.0,
                        0.5 * d + k as f64 * d + if k >= 2 { gap } else { 0.0 },
                    ],
                    r: 0.5 * d,
                })
                .collect()
        };
        // Touching (0.1 % overlap) and a gap within the tolerance: all four stand on the base.
        assert_eq!(supported(&column(-0.001), 0.0).len(), 4);
        assert_eq!(
            supported(&column(0.5 * SUPPORT_TOLERANCE * d), 0.0).len(),
            4
        );
        // A gap of 5 % of the radius sum: the upper two float.
        assert_eq!(supported(&column(0.05 * d), 0.0).len(), 2);
    }

    #[test]
    fn the_base_radius_is_found_from_the_resting_particles() {
        let s = cone(30.0, 2.0e-3, 60e-6);
        let r = angle_of_repose(&s, &ReposeOptions::default()).unwrap();
        assert!((r.angle_deg - 30.0).abs() < 1.0, "{}", r.angle_deg);
    }
}
