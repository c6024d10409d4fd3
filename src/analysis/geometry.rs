//! Exact volumes of spheres cut by planes.

use std::f64::consts::PI;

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
        // Half below the centre.
        assert!((sphere_slab_volume(zc, r, 0.0, zc) - 0.5 * whole).abs() < 1e-15);
    }

    #[test]
    fn simple_cubic_lattice_fills_pi_over_six() {
        // Spheres of diameter a on a simple cubic lattice of spacing a: φ = π/6, in any slab
        // whose thickness is a whole number of lattice spacings.
        let a = 1.0;
        let (mut z, mut r) = (Vec::new(), Vec::new());
        for k in 0..10 {
            z.push(0.5 + k as f64);
            r.push(0.5);
        }
        // One sphere per unit cell of the column: area a².
        let phi = slab_volume_fraction(&z, &r, 2.0, 7.0, a * a);
        assert!((phi - PI / 6.0).abs() < 1e-12);
    }
}
