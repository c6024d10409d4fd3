//! Many-body invariants: Newton's third law, bitwise determinism across thread counts, and the
//! random loose packing of poured frictional spheres.

mod common;
use common::*;
use rakedem::dem::{
    DiameterDistribution, Domain, Placement, Simulation, SimulationSpec, TimeStep, V3, Wall,
    WallShape, generate_block,
};

#[test]
fn isolated_cohesive_cluster_conserves_momentum_and_angular_momentum() {
    // Newton's third law: pair forces are equal and opposite and act along lines whose torques
    // cancel (lever arms R_i − δ/2 and R_j − δ/2 add up to the centre distance), so total linear
    // and angular momentum are constant up to round-off.
    let d = DiameterDistribution::UniformNumber {
        min: 45e-6,
        max: 75e-6,
    };
    let lo = V3::repeat(-2.0e-4);
    let block = generate_block(60, &d, lo, -lo, Placement::Random, 11).unwrap();
    let mut st = 99u64;
    let mut rnd = move || {
        st ^= st << 13;
        st ^= st >> 7;
        st ^= st << 17;
        (st >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let particles = block
        .into_iter()
        .map(|(p, r)| {
            // Converge on the centre so that the cluster forms and collides.
            let mut q = particle(0, r, p, -p * 50.0 + V3::new(rnd(), rnd(), rnd()) * 0.01);
            q.angular_velocity = V3::new(rnd(), rnd(), rnd()) * 100.0;
            q
        })
        .collect();
    let mut m = ti64(0.5, 0.5, 1.0e-3);
    m.rolling_friction = 0.05;
    let mut s = sim(spec(vec![m], particles, vec![], 2.0e-7));
    let (p0, l0) = (s.momentum(), s.angular_momentum());
    let scale_p: f64 = s
        .velocities()
        .iter()
        .zip(s.masses())
        .map(|(v, m)| v.norm() * m)
        .sum();
    let scale_l: f64 = s
        .positions()
        .iter()
        .zip(s.velocities())
        .zip(s.masses())
        .map(|((x, v), m)| x.cross(v).norm() * m)
        .sum();
    s.run_until(5.0e-3).unwrap();
    assert!(s.contact_pairs().len() > 30, "cluster did not form");
    let (p1, l1) = (s.momentum(), s.angular_momentum());
    assert!(
        (p1 - p0).norm() < 1e-12 * scale_p,
        "momentum {p0:?} -> {p1:?}"
    );
    assert!(
        (l1 - l0).norm() < 1e-10 * scale_l,
        "angular momentum {l0:?} -> {l1:?}"
    );
}

/// Particles poured into a box periodic in x and y onto a steel floor.
#[allow(clippy::too_many_arguments)]
fn pour(
    n: usize,
    diameter: DiameterDistribution,
    width: f64,
    fill_height: f64,
    placement: Placement,
    gamma: f64,
    youngs: f64,
    seed: u64,
) -> SimulationSpec {
    let mut ti = ti64(0.5, 0.5, gamma);
    ti.youngs_modulus = youngs;
    let mut steel = ti.clone();
    steel.density = 7900.0;
    steel.poisson_ratio = 0.3;
    let dmax = diameter.max_diameter();
    let block = generate_block(
        n,
        &diameter,
        V3::new(0.0, 0.0, 0.0),
        V3::new(width, width, fill_height),
        placement,
        seed,
    )
    .unwrap();
    let particles = block
        .into_iter()
        .map(|(p, r)| particle(0, r, p, V3::zeros()))
        .collect();
    let mut sp = spec(
        vec![ti, steel],
        particles,
        vec![Wall::fixed(
            WallShape::Plane {
                point: V3::zeros(),
                normal: V3::z(),
            },
            1,
        )],
        1.0,
    );
    sp.time_step = TimeStep::Auto { fraction: 0.2 };
    sp.gravity = V3::new(0.0, 0.0, -9.81);
    sp.domain = Domain {
        min: V3::new(0.0, 0.0, -dmax),
        max: V3::new(width, width, fill_height + 10.0 * dmax),
        periodic: [true, true, false],
    };
    sp
}

fn final_bytes(sim: &Simulation) -> Vec<u8> {
    let mut out = Vec::new();
    rakedem::output::write_snapshot_rows(sim, &mut out).unwrap();
    out
}

#[test]
fn cohesive_settling_is_bitwise_identical_on_one_and_two_threads() {
    let d = DiameterDistribution::UniformNumber {
        min: 45e-6,
        max: 75e-6,
    };
    let mut sp = pour(
        2000,
        d,
        1.0e-3,
        1.0e-3,
        Placement::Lattice,
        1.0e-4,
        1.0e7,
        5,
    );
    for p in &mut sp.particles {
        p.velocity = V3::new(0.0, 0.0, -0.2);
    }
    let run = |threads: usize| {
        on_threads(threads, || {
            let mut s = Simulation::new(sp.clone()).unwrap();
            s.run_while(|s| s.steps() < 10_000).unwrap();
            (final_bytes(&s), s.contact_counts())
        })
    };
    let (one, c1) = run(1);
    let (two, c2) = run(2);
    assert!(
        c1.0 > 500 && c1.1 > 50,
        "too few contacts to mean anything: {c1:?}"
    );
    assert_eq!(c1, c2);
    assert!(one == two, "final states differ between 1 and 2 threads");
}

/// Pours 2,000 monodisperse spheres (d = 100 µm, μ = 0.5) and returns the packing fraction in
/// the bulk: the slab from 3 d above the floor to 3 d below the 95th-percentile height.
fn poured_packing(gamma: f64) -> f64 {
    let d = 1.0e-4;
    // E = 1 MPa: a softer but still stiff contact (overlaps < 0.5 % of d under the bed's own
    // weight) that allows a 3× larger time step; γ = 0 packing does not depend on E.
    let sp = pour(
        2000,
        DiameterDistribution::Fixed { value: d },
        1.2e-3,
        4.0e-3,
        Placement::Random,
        gamma,
        1.0e6,
        21,
    );
    let mut s = Simulation::new(sp).unwrap();
    // Pour, then settle until the bed is at rest.
    s.run_until(0.05).unwrap();
    while s.energies().kinetic_translational > 1e-14 && s.time() < 0.2 {
        let t = s.time();
        s.run_until(t + 0.01).unwrap();
    }
    let mut z: Vec<f64> = s.positions().iter().map(|p| p.z).collect();
    let r = s.radii().to_vec();
    z.sort_by(f64::total_cmp);
    let top = z[(0.95 * z.len() as f64) as usize];
    rakedem::analysis::slab_volume_fraction(&z, &r, 3.0 * d, top - 3.0 * d, 1.2e-3 * 1.2e-3)
}

#[test]
fn poured_frictional_spheres_settle_at_random_loose_packing() {
    // Random loose packing of frictional spheres: φ ≈ 0.55–0.60 (Onoda & Liniger 1990; Silbert
    // 2010 for μ ≥ 0.5); cohesion (Bond number ≫ 1) lowers it (Yang, Zou & Yu 2000).
    let phi = poured_packing(0.0);
    eprintln!("packing fraction, gamma = 0: {phi}");
    assert!((0.55..=0.62).contains(&phi), "packing fraction {phi}");
    let phi_cohesive = poured_packing(1.0e-3);
    eprintln!("packing fraction, gamma = 1 mJ/m2: {phi_cohesive}");
    assert!(
        phi_cohesive < phi - 0.02,
        "cohesive packing {phi_cohesive} not below {phi}"
    );
}

/// A cohesive, sheared, spinning pair drifting along y: returns the relative state after `t`.
fn drifting_pair(y0: f64, periodic: bool) -> (V3, V3, V3, u64) {
    let r = 3.0e-5;
    let m = ti64(0.5, 0.5, 1.0e-3);
    let mut a = particle(0, r, V3::new(0.0, y0, 0.0), V3::new(0.0, 0.3, 0.0));
    let mut b = particle(
        0,
        r,
        V3::new(2.0 * r + 1e-9, y0, 0.0),
        V3::new(-0.01, 0.3 + 0.02, 0.0),
    );
    a.angular_velocity = V3::new(0.0, 0.0, 300.0);
    b.angular_velocity = V3::new(100.0, 0.0, -200.0);
    let mut sp = spec(vec![m], vec![a, b], vec![], 1.0e-8);
    sp.domain = Domain {
        min: V3::new(-1e-3, 0.0, -1e-3),
        max: V3::new(1e-3, if periodic { 1e-3 } else { 3e-3 }, 1e-3),
        periodic: [false, periodic, false],
    };
    let mut s = sim(sp);
    s.run_until(4.0e-3).unwrap();
    let d = s.separation(&s.positions()[1], &s.positions()[0]);
    (
        d,
        s.velocities()[1] - s.velocities()[0],
        s.angular_velocities()[1],
        s.rebuilds(),
    )
}

#[test]
fn contact_history_survives_rebuilds_and_periodic_wrap() {
    // The same cohesive, sliding, spinning contact, once drifting across the periodic y boundary
    // (1.2 mm of travel in a 1 mm box, with many neighbour rebuilds) and once far from any
    // boundary: translation invariance demands the same relative motion. A contact lost or reset
    // at a rebuild or at the wrap would break it apart (JKR) or jump its tangential force.
    let (d1, v1, w1, rebuilds) = drifting_pair(0.8e-3, true);
    let (d2, v2, w2, _) = drifting_pair(0.3e-3, false);
    assert!(rebuilds > 20, "only {rebuilds} rebuilds");
    assert!(
        (d1.norm() - 6.0e-5).abs() < 1e-6,
        "the pair separated: {d1:?}"
    );
    assert!((d1 - d2).norm() < 1e-12, "{d1:?} vs {d2:?}");
    assert!(
        (v1 - v2).norm() < 1e-9 * v2.norm().max(1e-6),
        "{v1:?} vs {v2:?}"
    );
    assert!((w1 - w2).norm() < 1e-9 * w2.norm(), "{w1:?} vs {w2:?}");
}

#[test]
fn a_blow_up_stops_with_step_time_particle_and_advice() {
    // Two spheres closing at 20 m/s with a step near the stable limit: in one step they move a
    // radius towards each other, far past the 20 % overlap threshold.
    let r = 3.0e-5;
    let m = ti64(0.5, 0.5, 0.0);
    let sp = spec(
        vec![m],
        vec![
            particle(0, r, V3::new(-r - 1e-7, 0.0, 0.0), V3::new(10.0, 0.0, 0.0)),
            particle(0, r, V3::new(r + 1e-7, 0.0, 0.0), V3::new(-10.0, 0.0, 0.0)),
        ],
        vec![],
        1.5e-6,
    );
    let mut s = sim(sp);
    let e = s.run_until(1.0e-4).unwrap_err().to_string();
    assert!(
        e.contains("blow-up at step") && e.contains("particle") && e.contains("reduce time_step"),
        "{e}"
    );
}

#[test]
fn a_particle_that_would_tunnel_through_another_is_a_blow_up() {
    // At 500 m/s a 30 µm sphere crosses its partner within one step and no overlap is ever seen;
    // moving more than half a radius in one step is reported instead.
    let r = 3.0e-5;
    let sp = spec(
        vec![ti64(0.5, 0.5, 0.0)],
        vec![
            particle(0, r, V3::new(-r - 1e-7, 0.0, 0.0), V3::new(250.0, 0.0, 0.0)),
            particle(0, r, V3::new(r + 1e-7, 0.0, 0.0), V3::new(-250.0, 0.0, 0.0)),
        ],
        vec![],
        1.5e-6,
    );
    let e = sim(sp).run_until(1.0e-4).unwrap_err().to_string();
    assert!(e.contains("moved") && e.contains("in one step"), "{e}");
}
