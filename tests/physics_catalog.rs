//! The discovery catalog's mechanisms, verified in the engine like every other force law:
//! - `wall_friction`: a powder–steel override of sliding and rolling friction acts on wall
//!   contacts with exactly its own coefficients (rigid-body results on a plane), while the
//!   particles' own coefficients are different;
//! - `fines`: the fines tail's sampled number fraction below the sieve equals the analytic
//!   truncated log-normal fraction within binomial error;
//! - `rolling_resistance` is verified in tests/physics_tangential.rs ((5/7)μ_r g).

mod common;
use common::*;
use rakedem::dem::{DiameterDistribution, PairOverride, V3};
use rakedem::discrepancy::catalog::{Mechanism, fraction_below, with_fines};
use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;

const G: f64 = 9.81;

#[test]
fn rough_wall_friction_gives_the_five_sevenths_rule_with_the_walls_mu() {
    // Particles' own μ = 0.2; the wall override μ_w = 0.9. A sphere launched sliding rolls from
    // t* = 2v₀/(7μ_w g) at (5/7)v₀ (rigid-body mechanics) - with μ_w, not the particles' μ.
    let (r, v0, mu_w) = (3.0e-5, 0.05, 0.9);
    let over = PairOverride {
        friction: Some(mu_w),
        ..Default::default()
    };
    let mut s = on_plane(
        ti64(0.5, 0.2, 0.0),
        Some(over),
        r,
        V3::new(v0, 0.0, 0.0),
        V3::zeros(),
        G,
    );
    let t_star = 2.0 * v0 / (7.0 * mu_w * G);
    let t_roll = run_until_rolling(&mut s, r, v0, 3.0 * t_star);
    assert!(rel(s.velocities()[0].x, 5.0 / 7.0 * v0) < 0.005);
    let t_roll = t_roll.expect("never rolled");
    assert!(
        rel(t_roll, t_star) < 0.02,
        "rolling from {t_roll} s, expected {t_star} s (the particles' μ would give {} s)",
        2.0 * v0 / (7.0 * 0.2 * G)
    );
}

#[test]
fn rough_wall_rolling_resistance_decelerates_at_five_sevenths_mu_rw_g() {
    // Particles have no rolling resistance; the wall override has μ_rw = 0.03:
    // dv/dt = −(5/7)·μ_rw·g while the sphere rolls on that wall.
    let (r, v0, mu_rw) = (3.0e-5, 0.05, 0.03);
    let over = PairOverride {
        rolling_friction: Some(mu_rw),
        ..Default::default()
    };
    let mut s = on_plane(
        ti64(0.5, 0.5, 0.0),
        Some(over),
        r,
        V3::new(v0, 0.0, 0.0),
        V3::new(0.0, v0 / r, 0.0),
        G,
    );
    let expect = 5.0 / 7.0 * mu_rw * G;
    let decel = mid_deceleration(&mut s, v0, expect);
    assert!(
        rel(decel, expect) < 0.02,
        "deceleration {decel} vs {expect}"
    );
}

#[test]
fn fines_tail_samples_the_asked_fraction_below_the_sieve() {
    let sieve = DiameterDistribution::UniformNumber {
        min: 45e-6,
        max: 75e-6,
    };
    let n = 20_000;
    for (f, seed) in [(0.05, 1u64), (0.2, 2)] {
        let d = with_fines(&sieve, f).unwrap();
        let DiameterDistribution::Lognormal {
            median,
            sigma,
            min,
            max,
        } = d
        else {
            panic!("a fines tail is a truncated log-normal")
        };
        assert!((fraction_below(45e-6, median, sigma, min, max) - f).abs() < 1e-9);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let below = (0..n)
            .map(|_| d.sample(&mut rng))
            .inspect(|x| assert!((min..=max).contains(x)))
            .filter(|x| *x < 45e-6)
            .count();
        let got = below as f64 / n as f64;
        // Four binomial standard deviations.
        let tol = 4.0 * (f * (1.0 - f) / n as f64).sqrt();
        assert!(
            (got - f).abs() < tol,
            "fraction below the sieve {got} vs {f} ± {tol}"
        );
    }
}

#[test]
fn mechanisms_change_exactly_their_own_settings() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/rake.yaml"))
        .unwrap();
    let rakedem::scenario::AnyScenario::Rake(base) = rakedem::scenario::parse_any(&text).unwrap()
    else {
        panic!()
    };
    let mut s = (*base).clone();
    Mechanism::RollingResistance
        .apply_rake(&[0.1], &mut s)
        .unwrap();
    assert_eq!(
        (s.powder.rolling_friction, s.steel.rolling_friction),
        (0.1, 0.1)
    );
    assert_eq!(s.wall_contact, base.wall_contact);
    let mut s = (*base).clone();
    Mechanism::WallFriction.apply_rake(&[0.5], &mut s).unwrap();
    assert!((s.wall_contact.friction.unwrap() - (0.5 + 0.15)).abs() < 1e-12);
    assert!((s.wall_contact.rolling_friction.unwrap() - 0.05).abs() < 1e-12);
    assert_eq!(s.powder, base.powder);
    let mut s = (*base).clone();
    Mechanism::Fines.apply_rake(&[0.1], &mut s).unwrap();
    assert!(s.diameter.min_diameter() < 45e-6 && s.diameter.max_diameter() == 75e-6);
    assert_eq!(s.powder, base.powder);
    assert!(
        Mechanism::WallFriction
            .apply_rake(&[0.5, 0.1], &mut s)
            .is_err()
    );
    assert!(Mechanism::WallFriction.apply_rake(&[1.5], &mut s).is_err());
    assert!(Mechanism::Clumps.apply_rake(&[0.1, 0.3], &mut s).is_err());
    let mut s = (*base).clone();
    Mechanism::Clumps.apply_rake(&[0.4], &mut s).unwrap();
    let sat = s.satellites.expect("satellites set");
    assert_eq!(
        (sat.fraction, sat.ratio),
        (0.4, rakedem::discrepancy::catalog::SATELLITE_RATIO)
    );
    assert_eq!((&s.powder, &s.diameter), (&base.powder, &base.diameter));
    // Fraction 0 is the default model: no clumps at all, the same job.
    let mut s = (*base).clone();
    Mechanism::Clumps.apply_rake(&[0.0], &mut s).unwrap();
    assert_eq!(&s, &*base);
}
