//! Cross-check with LAMMPS 29Sep2021 (`pair_style granular`, the paper's engine): the same small
//! scenarios in both codes, final velocities and spins within 1 %. Runs when `lmp` is on the
//! PATH; `.ci/run` installs it and sets RAKEDEM_REQUIRE_LAMMPS=1, so in CI a missing `lmp` fails.
//! Where LAMMPS needs input corrections (its damping polynomial, wall modulus and wall Mindlin
//! stiffness), the decks in tests/lammps/ apply them: see docs/lammps.md.

mod common;
use common::*;
use rakedem::dem::restitution::{alpha_for_restitution, tsuji_input_for_alpha};
use rakedem::dem::{V3, Wall, WallShape};
use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

/// Runs a deck and returns its `RESULT name v1 v2 ...` lines.
fn run_lmp(deck: &str, vars: &[(&str, String)]) -> HashMap<String, Vec<f64>> {
    let dir = tempfile::tempdir().unwrap();
    let deck = Path::new(env!("CARGO_MANIFEST_DIR")).join(deck);
    let mut cmd = Command::new("lmp");
    cmd.current_dir(dir.path())
        .arg("-in")
        .arg(&deck)
        .args(["-log", "none"]);
    for (k, v) in vars {
        cmd.arg("-var").arg(k).arg(v);
    }
    let out = cmd.output().expect("running lmp");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && !text.contains("ERROR"),
        "lmp failed:\n{text}"
    );
    text.lines()
        .filter_map(|l| l.strip_prefix("RESULT "))
        .map(|l| {
            let mut w = l.split_whitespace();
            let key = w.next().unwrap().to_string();
            (key, w.filter_map(|x| x.parse().ok()).collect())
        })
        .collect()
}

fn close(ours: V3, theirs: &[f64], what: &str) {
    let t = V3::new(theirs[0], theirs[1], theirs[2]);
    let err = (ours - t).norm() / t.norm();
    assert!(
        err < 0.01,
        "{what}: rakedem {ours:?} vs LAMMPS {t:?} (relative difference {err:.2e})"
    );
    eprintln!("{what}: relative difference {err:.2e}");
}

/// The restitution to hand LAMMPS' `damping tsuji` so it damps with our exact α(e = 0.5).
fn lammps_e_in() -> f64 {
    tsuji_input_for_alpha(alpha_for_restitution(0.5))
}

#[test]
fn oblique_cohesive_collision_of_unequal_spheres_matches_lammps() {
    if !lmp_available() {
        return;
    }
    let (r1, r2, v, theta, gap0) = (30e-6, 45e-6, 0.05, 35f64.to_radians(), 0.5e-6);
    let e_in = lammps_e_in();
    let res = run_lmp(
        "tests/lammps/oblique_pair.in",
        &[("tsuji_fix", "0".into()), ("e", format!("{e_in:e}"))],
    );
    let m = ti64(0.5, 0.5, 1.0e-4);
    let (m1, m2) = (mass(&m, r1), mass(&m, r2));
    let rsum = r1 + r2;
    let mut a = particle(0, r1, V3::zeros(), V3::new(v * m2 / (m1 + m2), 0.0, 0.0));
    a.angular_velocity = V3::new(300.0, 0.0, 1500.0);
    let b = particle(
        0,
        r2,
        V3::new(rsum * theta.cos() + gap0, rsum * theta.sin(), 0.0),
        V3::new(-v * m1 / (m1 + m2), 0.0, 0.0),
    );
    let mut s = sim(spec(vec![m], vec![a, b], vec![], 5e-9));
    s.run_while(|s| s.steps() < 10_000).unwrap();
    assert_eq!(s.contact_counts().0, 0, "the pair should have separated");
    close(s.velocities()[0], &res["v1"], "velocity of sphere 1");
    close(s.velocities()[1], &res["v2"], "velocity of sphere 2");
    close(s.angular_velocities()[0], &res["w1"], "spin of sphere 1");
    close(s.angular_velocities()[1], &res["w2"], "spin of sphere 2");
}

#[test]
fn spinning_sphere_plane_impact_matches_lammps() {
    if !lmp_available() {
        return;
    }
    // LAMMPS' side: the plane is a sphere 1000× larger and practically immovable, through its
    // pair style (its `fix wall/gran` disagrees with its own pair style in 29Sep2021 and cannot
    // do JKR: docs/lammps.md, Q4 and Q10). rakedem's side: a true plane wall of the same
    // material. R* differs by 0.1 % between the two set-ups, well inside the 1 % tolerance.
    let e_in = lammps_e_in();
    let gamma = 1.0e-4;
    let res = run_lmp(
        "tests/lammps/sphere_plane_pair.in",
        &[("e", format!("{e_in:e}")), ("gamma", format!("{gamma:e}"))],
    );
    let m = ti64(0.5, 0.5, gamma);
    let mut p = particle(
        0,
        30e-6,
        V3::new(0.0, 0.0, 30.1e-6),
        V3::new(0.03, 0.01, -0.05),
    );
    p.angular_velocity = V3::new(200.0, -500.0, 800.0);
    let wall = Wall::fixed(
        WallShape::Plane {
            point: V3::zeros(),
            normal: V3::z(),
        },
        1,
    );
    let mut s = sim(spec(vec![m.clone(), m], vec![p], vec![wall], 5e-9));
    s.run_while(|s| s.steps() < 10_000).unwrap();
    assert_eq!(
        s.contact_counts().1,
        0,
        "the sphere should have left the wall"
    );
    close(s.velocities()[0], &res["v1"], "velocity");
    close(s.angular_velocities()[0], &res["w1"], "spin");
}
