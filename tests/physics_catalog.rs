//! The discovery catalog's mechanisms, verified in the engine like every other force law:
//! - `wall_friction`: a powder–steel override of sliding and rolling friction acts on wall
//!   contacts with exactly its own coefficients (rigid-body results on a plane), while the
//!   particles' own coefficients are different;
//! - `fines`: the fines tail's sampled number fraction below the sieve equals the analytic
//!   truncated log-normal fraction within binomial error;
//! - `modulus`: the powder's Young's modulus alone is scaled, and the time step follows it
//!   (Rayleigh time ∝ E^{-1/2}); with the engine's JKR law the zero-load contact radius of a
//!   stiffer powder shrinks as E*^{-1/3} at the same pull-off force 3πγR*, and a sphere left
//!   on a steel plate, or on another sphere, settles at the zero-load overlap of the mixed E*;
//! - `rolling_resistance` is verified in tests/physics_tangential.rs ((5/7)μ_r g).

mod common;
use common::*;
use rakedem::dem::contact::{normal_elastic, pulloff_overlap};
use rakedem::dem::{DiameterDistribution, Material, PairOverride, PairParams, TimeStep, V3};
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
    // Above the range explored first, up to the limit a widened search reaches (2), and no
    // further.
    assert!(Mechanism::WallFriction.apply_rake(&[1.5], &mut s).is_ok());
    assert!(Mechanism::WallFriction.apply_rake(&[2.5], &mut s).is_err());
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

/// The examples' raking and angle-of-repose jobs.
fn example_jobs() -> (rakedem::scenario::RakeSpec, rakedem::scenario::DropSpec) {
    use rakedem::scenario::{AnyScenario, parse_any};
    let read = |f: &str| {
        std::fs::read_to_string(format!("{}/examples/{f}", env!("CARGO_MANIFEST_DIR"))).unwrap()
    };
    let (AnyScenario::Rake(rake), AnyScenario::Drop(drop)) = (
        parse_any(&read("rake.yaml")).unwrap(),
        parse_any(&read("drop.yaml")).unwrap(),
    ) else {
        panic!("rake.yaml is a raking job, drop.yaml an angle-of-repose job")
    };
    (*rake, *drop)
}

/// The powder and steel of the example raking job with the `modulus` mechanism at θ.
fn stiffened(theta: f64) -> (Material, Material) {
    let (mut rake, _) = example_jobs();
    Mechanism::Modulus.apply_rake(&[theta], &mut rake).unwrap();
    (rake.powder, rake.steel)
}

/// The contact parameters of two materials (α plays no part here).
fn pair(a: &Material, b: &Material) -> PairParams {
    PairParams::mix(a, b, None, |e| e)
}

