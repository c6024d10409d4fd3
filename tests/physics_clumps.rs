//! Rigid clumps (the `clumps` mechanism: satellites on powder particles), against rigid-body
//! mechanics with analytic answers. Each test names its source.

mod common;

use common::*;
use rakedem::dem::{
    DiameterDistribution, Placement, Satellites, Simulation, SimulationSpec, V3, Wall, WallShape,
    generate_clumped_block,
};

fn sieve_45_75() -> DiameterDistribution {
    DiameterDistribution::UniformNumber {
        min: 45e-6,
        max: 75e-6,
    }
}

fn floor() -> Wall {
    Wall::fixed(
        WallShape::Plane {
            point: V3::zeros(),
            normal: V3::z(),
        },
        1,
    )
}

fn steel(sphere: &rakedem::dem::Material) -> rakedem::dem::Material {
    rakedem::dem::Material {
        density: 7900.0,
        poisson_ratio: 0.3,
        ..sphere.clone()
    }
}

/// Two equal spheres of radius r, centres `arm` either side of `centre`, as one clump.
fn dumbbell(
    mat: rakedem::dem::Material,
    r: f64,
    centre: V3,
    arm: V3,
    v: V3,
    walls: Vec<Wall>,
    dt: f64,
) -> SimulationSpec {
    let st = steel(&mat);
    let mut sp = spec(
        vec![mat, st],
        vec![
            particle(0, r, centre - arm, v),
            particle(0, r, centre + arm, v),
        ],
        walls,
        dt,
    );
    sp.clumps = vec![vec![0, 1]];
    sp
}

/// A dumbbell standing on end hits a plane: the contact point lies on the axis through the
/// centre of mass, so the impact is a central one of the whole body. Newton's restitution law
/// for a rigid body with the clump's mass as the contact's effective mass: rebound at e·v,
/// within 1 % (the engine's restitution tolerance for spheres), and no spin.
#[test]
fn an_end_on_dumbbell_rebounds_with_the_restitution_and_does_not_spin() {
    for e in [0.3, 0.5, 0.9] {
        let (r, v) = (3.0e-5, 0.2);
        let arm = V3::new(0.0, 0.0, 0.7 * r);
        let centre = V3::new(0.0, 0.0, r + arm.z + 1e-8);
        let mut s = sim(dumbbell(
            ti64(e, 0.5, 0.0),
            r,
            centre,
            arm,
            V3::new(0.0, 0.0, -v),
            vec![floor()],
            2.0e-9,
        ));
        // The members overlap (centres 1.4 r apart) but never form a contact.
        assert_eq!(s.contact_counts().0, 0);
        let mut touched = false;
        s.run_while(|s| {
            assert!(s.time() < 1e-3);
            let (pairs, walls) = s.contact_counts();
            assert_eq!(pairs, 0, "members of one clump interacted");
            touched |= walls > 0;
            walls > 0 || !touched
        })
        .unwrap();
        for i in 0..2 {
            let ratio = s.velocities()[i].z / v;
            assert!(
                rel(ratio, e) < 0.01,
                "e = {e}: member {i} rebounds at {ratio}"
            );
            assert!(s.angular_velocities()[i].norm() * r < 1e-9 * v);
        }
    }
}

