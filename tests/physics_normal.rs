//! Normal contact against closed-form results: Hertz contact time and energy conservation,
//! restitution from the damping law, JKR pull-off, equilibrium and break separation.

mod common;
use common::*;
use rakedem::dem::{V3, Wall, WallShape};
use std::f64::consts::PI;

/// Runs a head-on pair collision; returns (relative speed after, contact duration, KE before, KE after).
fn head_on(e: f64, gamma: f64, v: f64, dt: f64) -> (f64, f64, f64, f64) {
    let r = 3.0e-5;
    let m = ti64(e, 0.5, gamma);
    let gap = 1.0e-7;
    let mut s = sim(spec(
        vec![m],
        vec![
            particle(
                0,
                r,
                V3::new(-r - gap, 0.0, 0.0),
                V3::new(0.5 * v, 0.0, 0.0),
            ),
            particle(
                0,
                r,
                V3::new(r + gap, 0.0, 0.0),
                V3::new(-0.5 * v, 0.0, 0.0),
            ),
        ],
        vec![],
        dt,
    ));
    let ke0 = s.energies().kinetic_translational;
    let (mut steps_in_contact, mut touched) = (0u64, false);
    s.run_while(|s| {
        assert!(s.time() < 1e-3, "collision never ended");
        let (c, _) = s.contact_counts();
        if c > 0 {
            touched = true;
            steps_in_contact += 1;
        }
        c > 0 || !touched
    })
    .unwrap();
    // The closure saw the state before each step; the contact's steps are those that started in it.
    let vrel = s.velocities()[1].x - s.velocities()[0].x;
    (
        vrel / v,
        steps_in_contact as f64 * dt,
        ke0,
        s.energies().kinetic_translational,
    )
}

#[test]
fn elastic_collision_conserves_energy_and_lasts_the_hertz_time() {
    // Hertz (1882); Johnson, Contact Mechanics (1985) §11.4:
    // t_c = 2.868 (m*² / (R* E*² v))^{1/5} for impact speed v.
    let (v, dt) = (0.05, 2.0e-9);
    let (_, tc, ke0, ke1) = head_on(1.0, 0.0, v, dt);
    assert!(rel(ke1, ke0) < 1e-6, "kinetic energy {ke0} -> {ke1}");
    let m = ti64(1.0, 0.5, 0.0);
    let r = 3.0e-5;
    let m_eff = 0.5 * mass(&m, r);
    let r_eff = 0.5 * r;
    let expect = 2.868 * (m_eff * m_eff / (r_eff * e_star(&m).powi(2) * v)).powf(0.2);
    assert!(
        rel(tc, expect) < 0.01,
        "contact time {tc} vs Hertz {expect}"
    );
}

#[test]
fn restitution_is_reproduced_particle_particle() {
    for e in [0.1, 0.5, 0.9] {
        let (ratio, ..) = head_on(e, 0.0, 0.05, 5.0e-9);
        assert!(rel(ratio, e) < 0.01, "e = {e}: measured {ratio}");
    }
}

#[test]
fn restitution_is_reproduced_particle_wall_and_speed_independent() {
    for e in [0.1, 0.5, 0.9] {
        for v in [0.01, 0.5] {
            let r = 3.0e-5;
            let steel = rakedem::dem::Material {
                density: 7900.0,
                poisson_ratio: 0.3,
                ..ti64(e, 0.5, 0.0)
            };
            let wall = Wall::fixed(
                WallShape::Plane {
                    point: V3::zeros(),
                    normal: V3::z(),
                },
                1,
            );
            let mut s = sim(spec(
                vec![ti64(e, 0.5, 0.0), steel],
                vec![particle(
                    0,
                    r,
                    V3::new(0.0, 0.0, r + 1e-8),
                    V3::new(0.0, 0.0, -v),
                )],
                vec![wall],
                2.0e-9,
            ));
            let mut touched = false;
            s.run_while(|s| {
                assert!(s.time() < 1e-3);
                let (_, c) = s.contact_counts();
                touched |= c > 0;
                c > 0 || !touched
            })
            .unwrap();
            let ratio = s.velocities()[0].z / v;
            assert!(rel(ratio, e) < 0.01, "e = {e}, v = {v}: measured {ratio}");
        }
    }
}