/// The overlap [m] at which the engine's JKR force vanishes (zero external load), by bisection
/// on the stable branch between touching (δ = 0, F = −(8/3)πγR* < 0) and a compressed state.
fn zero_load_overlap(p: &PairParams, r_eff: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 0.1 * r_eff);
    assert!(normal_elastic(lo, r_eff, p).0 < 0.0 && normal_elastic(hi, r_eff, p).0 > 0.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if normal_elastic(mid, r_eff, p).0 < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn modulus_scales_the_powders_youngs_modulus_alone_and_the_step_follows() {
    let (rake, drop) = example_jobs();
    for theta in [0.0, 1.0, 2.0] {
        let factor = [1.0, 2.0, 4.0][theta as usize];
        let mut r = rake.clone();
        Mechanism::Modulus.apply_rake(&[theta], &mut r).unwrap();
        let mut d = drop.clone();
        Mechanism::Modulus.apply_drop(&[theta], &mut d).unwrap();
        // A power of two times E is exact: the powder's modulus is exactly × 2^θ, and nothing
        // else changes, steel's modulus included.
        let powder = |m: &Material| Material {
            youngs_modulus: factor * m.youngs_modulus,
            ..m.clone()
        };
        let want_rake = rakedem::scenario::RakeSpec {
            powder: powder(&rake.powder),
            ..rake.clone()
        };
        let want_drop = rakedem::scenario::DropSpec {
            powder: powder(&drop.powder),
            ..drop.clone()
        };
        assert_eq!(r, want_rake, "θ = {theta}");
        assert_eq!(d, want_drop, "θ = {theta}");
        assert_eq!(r.steel.youngs_modulus, rake.steel.youngs_modulus);
    }
    assert!(
        Mechanism::Modulus
            .apply_rake(&[2.5], &mut rake.clone())
            .is_err()
    );
    assert!(
        Mechanism::Modulus
            .apply_rake(&[-1.0], &mut rake.clone())
            .is_err()
    );
    assert!(
        Mechanism::Modulus
            .apply_rake(&[1.0, 1.0], &mut rake.clone())
            .is_err()
    );
    // The step is a fraction of the particles' Rayleigh time πR·√(ρ/G)/(0.1631ν + 0.8766),
    // G ∝ E: × 4 on E halves it (to the rounding of a square root).
    let dt = |theta: f64| {
        let mut r = rake.clone();
        Mechanism::Modulus.apply_rake(&[theta], &mut r).unwrap();
        let spec = r.simulation_spec().unwrap();
        assert!(matches!(spec.time_step, TimeStep::Auto { .. }));
        sim(spec).dt()
    };
    let (dt1, dt4) = (dt(0.0), dt(2.0));
    assert!(
        rel(dt4, 0.5 * dt1) < 1e-12,
        "step {dt4} s at × 4 vs {dt1} s"
    );
}

#[test]
fn a_stiffer_powder_shrinks_jkr_contacts_as_e_to_the_minus_one_third_at_the_same_pull_off() {
    // Two 60 µm spheres (R* = 15 µm) and one on the steel plate (R* = 30 µm) at zero external
    // load, with the engine's JKR law at E × 1 and × 4. Between particles E* is × 4 exactly;
    // against steel, whose modulus is unchanged, E* rises only by the powder's share of
    // Eq. (2).
    let r = 3.0e-5;
    let (soft, steel) = stiffened(0.0);
    let (stiff, steel4) = stiffened(2.0);
    assert_eq!(steel, steel4);
    let gamma = soft.surface_energy;
    // Tolerance: the contact radius solve stops once sqrt(a) moves by less than 1e-7
    // relative, so a is within 2e-7 (no credit taken for Newton's quadratic convergence) and a
    // ratio of two within 4e-7. The pull-off force is stationary in a, so it is within the same.
    let tol = 4e-7;
    let cases = [
        (
            "sphere–sphere",
            0.5 * r,
            pair(&soft, &soft),
            pair(&stiff, &stiff),
            4.0,
        ),
        (
            "sphere–steel",
            r,
            pair(&soft, &steel),
            pair(&stiff, &steel),
            e_star2(&stiff, &steel) / e_star2(&soft, &steel),
        ),
    ];
    for (what, r_eff, p1, p4, e_ratio) in cases {
        assert!(
            rel(p4.e_eff / p1.e_eff, e_ratio) < 1e-12,
            "{what}: E* × {e_ratio}"
        );
        let a = |p: &PairParams| normal_elastic(zero_load_overlap(p, r_eff), r_eff, p).1;
        let (a1, a4) = (a(&p1), a(&p4));
        // JKR at zero load: a₀³ = 9πγR*²/E* (γ the surface energy, work of adhesion 2γ).
        let a0 = (9.0 * std::f64::consts::PI * gamma * r_eff * r_eff / p1.e_eff).cbrt();
        assert!(rel(a1, a0) < 2e-7, "{what}: a₀ = {a1} m vs {a0} m");
        assert!(
            rel(a4 / a1, e_ratio.powf(-1.0 / 3.0)) < tol,
            "{what}: a₀ × {} at E* × {e_ratio}, expected × {}",
            a4 / a1,
            e_ratio.powf(-1.0 / 3.0)
        );
        // The pull-off force: the least force over the stable branch, reached at the overlap δ_c
        // where the engine breaks the contact, −3πγR* whatever the modulus.
        let f_c = -3.0 * std::f64::consts::PI * gamma * r_eff;
        for p in [&p1, &p4] {
            let dc = pulloff_overlap(p, r_eff);
            let f_pull = normal_elastic(dc, r_eff, p).0;
            assert!(
                rel(f_pull, f_c) < tol,
                "{what}: pull-off {f_pull} N vs {f_c} N"
            );
            let d0 = zero_load_overlap(p, r_eff);
            for k in 1..=1000 {
                let d = dc + (d0 - dc) * k as f64 / 1000.0;
                assert!(normal_elastic(d, r_eff, p).0 > f_pull * (1.0 + tol));
            }
        }
        // The pull-off overlap shrinks as E*^{-2/3} (to the rounding of a cube root).
        assert!(
            rel(
                pulloff_overlap(&p4, r_eff) / pulloff_overlap(&p1, r_eff),
                e_ratio.powf(-2.0 / 3.0)
            ) < 1e-12
        );
    }
}

#[test]
fn a_stiffer_powder_settles_at_the_zero_load_overlap_of_the_mixed_modulus() {
    // Gravity off: a 60 µm sphere left at half its zero-load overlap on the steel plate, and two
    // such spheres on each other, are pulled in by adhesion, ring and come to rest where the JKR
    // force vanishes: δ₀ = a₀²/(3R*), a₀³ = 9πγR*²/E*, with E* of Eq. (2) from the
    // mechanism's materials (the powder's E × 4, steel's unchanged).
    let r = 3.0e-5;
    for theta in [0.0, 2.0] {
        let (powder, steel) = stiffened(theta);
        let gamma = powder.surface_energy;
        let m = mass(&powder, r);
        for wall in [true, false] {
            let (r_eff, e_eff, m_eff) = if wall {
                (r, e_star2(&powder, &steel), m)
            } else {
                (0.5 * r, e_star(&powder), 0.5 * m)
            };
            let a0 = (9.0 * std::f64::consts::PI * gamma * r_eff * r_eff / e_eff).cbrt();
            let d0 = a0 * a0 / (3.0 * r_eff);
            let (particles, walls) = if wall {
                let plate = rakedem::dem::Wall::fixed(
                    rakedem::dem::WallShape::Plane {
                        point: V3::zeros(),
                        normal: V3::z(),
                    },
                    1,
                );
                let p = particle(0, r, V3::new(0.0, 0.0, r - 0.5 * d0), V3::zeros());
                (vec![p], vec![plate])
            } else {
                let x = r - 0.25 * d0;
                let p = |x: f64| particle(0, r, V3::new(x, 0.0, 0.0), V3::zeros());
                (vec![p(-x), p(x)], vec![])
            };
            let mut sp = spec(vec![powder.clone(), steel.clone()], particles, walls, 1.0);
            sp.time_step = TimeStep::Auto {
                fraction: rakedem::dem::simulation::AUTO_RAYLEIGH_FRACTION,
            };
            sp.allow_initial_overlap = true;
            let mut s = sim(sp);
            // 50 periods of the small oscillation about δ₀ (stiffness dF/dδ = (6/5)E*a₀ there).
            let period = 2.0 * std::f64::consts::PI * (m_eff / (1.2 * e_eff * a0)).sqrt();
            s.run_until(50.0 * period).unwrap();
            let x = s.positions();
            let delta = if wall {
                r - x[0].z
            } else {
                2.0 * r - (x[1] - x[0]).norm()
            };
            // Tolerance: the engine's contact radius is within 2e-7 relative of the root (its
            // stop rule), which moves the zero of F by a·(dδ/da)·2e-7 = 5δ₀·2e-7 = 1e-6 δ₀; the
            // ringing left after 50 periods at any damping ratio above 0.1 is below
            // exp(−2π·0.1·50) ≈ 3e-14 of the initial δ₀/2 (e = 0.5 is α ≈ 0.48, and
            // ζ = (α/2)·√(k_n/k₀) = (α/2)·√(10/9) ≈ 0.25 about δ₀). Twice the sum.
            let what = if wall { "on steel" } else { "on a sphere" };
            assert!(
                rel(delta, d0) < 2e-6,
                "θ = {theta}, {what}: settled at δ = {delta} m, JKR zero load δ₀ = {d0} m"
            );
        }
    }
}
