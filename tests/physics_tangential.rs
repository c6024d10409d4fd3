//! Tangential and rolling sub-models against rigid-body mechanics.

mod common;
use common::*;
use rakedem::dem::V3;

const G: f64 = 9.81;

#[test]
fn sliding_sphere_ends_rolling_at_five_sevenths() {
    // Rigid-body mechanics (e.g. Goldstein; the billiard-ball result): a sphere launched sliding
    // without spin on a plane with Coulomb friction μ rolls from t* = 2v₀/(7μg) at v = (5/7)v₀.
    let (r, v0, mu) = (3.0e-5, 0.05, 0.3);
    let mut s = on_plane(
        ti64(0.5, mu, 0.0),
        None,
        r,
        V3::new(v0, 0.0, 0.0),
        V3::zeros(),
        G,
    );
    let t_star = 2.0 * v0 / (7.0 * mu * G);
    let t_roll = run_until_rolling(&mut s, r, v0, 3.0 * t_star);
    let v_end = s.velocities()[0].x;
    assert!(
        rel(v_end, 5.0 / 7.0 * v0) < 0.005,
        "v_end = {v_end}, expected {}",
        5.0 / 7.0 * v0
    );
    let t_roll = t_roll.expect("never rolled");
    assert!(
        rel(t_roll, t_star) < 0.02,
        "rolling from {t_roll} s, expected {t_star} s"
    );
}

#[test]
fn rolling_resistance_decelerates_at_five_sevenths_mu_r_g() {
    // A sphere rolling without slip with a resisting torque μ_r·R·N (N = m g) obeys
    // (I + mR²)·dω/dt = −μ_r·R·m g, so dv/dt = −(5/7)·μ_r·g while it rolls.
    let (r, v0, mu_r) = (3.0e-5, 0.05, 0.02);
    let mut m = ti64(0.5, 0.5, 0.0);
    m.rolling_friction = mu_r;
    let mut s = on_plane(
        m,
        None,
        r,
        V3::new(v0, 0.0, 0.0),
        V3::new(0.0, v0 / r, 0.0),
        G,
    );
    let expect = 5.0 / 7.0 * mu_r * G;
    let decel = mid_deceleration(&mut s, v0, expect);
    assert!(
        rel(decel, expect) < 0.02,
        "deceleration {decel} vs {expect}"
    );
}

#[test]
fn rolling_resistance_off_means_no_deceleration() {
    let (r, v0) = (3.0e-5, 0.05);
    let mut s = on_plane(
        ti64(0.5, 0.5, 0.0),
        None,
        r,
        V3::new(v0, 0.0, 0.0),
        V3::new(0.0, v0 / r, 0.0),
        G,
    );
    s.run_until(5.0e-3).unwrap();
    assert!(rel(s.velocities()[0].x, v0) < 1e-3);
}