/// A dumbbell lying across its direction of travel (axis y) slides on a plane with friction μ.
/// Its inertia about the axis is Σ (2/5) m r², exactly a sphere's (2/5) M r², and the axis
/// passes through both contact points' spheres' centres, so the sphere's result holds for the
/// body: it rolls at 5/7 v₀ after t = 2v₀/(7μg) (the 5/7 rule; e.g. Hall & Wei 1994). Tolerances
/// as for the single sphere in physics_tangential.rs: 0.5 % and 2 %.
#[test]
fn a_sliding_dumbbell_rolls_at_five_sevenths_of_its_speed() {
    let (r, v0, mu, g) = (3.0e-5, 0.05, 0.3, 9.81);
    let mat = ti64(0.5, mu, 0.0);
    let m = mass(&mat, r);
    // Each sphere carries its own weight: Hertz static overlap for m g.
    let delta = (3.0 * m * g / (4.0 * e_star2(&mat, &steel(&mat)) * r.sqrt())).powf(2.0 / 3.0);
    let arm = V3::new(0.0, 1.2 * r, 0.0);
    let mut sp = dumbbell(
        mat,
        r,
        V3::new(0.0, 0.0, r - delta),
        arm,
        V3::new(v0, 0.0, 0.0),
        vec![floor()],
        2.0e-7,
    );
    sp.gravity = V3::new(0.0, 0.0, -g);
    let mut s = sim(sp);
    let t_expect = 2.0 * v0 / (7.0 * mu * g);
    let t_roll = run_until_rolling(&mut s, r, v0, 2.0 * t_expect).expect("never rolled");
    let v = s.velocities()[0].x;
    assert!(
        rel(v, 5.0 / 7.0 * v0) < 0.005,
        "v = {v}, 5/7 v0 = {}",
        5.0 / 7.0 * v0
    );
    assert!(
        rel(t_roll, t_expect) < 0.02,
        "t = {t_roll}, expected {t_expect}"
    );
    // The axis stays along y: no yaw or tilt from the symmetric contacts.
    let axis = s.positions()[1] - s.positions()[0];
    assert!((axis.normalize() - V3::y()).norm() < 1e-6, "axis {axis:?}");
}

/// A torque-free symmetric top (a dumbbell: I₁ = I₂ = Σ(2/5)mr² + 2ma², I₃ = Σ(2/5)mr²) spun
/// about a direction off its axis: L is constant, and the axis precesses about L at
/// Ω = |L|/I₁ (Landau & Lifshitz, Mechanics §33). Measured over two turns of the axis, within
/// 0.1 %; kinetic energy conserved to 1e-6 (the midpoint rotation is second order).
#[test]
fn a_free_symmetric_top_precesses_at_l_over_i1() {
    let (r, a) = (3.0e-5, 0.9 * 3.0e-5);
    let mat = ti64(0.5, 0.5, 0.0);
    let m = mass(&mat, r);
    let (i_axis, i_perp) = (
        2.0 * 0.4 * m * r * r,
        2.0 * 0.4 * m * r * r + 2.0 * m * a * a,
    );
    // Axis along x at the start; ω = (ω_a, 0, ω_p).
    let (w_a, w_p) = (300.0, 120.0);
    let arm = V3::new(a, 0.0, 0.0);
    let mut sp = dumbbell(mat, r, V3::zeros(), arm, V3::zeros(), vec![], 1.0e-6);
    for (k, p) in sp.particles.iter_mut().enumerate() {
        let w = V3::new(w_a, 0.0, w_p);
        let x = if k == 0 { -arm } else { arm };
        p.velocity = w.cross(&x);
        p.angular_velocity = w;
    }
    let mut s = sim(sp);
    let l0 = s.angular_momentum();
    let l_expect = V3::new(i_axis * w_a, 0.0, i_perp * w_p);
    assert!(
        (l0 - l_expect).norm() < 1e-9 * l_expect.norm(),
        "{l0:?} vs {l_expect:?}"
    );
    let e0 = s.energies().kinetic_translational + s.energies().kinetic_rotational;
    let omega_expect = l0.norm() / i_perp;
    let lhat = l0.normalize();
    // Accumulated angle of the axis' component perpendicular to L.
    let perp = |s: &Simulation| {
        let n = s.positions()[1] - s.positions()[0];
        (n - lhat * n.dot(&lhat)).normalize()
    };
    let mut last = perp(&s);
    let mut angle = 0.0;
    let t_end = 2.0 * 2.0 * std::f64::consts::PI / omega_expect;
    s.run_while(|s| {
        let now = perp(s);
        angle += last.cross(&now).dot(&lhat).atan2(last.dot(&now));
        last = now;
        s.time() < t_end
    })
    .unwrap();
    let rate = angle / s.time();
    assert!(
        rel(rate, omega_expect) < 1e-3,
        "Ω = {rate}, |L|/I₁ = {omega_expect}"
    );
    let l1 = s.angular_momentum();
    assert!(
        (l1 - l0).norm() < 1e-9 * l0.norm(),
        "L drifted: {l0:?} → {l1:?}"
    );
    let e1 = s.energies().kinetic_translational + s.energies().kinetic_rotational;
    assert!(rel(e1, e0) < 1e-6, "energy {e0} → {e1}");
}

