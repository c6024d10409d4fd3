//! The blade-gap analysis: heights of the particle clusters that must pass under the blade, the
//! critical diameters they imply, and the threshold the monodisperse sweep actually shows.
//!
//! The paper prints Eq. (4) as H = (1 + √6/2)d, but the height of a regular tetrahedron of
//! spheres of diameter d standing on a face is d + (√6/3)d (the tetrahedron of centres has edge d
//! and height √(2/3)·d), and the paper's own critical diameter 82.6 µm at a 150 µm gap needs √6/3:
//! 150/(1 + √6/3) = 82.58, whereas 150/(1 + √6/2) = 67.4. The true height is used here.

use serde::Serialize;

/// Height of an equilateral triangle of touching spheres standing on an edge (one sphere resting
/// in the groove of two on the platform): H = (1 + √3/2)·d (the paper's Eq. 5) [m].
pub fn triangle_height(d: f64) -> f64 {
    (1.0 + 3f64.sqrt() / 2.0) * d
}

/// Height of a regular tetrahedron of touching spheres on a face: H = (1 + √6/3)·d [m].
pub fn tetrahedron_height(d: f64) -> f64 {
    (1.0 + 6f64.sqrt() / 3.0) * d
}

/// The largest diameter [m] whose cluster still passes a gap [m]: gap / (H/d).
pub fn critical_diameter(gap: f64, height_per_diameter: f64) -> f64 {
    gap / height_per_diameter
}

/// Critical diameters for one gap.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CriticalDiameters {
    /// Gap [m].
    pub gap: f64,
    /// Below this diameter a regular tetrahedron passes [m].
    pub tetrahedron: f64,
    /// Below this diameter an equilateral triangle passes [m].
    pub triangle: f64,
}

/// Critical diameters of both clusters at a gap (82.6 and 80.4 µm at 150 µm).
pub fn critical_diameters(gap: f64) -> CriticalDiameters {
    CriticalDiameters {
        gap,
        tetrahedron: critical_diameter(gap, tetrahedron_height(1.0)),
        triangle: critical_diameter(gap, triangle_height(1.0)),
    }
}

/// The threshold the sweep shows: the interval (d_lo, d_hi) [m] between the largest diameter
/// whose bed has particles on others (mean z/d above 1 + `tolerance`) and the next larger
/// diameter of the sweep, provided every diameter from d_hi up is a single layer. `None` if the
/// sweep does not have that shape (no piled diameter, or piling above a single-layer one).
pub fn sweep_threshold(points: &[(f64, f64)], tolerance: f64) -> Option<(f64, f64)> {
    let mut p = points.to_vec();
    p.sort_by(|a, b| a.0.total_cmp(&b.0));
    let piled = |z: f64| z > 1.0 + tolerance;
    let last_piled = p.iter().rposition(|q| piled(q.1))?;
    if last_piled + 1 >= p.len() {
        return None;
    }
    if p[..last_piled].iter().any(|q| !piled(q.1)) {
        return None;
    }
    Some((p[last_piled].0, p[last_piled + 1].0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_critical_diameters_at_150_um() {
        let c = critical_diameters(150e-6);
        assert!(
            (c.tetrahedron * 1e6 - 82.6).abs() < 0.05,
            "{}",
            c.tetrahedron
        );
        assert!((c.triangle * 1e6 - 80.4).abs() < 0.05, "{}", c.triangle);
        // The printed Eq. (4) would give 67.4 µm, not the paper's 82.6.
        assert!((150.0 / (1.0 + 6f64.sqrt() / 2.0) - 67.4).abs() < 0.05);
    }

    #[test]
    fn tetrahedron_height_is_that_of_four_touching_spheres() {
        // Centres: a triangle of side d at height d/2, apex above its centroid.
        let d = 1.0;
        let apex = 0.5 * d + ((d * d) - (d / 3f64.sqrt()).powi(2)).sqrt();
        assert!((tetrahedron_height(d) - (apex + 0.5 * d)).abs() < 1e-15);
        let groove = 0.5 * d + (d * d - 0.25 * d * d).sqrt();
        assert!((triangle_height(d) - (groove + 0.5 * d)).abs() < 1e-15);
    }

    #[test]
    fn threshold_from_a_sweep() {
        let pts = [
            (50e-6, 1.6),
            (60e-6, 1.4),
            (70e-6, 1.2),
            (80e-6, 1.1),
            (90e-6, 1.0),
            (100e-6, 1.001),
        ];
        assert_eq!(sweep_threshold(&pts, 0.02), Some((80e-6, 90e-6)));
        let bad = [(50e-6, 1.0), (60e-6, 1.4), (70e-6, 1.0)];
        assert_eq!(sweep_threshold(&bad, 0.02), None);
    }
}