/// Two very heavy spheres (so the imposed motion is not changed by the contact force) pulled
/// apart at constant speed from an established JKR contact. Returns (largest tensile force,
/// overlap at the last contact step, overlap at the first step without contact).
fn pull_apart(gamma: f64) -> (f64, f64, f64) {
    let r = 3.0e-5;
    // No damping (e = 1): the measured force is the elastic JKR force alone.
    let mut m = ti64(1.0, 0.5, gamma);
    m.density = 1.0e12;
    let v = 1.0e-4;
    let mut s = sim(spec(
        vec![m],
        vec![
            particle(
                0,
                r,
                V3::new(-r - 1e-9, 0.0, 0.0),
                V3::new(0.5 * v, 0.0, 0.0),
            ),
            particle(
                0,
                r,
                V3::new(r + 1e-9, 0.0, 0.0),
                V3::new(-0.5 * v, 0.0, 0.0),
            ),
        ],
        vec![],
        1.0e-8,
    ));
    let overlap =
        |s: &rakedem::dem::Simulation| 2.0 * r - (s.positions()[1] - s.positions()[0]).norm();
    // Press to an overlap of 20 nm, then reverse: the contact is established and now pulled.
    s.run_while(|s| overlap(s) < 2.0e-8).unwrap();
    s.set_velocity(0, V3::new(-0.5 * v, 0.0, 0.0));
    s.set_velocity(1, V3::new(0.5 * v, 0.0, 0.0));
    let (mut fmax, mut last_in) = (0.0f64, f64::NAN);
    s.run_while(|s| {
        assert!(s.time() < 1.0, "never separated");
        if s.contact_counts().0 == 0 {
            return false;
        }
        last_in = overlap(s);
        // Force on particle 1 along +x is tensile when negative.
        fmax = fmax.max(-s.forces()[1].x);
        true
    })
    .unwrap();
    (fmax, last_in, overlap(&s))
}

#[test]
fn jkr_pull_off_force_and_break_separation() {
    // JKR (1971): pull-off force 3πγR*; LAMMPS `jkr` breaks the contact where the force reaches
    // it, at δ_c = −(3π²γ²R*/(16E*²))^{1/3}.
    for gamma in [1.0e-4, 1.0e-3, 1.0e-2] {
        let m = ti64(0.5, 0.5, gamma);
        let r_eff = 1.5e-5;
        let (fmax, last_in, first_out) = pull_apart(gamma);
        let f_po = 3.0 * PI * gamma * r_eff;
        assert!(
            rel(fmax, f_po) < 0.01,
            "γ = {gamma}: pull-off {fmax} vs {f_po}"
        );
        let dc = -(3.0 * PI * PI * gamma * gamma * r_eff / (16.0 * e_star(&m).powi(2))).cbrt();
        // Still in contact above δ_c, separated only once below it.
        assert!(last_in >= dc, "broke early: {last_in} vs δ_c {dc}");
        assert!(
            first_out <= dc + 1e-12,
            "held past δ_c: {first_out} vs {dc}"
        );
        // ... and within one step's motion (1e-4 m/s × 1e-8 s) of it.
        assert!(last_in - dc <= 1.0e-12 * (1.0 + 1e-9), "{last_in} vs {dc}");
    }
}

#[test]
fn jkr_resting_pair_settles_at_the_equilibrium_contact_radius() {
    // JKR (1971): zero load at a₀³ = 9πγR*²/E*.
    let r = 3.0e-5;
    let gamma = 1.0e-3;
    let m = ti64(0.3, 0.5, gamma);
    let mut s = sim(spec(
        vec![m.clone()],
        vec![
            particle(0, r, V3::new(-r - 1e-9, 0.0, 0.0), V3::new(1e-4, 0.0, 0.0)),
            particle(0, r, V3::new(r + 1e-9, 0.0, 0.0), V3::new(-1e-4, 0.0, 0.0)),
        ],
        vec![],
        5.0e-8,
    ));
    s.run_until(2.0e-3).unwrap();
    let delta = 2.0 * r - (s.positions()[1] - s.positions()[0]).norm();
    let r_eff = 0.5 * r;
    let a = rakedem::dem::contact::jkr_contact_radius(delta, r_eff, gamma, e_star(&m));
    let a0 = (9.0 * PI * gamma * r_eff * r_eff / e_star(&m)).cbrt();
    assert!(
        rel(a.powi(3), a0.powi(3)) < 0.01,
        "a³ = {} vs a₀³ = {}",
        a.powi(3),
        a0.powi(3)
    );
    assert!(s.velocities()[0].norm() < 1e-7, "not at rest");
}