/// A host with a satellite dropped on a plane tips over and comes to rest on both spheres. At
/// rest the vertical loads follow the lever rule about the centre of mass, N_h = Mg (x_s − x_c)/
/// (x_s − x_h) and N_s = Mg − N_h (friction at the two contacts acts in the plane z = 0 and
/// cancels in the torque balance). Each load is read back from its sphere's Hertz overlap,
/// N = (4/3) E* √r δ^{3/2}; they agree within 2 % (1 % on δ gives 1.5 % on N).
#[test]
fn a_clump_at_rest_on_a_plane_shares_its_weight_by_the_lever_rule() {
    let (r, g) = (3.0e-5, 9.81);
    let mat = ti64(0.2, 0.5, 0.0);
    let st = steel(&mat);
    let es = e_star2(&mat, &st);
    let sat = 0.5 * r;
    let dir = V3::new(0.8, 0.0, -0.6);
    let host = V3::new(0.0, 0.0, 1.2 * r);
    let mut sp = spec(
        vec![mat.clone(), st],
        vec![
            particle(0, r, host, V3::zeros()),
            particle(0, sat, host + dir * r, V3::zeros()),
        ],
        vec![floor()],
        2.0e-7,
    );
    sp.gravity = V3::new(0.0, 0.0, -g);
    sp.clumps = vec![vec![0, 1]];
    let mut s = sim(sp);
    s.run_until(0.03).unwrap();
    let speed = s.velocities()[0].norm() + s.velocities()[1].norm();
    assert!(speed < 1e-5, "still moving at {speed} m/s");
    assert_eq!(s.contact_counts(), (0, 2), "not resting on both spheres");
    let (m_h, m_s) = (mass(&mat, r), mass(&mat, sat));
    let m = m_h + m_s;
    let (ph, ps) = (s.positions()[0], s.positions()[1]);
    let x_c = (m_h * ph.x + m_s * ps.x) / m;
    let n_h = m * g * (ps.x - x_c) / (ps.x - ph.x);
    let n_s = m * g - n_h;
    let hertz = |rad: f64, z: f64| 4.0 / 3.0 * es * rad.sqrt() * (rad - z).powf(1.5);
    let (h_h, h_s) = (hertz(r, ph.z), hertz(sat, ps.z));
    assert!(
        rel(h_h, n_h) < 0.02,
        "host: Hertz {h_h} N, lever rule {n_h} N"
    );
    assert!(
        rel(h_s, n_s) < 0.02,
        "satellite: Hertz {h_s} N, lever rule {n_s} N"
    );
    let net = s.forces()[0] + s.forces()[1];
    assert!(net.norm() < 1e-3 * m * g, "net force {net:?}");
}

/// Satellites as generated: each carries a fraction f of the hosts within 4 binomial σ, sits on
/// its host's surface with radius ratio × host radius, and no two clumps overlap.
#[test]
fn generated_satellites_sit_on_their_hosts_and_clumps_do_not_overlap() {
    let d = sieve_45_75();
    let sat = Satellites {
        fraction: 0.3,
        ratio: 0.5,
    };
    let n = 2000;
    let (hi, lo) = (V3::new(3e-3, 2e-3, 2e-3), V3::zeros());
    let (spheres, clumps) =
        generate_clumped_block(n, &d, lo, hi, Placement::Lattice, 4, Some(&sat)).unwrap();
    let sigma = (n as f64 * sat.fraction * (1.0 - sat.fraction)).sqrt();
    assert!((clumps.len() as f64 - n as f64 * sat.fraction).abs() < 4.0 * sigma);
    assert_eq!(spheres.len(), n + clumps.len());
    for c in &clumps {
        let ((h, rh), (p, rs)) = (spheres[c[0]], spheres[c[1]]);
        assert!(rel((p - h).norm(), rh) < 1e-12 && rel(rs, sat.ratio * rh) < 1e-12);
    }
    // Hosts do not move with satellites on: the same as a plain block with the same reach.
    let plain = generate_clumped_block(
        n,
        &d,
        lo,
        hi,
        Placement::Lattice,
        4,
        Some(&Satellites {
            fraction: 0.0,
            ..sat
        }),
    )
    .unwrap();
    assert!(plain.1.is_empty() && plain.0[..] == spheres[..n]);
    // No sphere of one clump overlaps a sphere of another (or a free sphere).
    let owner: Vec<usize> = {
        let mut o: Vec<usize> = (0..spheres.len()).collect();
        for c in &clumps {
            o[c[1]] = c[0];
        }
        o
    };
    for i in 0..spheres.len() {
        for j in 0..i {
            if owner[i] != owner[j] {
                let (a, b) = (spheres[i], spheres[j]);
                assert!((a.0 - b.0).norm() >= a.1 + b.1, "{i} and {j} overlap");
            }
        }
    }
}

