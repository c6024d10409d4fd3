//! The damping coefficient that reproduces a coefficient of restitution.
//!
//! The normal damping force is `F_d = −α·sqrt(m*·k_n)·v_n` with `k_n = (4/3)·E*·a` and the
//! contact radius `a = sqrt(R*·δ)` (Tsuji, Tanaka & Ishida 1992, Powder Technol. 71, 239; the
//! same form as LAMMPS `damping tsuji`/`coeff_restitution`). Scaling the Hertz equation of motion
//! `m*·δ'' = −K·δ^{3/2} − α·sqrt(m*·K)·δ^{1/4}·δ'` (K = 4/3·E*·sqrt(R*)) by the impact speed leaves
//! `X'' = −X^{3/2} − α·X^{1/4}·X'` with `X(0) = 0, X'(0) = 1`, so the restitution `e = −X'(t_end)`
//! at the end of contact depends on α alone, not on speed, size or stiffness.
//!
//! [`alpha_for_restitution`] inverts that relation *exactly* (to 1e-10): it integrates the
//! dimensionless equation with RK4 and bisects on α. LAMMPS instead uses Tsuji's polynomial fit
//! [`alpha_tsuji_polynomial`], which misses the target restitution by up to a few per cent; it is
//! offered for like-for-like comparisons with LAMMPS. Written here because no crate provides it.

/// Restitution produced by damping coefficient α in the dimensionless Hertz problem.
pub fn restitution_for_alpha(alpha: f64) -> f64 {
    // State (X, V). RK4 with a fine fixed step; near X = 0 the X^{1/4} factor is not smooth, so
    // the step is small and the exit is found by linear interpolation within the last step.
    let h = 2.0e-4;
    let accel = |x: f64, v: f64| {
        let xp = x.max(0.0);
        let s = xp.sqrt();
        -(s * xp) - alpha * s.sqrt() * v
    };
    let (mut x, mut v) = (0.0f64, 1.0f64);
    let mut t = 0.0;
    while t < 500.0 {
        let (k1x, k1v) = (v, accel(x, v));
        let (k2x, k2v) = (
            v + 0.5 * h * k1v,
            accel(x + 0.5 * h * k1x, v + 0.5 * h * k1v),
        );
        let (k3x, k3v) = (
            v + 0.5 * h * k2v,
            accel(x + 0.5 * h * k2x, v + 0.5 * h * k2v),
        );
        let (k4x, k4v) = (v + h * k3v, accel(x + h * k3x, v + h * k3v));
        let xn = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
        let vn = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        t += h;
        if xn <= 0.0 && t > h {
            // Interpolate the velocity at the crossing X = 0.
            let f = x / (x - xn);
            return -(v + f * (vn - v));
        }
        if vn >= 0.0 && v < 0.0 && xn > 0.0 {
            // Turned back towards compression again: over-damped, never leaves.
            return 0.0;
        }
        x = xn;
        v = vn;
    }
    0.0
}

/// The α of the damping law that gives restitution `e` exactly (bisection, |Δα| < 1e-12).
///
/// # Panics
/// If `e` is outside (0, 1]; materials are validated before this is called.
pub fn alpha_for_restitution(e: f64) -> f64 {
    assert!(e > 0.0 && e <= 1.0, "restitution {e} outside (0, 1]");
    if e >= 1.0 {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    while restitution_for_alpha(hi) > e {
        hi *= 2.0;
        assert!(hi < 1.0e6, "restitution {e} too small to reach");
    }
    while hi - lo > 1.0e-12 * hi.max(1.0) {
        let mid = 0.5 * (lo + hi);
        if restitution_for_alpha(mid) > e {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Tsuji's polynomial fit α(e), as LAMMPS 29Sep2021 `damping coeff_restitution` evaluates it.
pub fn alpha_tsuji_polynomial(e: f64) -> f64 {
    1.2728 - 4.2783 * e + 11.087 * e.powi(2) - 22.348 * e.powi(3) + 27.467 * e.powi(4)
        - 18.022 * e.powi(5)
        + 4.8218 * e.powi(6)
}

/// The restitution to give LAMMPS 29Sep2021 `damping tsuji` so that it damps with coefficient
/// `alpha` (its polynomial is decreasing on [0, 1]; bisection to 1e-15).
pub fn tsuji_input_for_alpha(alpha: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if alpha_tsuji_polynomial(mid) > alpha {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-15 {
            break;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tsuji_input_inverts_the_polynomial() {
        let a = alpha_for_restitution(0.5);
        assert!((alpha_tsuji_polynomial(tsuji_input_for_alpha(a)) - a).abs() < 1e-12);
    }

    #[test]
    fn no_damping_restores_the_impact_speed() {
        assert!((restitution_for_alpha(0.0) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn inversion_round_trips() {
        for e in [0.1, 0.3, 0.5, 0.7, 0.9, 0.99] {
            let a = alpha_for_restitution(e);
            assert!((restitution_for_alpha(a) - e).abs() < 1e-9, "e = {e}");
        }
    }

    #[test]
    fn tsuji_polynomial_is_the_exact_inverse_for_the_particle_mass() {
        // Tsuji's fit is α(e) for damping written with sqrt(2·m*·k_n) (m = 2m*: the mass of one
        // of two equal spheres), so it is the exact α for our sqrt(m*·k_n) form divided by √2.
        // A fit of a smooth curve by a sixth-degree polynomial: agreement within 1 %.
        for e in [0.1, 0.3, 0.5, 0.7, 0.9] {
            let exact = alpha_for_restitution(e) / 2f64.sqrt();
            let poly = alpha_tsuji_polynomial(e);
            assert!(
                (exact - poly).abs() < 0.01 * exact,
                "e = {e}: {exact} vs {poly}"
            );
        }
    }
}
