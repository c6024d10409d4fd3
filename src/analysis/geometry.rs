//! Exact areas and volumes of disks and spheres cut by axis-aligned lines and planes, written by
//! hand (no crate computes clipped disk areas or sphere–box volumes).

use std::f64::consts::{FRAC_PI_2, PI};

/// Volume [m³] of the part of a sphere (centre height `zc`, radius `r`) between heights `z0` and
/// `z1` (z0 ≤ z1), from the spherical-cap formula V(h) = πh²(3r − h)/3.
pub fn sphere_slab_volume(zc: f64, r: f64, z0: f64, z1: f64) -> f64 {
    // Volume of the sphere below height z.
    let below = |z: f64| {
        let h = (z - (zc - r)).clamp(0.0, 2.0 * r);
        PI * h * h * (3.0 * r - h) / 3.0
    };
    (below(z1) - below(z0)).max(0.0)
}

/// Volume fraction of spheres (heights `z`, radii `r`) in the slab z0 ≤ z ≤ z1 of a box whose
/// horizontal cross-section has area `area` [m²] and is fully covered by the spheres' periodic
/// images (a box periodic in x and y): Σ V_slab / (area·(z1 − z0)).
pub fn slab_volume_fraction(z: &[f64], r: &[f64], z0: f64, z1: f64, area: f64) -> f64 {
    let v: f64 = z
        .iter()
        .zip(r)
        .map(|(zc, rr)| sphere_slab_volume(*zc, *rr, z0, z1))
        .sum();
    v / (area * (z1 - z0))
}

/// ∫₀ˣ sqrt(r² − t²) dt for |x| ≤ r, continued as constant ±πr²/4 beyond.
fn quarter_integral(x: f64, r: f64) -> f64 {
    if x >= r {
        return PI * r * r / 4.0;
    }
    if x <= -r {
        return -PI * r * r / 4.0;
    }
    0.5 * (x * (r * r - x * x).sqrt() + r * r * (x / r).asin())
}

/// ∫_{x0}^{x1} min(w(x), c) dx with w(x) = sqrt(max(0, r² − x²)) and c ≥ 0.
fn integral_min(x0: f64, x1: f64, r: f64, c: f64) -> f64 {
    let full = quarter_integral(x1, r) - quarter_integral(x0, r);
    if c >= r {
        return full;
    }
    // Where |x| < s the chord exceeds c; there min(w, c) = c.
    let s = (r * r - c * c).sqrt();
    let (u0, u1) = (x0.clamp(-s, s), x1.clamp(-s, s));
    full - ((quarter_integral(u1, r) - quarter_integral(u0, r)) - c * (u1 - u0))
}

/// ∫_{x0}^{x1} clamp(w(x), a, b) dx, a < b.
fn integral_clamp(x0: f64, x1: f64, r: f64, a: f64, b: f64) -> f64 {
    if b <= 0.0 {
        b * (x1 - x0)
    } else if a >= 0.0 {
        a * (x1 - x0) + integral_min(x0, x1, r, b) - integral_min(x0, x1, r, a)
    } else {
        integral_min(x0, x1, r, b)
    }
}

/// Exact area [m²] of the disk of radius `r` centred at (`cx`, `cy`) inside the rectangle
/// [x0, x1] × [y0, y1]: the integral over x of the clipped vertical chord, in closed form.
pub fn disk_rect_area(cx: f64, cy: f64, r: f64, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
    let (x0, x1) = ((x0 - cx).max(-r), (x1 - cx).min(r));
    if x1 <= x0 || r <= 0.0 {
        return 0.0;
    }
    let (y0, y1) = (y0 - cy, y1 - cy);
    if y1 <= y0 {
        return 0.0;
    }
    // Upper boundary clamp(w, y0, y1) minus lower boundary clamp(−w, y0, y1).
    let upper = integral_clamp(x0, x1, r, y0, y1);
    let lower = -integral_clamp(x0, x1, r, -y1, -y0);
    (upper - lower).max(0.0)
}

/// Gauss–Legendre nodes and weights on [−1, 1] (Newton on the Legendre recurrence).
fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
            let mut dp = 0.0;
            for _ in 0..100 {
                let (mut p0, mut p1) = (1.0, x);
                for k in 2..=n {
                    let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                    p0 = p1;
                    p1 = p2;
                }
                dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
                let dx = p1 / dp;
                x -= dx;
                if dx.abs() < 1e-15 {
                    break;
                }
            }
            (x, 2.0 / ((1.0 - x * x) * dp * dp))
        })
        .collect()
}