/// A cohesive bed with satellites settling: the same bytes on one and two threads (the body
/// sums run in member order, outside the parallel loops).
#[test]
fn clumped_settling_is_bitwise_identical_on_one_and_two_threads() {
    let d = sieve_45_75();
    let sat = Satellites {
        fraction: 0.4,
        ratio: 0.5,
    };
    let (spheres, clumps) = generate_clumped_block(
        300,
        &d,
        V3::new(-4e-4, -4e-4, 1e-4),
        V3::new(4e-4, 4e-4, 1.6e-3),
        Placement::Lattice,
        7,
        Some(&sat),
    )
    .unwrap();
    let mat = ti64(0.5, 0.5, 1.0e-4);
    let mut sp = spec(
        vec![mat.clone(), steel(&mat)],
        spheres
            .iter()
            .map(|(p, r)| particle(0, *r, *p, V3::new(0.0, 0.0, -0.2)))
            .collect(),
        vec![floor()],
        2.0e-7,
    );
    sp.gravity = V3::new(0.0, 0.0, -9.81);
    sp.domain.periodic = [true, true, false];
    sp.domain.min = V3::new(-4e-4, -4e-4, -1e-4);
    sp.domain.max = V3::new(4e-4, 4e-4, 2e-3);
    sp.clumps = clumps;
    let run = |threads: usize| {
        on_threads(threads, || {
            let mut s = sim(sp.clone());
            s.run_until(8.0e-3).unwrap();
            let mut bytes = Vec::new();
            for i in 0..s.len() {
                for x in s.positions()[i].iter().chain(s.velocities()[i].iter()) {
                    bytes.extend(x.to_le_bytes());
                }
            }
            (bytes, s.contact_counts())
        })
    };
    let (one, c1) = run(1);
    let (two, c2) = run(2);
    // The comparison means something only if the bed has formed many contacts by then.
    assert!(
        c1.0 > 50 && c1.1 > 50,
        "the bed did not form contacts: {c1:?}"
    );
    assert!(
        one == two && c1 == c2,
        "final states differ between 1 and 2 threads"
    );
}

/// Impossible clumps are input errors that say what is wrong.
#[test]
fn bad_clumps_are_refused_with_the_reason() {
    let mat = ti64(0.5, 0.5, 0.0);
    let base = dumbbell(
        mat,
        3.0e-5,
        V3::new(0.0, 0.0, 1e-4),
        V3::new(2e-5, 0.0, 0.0),
        V3::zeros(),
        vec![],
        1.0e-7,
    );
    for (clumps, expect) in [
        (vec![vec![0]], "needs at least two"),
        (vec![vec![0, 5]], "index 5 undefined"),
        (vec![vec![0, 1], vec![1, 0]], "already belongs to clump 0"),
    ] {
        let mut sp = base.clone();
        sp.clumps = clumps;
        let e = Simulation::new(sp).err().expect("accepted").to_string();
        assert!(e.contains(expect), "`{e}` lacks `{expect}`");
    }
    // Without the clump the two overlapping spheres are an input error, as always.
    let mut sp = base;
    sp.clumps.clear();
    assert!(
        Simulation::new(sp)
            .err()
            .unwrap()
            .to_string()
            .contains("overlap at the start")
    );
}