/// Volume [m³] of a sphere inside an axis-aligned box: the exact clipped-disk area integrated
/// over height by 48-point Gauss–Legendre in the polar angle θ (z = zc + r·sin θ, where the
/// integrand is smooth); relative error below 1e-6 in the tests.
pub fn sphere_box_volume(c: [f64; 3], r: f64, lo: [f64; 3], hi: [f64; 3]) -> f64 {
    let z0 = lo[2].max(c[2] - r);
    let z1 = hi[2].min(c[2] + r);
    if z1 <= z0 {
        return 0.0;
    }
    // Entirely inside in x and y: the slab formula is exact.
    if c[0] - r >= lo[0] && c[0] + r <= hi[0] && c[1] - r >= lo[1] && c[1] + r <= hi[1] {
        return sphere_slab_volume(c[2], r, z0, z1);
    }
    thread_local! {
        static GL: Vec<(f64, f64)> = gauss_legendre(48);
    }
    let t0 = ((z0 - c[2]) / r).clamp(-1.0, 1.0).asin();
    let t1 = ((z1 - c[2]) / r).clamp(-1.0, 1.0).asin();
    let (mid, half) = (0.5 * (t0 + t1), 0.5 * (t1 - t0));
    GL.with(|gl| {
        gl.iter()
            .map(|&(x, w)| {
                let t = mid + half * x;
                let rc = r * t.cos();
                w * disk_rect_area(c[0], c[1], rc, lo[0], hi[0], lo[1], hi[1]) * r * t.cos()
            })
            .sum::<f64>()
            * half
    })
}

/// The angle [rad] between two vectors, in [0, π].
pub fn angle_between(a: [f64; 3], b: [f64; 3]) -> f64 {
    let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let cross = [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ];
    let cn = (cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2]).sqrt();
    // atan2 of |a×b| and a·b is accurate at every angle, unlike acos.
    cn.atan2(dot).clamp(0.0, PI)
}

/// Convenience: π/2.
pub const RIGHT_ANGLE: f64 = FRAC_PI_2;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slab_volumes_add_up_to_the_sphere() {
        let (zc, r) = (0.3, 0.1);
        let whole = 4.0 / 3.0 * PI * r * r * r;
        assert!((sphere_slab_volume(zc, r, -1.0, 1.0) - whole).abs() < 1e-15);
        let parts = sphere_slab_volume(zc, r, -1.0, 0.27) + sphere_slab_volume(zc, r, 0.27, 1.0);
        assert!((parts - whole).abs() < 1e-15);
        assert!((sphere_slab_volume(zc, r, 0.0, zc) - 0.5 * whole).abs() < 1e-15);
    }

    #[test]
    fn simple_cubic_lattice_fills_pi_over_six() {
        let (mut z, mut r) = (Vec::new(), Vec::new());
        for k in 0..10 {
            z.push(0.5 + k as f64);
            r.push(0.5);
        }
        let phi = slab_volume_fraction(&z, &r, 2.0, 7.0, 1.0);
        assert!((phi - PI / 6.0).abs() < 1e-12);
    }

    #[test]
    fn disk_areas_clipped_by_rectangles_are_exact() {
        let r = 1.0;
        // Whole disk, half disk, quarter disk.
        assert!((disk_rect_area(0.0, 0.0, r, -2.0, 2.0, -2.0, 2.0) - PI).abs() < 1e-14);
        assert!((disk_rect_area(0.0, 0.0, r, 0.0, 2.0, -2.0, 2.0) - PI / 2.0).abs() < 1e-14);
        assert!((disk_rect_area(0.0, 0.0, r, 0.0, 2.0, 0.0, 2.0) - PI / 4.0).abs() < 1e-14);
        // Circular segment cut at x = 0.5: r²acos(d/r) − d·sqrt(r² − d²).
        let seg = (0.5f64).acos() - 0.5 * (0.75f64).sqrt();
        assert!((disk_rect_area(0.0, 0.0, r, 0.5, 3.0, -3.0, 3.0) - seg).abs() < 1e-14);
        // Inscribed square of side √2: area 2.
        let h = 0.5f64.sqrt();
        assert!((disk_rect_area(0.0, 0.0, r, -h, h, -h, h) - 2.0).abs() < 1e-14);
        // Four quadrant-aligned pieces add up to the disk, for an off-centre split.
        let (sx, sy) = (0.3, -0.6);
        let sum = disk_rect_area(0.1, 0.2, r, -5.0, sx, -5.0, sy)
            + disk_rect_area(0.1, 0.2, r, sx, 5.0, -5.0, sy)
            + disk_rect_area(0.1, 0.2, r, -5.0, sx, sy, 5.0)
            + disk_rect_area(0.1, 0.2, r, sx, 5.0, sy, 5.0);
        assert!((sum - PI).abs() < 1e-13);
    }

    #[test]
    fn sphere_box_volumes() {
        let r = 1.0;
        let whole = 4.0 / 3.0 * PI;
        let v = sphere_box_volume([0.0, 0.0, 0.0], r, [-2.0; 3], [2.0; 3]);
        assert!((v - whole).abs() < 1e-12);
        // An octant.
        let v = sphere_box_volume([0.0, 0.0, 0.0], r, [0.0; 3], [2.0; 3]);
        assert!((v - whole / 8.0).abs() < 1e-6 * whole);
        // Half in x.
        let v = sphere_box_volume([0.0, 0.0, 0.0], r, [0.0, -2.0, -2.0], [2.0; 3]);
        assert!((v - whole / 2.0).abs() < 1e-6 * whole);
    }

    #[test]
    fn angles() {
        assert!(
            (angle_between([1.0, 0.0, 0.0], [0.5, 0.75f64.sqrt(), 0.0]) - PI / 3.0).abs() < 1e-15
        );
        assert!((angle_between([1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]) - PI).abs() < 1e-15);
        assert!((angle_between([1.0, 2.0, 3.0], [0.0, 0.0, 1.0]) - RIGHT_ANGLE).abs() > 0.1);
    }
}
