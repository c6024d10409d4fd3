//! A sphere wedged between the platform, an end wall and an advancing blade is a jam: a rigid
//! blade compresses it until the overlap guard stops the run, a blade on a compliant mount lifts
//! over it by about (d − gap) and comes back down, and the run reports the jam. A simulation
//! continued from a checkpoint (engine state encoded, decoded and restored) takes bitwise the
//! steps of one never interrupted, for any thread count — in the middle of a jam, with clumps
//! and with rolling history.

mod common;

use common::ti64;
use rakedem::dem::{
    self, ContactModel, DiameterDistribution, Domain, EngineError, Material, Mount, ParticleInit,
    Placement, Satellites, Simulation, SimulationSpec, TimeStep, V3, Wall, WallShape,
};
use rakedem::scenario::rake::BladeMount;

const R: f64 = 30e-6;
const GAP: f64 = 40e-6;
const SPEED: f64 = 0.04;

fn steel() -> Material {
    Material {
        density: 7900.0,
        poisson_ratio: 0.3,
        ..ti64(0.5, 0.5, 0.0)
    }
}

/// One sphere on the platform against a fixed end wall, a blade 40 µm above the platform
/// coming at it at 40 mm/s.
fn wedge(mount: Option<Mount>) -> SimulationSpec {
    let x_p = 1.0e-3;
    let mut blade = Wall::fixed(
        WallShape::Blade {
            front: x_p - R - 20e-6,
            base: 0.0,
            gap: GAP,
            thickness: 2e-4,
            height: 1e-3,
            edge_radius: 1e-4,
        },
        1,
    );
    blade.velocity = V3::new(SPEED, 0.0, 0.0);
    blade.mount = mount;
    SimulationSpec {
        materials: vec![ti64(0.5, 0.5, 0.0), steel()],
        overrides: vec![],
        contact: ContactModel::default(),
        gravity: V3::new(0.0, 0.0, -9.81),
        domain: Domain {
            min: V3::new(0.0, -1e-3, -1e-4),
            max: V3::new(2e-3, 1e-3, 2e-3),
            periodic: [false; 3],
        },
        particles: vec![ParticleInit {
            material: 0,
            radius: R,
            position: V3::new(x_p, 0.0, R),
            velocity: V3::zeros(),
            angular_velocity: V3::zeros(),
        }],
        walls: vec![
            Wall::fixed(
                WallShape::Plane {
                    point: V3::zeros(),
                    normal: V3::z(),
                },
                1,
            ),
            Wall::fixed(
                WallShape::Plane {
                    point: V3::new(x_p + R, 0.0, 0.0),
                    normal: -V3::x(),
                },
                1,
            ),
            blade,
        ],
        remove_below: None,
        time_step: TimeStep::Auto { fraction: 0.2 },
        skin: None,
        max_overlap_fraction: 0.2,
        allow_initial_overlap: false,
        clumps: vec![],
    }
}

/// Until the blade's rear face has passed the sphere by a diameter.
const PASS_TIME: f64 = (20e-6 + 2.0 * R + 2e-4 + 2.0 * R) / SPEED;

fn default_mount() -> Mount {
    BladeMount::default().mount(&ti64(0.5, 0.5, 0.0), &steel(), 2.0 * R, 2.0 * R)
}

#[test]
fn a_rigid_blade_crushes_the_wedged_sphere_until_the_guard_stops_it() {
    let mut sim = Simulation::new(wedge(None)).unwrap();
    let err = sim.run_until(PASS_TIME).unwrap_err();
    assert!(matches!(err, EngineError::BlowUp { .. }), "{err}");
    assert!(err.to_string().contains("overlap"), "{err}");
}

#[test]
fn a_mounted_blade_lifts_over_the_wedged_sphere_and_reports_the_jam() {
    let m = default_mount();
    let mut sim = Simulation::new(wedge(Some(m))).unwrap();
    let mut worst = 0.0f64;
    while sim.time() < PASS_TIME {
        let t = sim.time() + 1e-4;
        sim.run_until(t).unwrap();
        worst = worst.max(sim.max_overlap_over_diameter());
    }
    let jams = sim.jams();
    assert_eq!(jams.len(), 1, "{jams:?}");
    let j = &jams[0];
    assert_eq!(j.wall, 2);
    // To pass, the blade's edge must clear the sphere's top less the two overlaps (each below
    // the guard's 0.2 R): d − gap − 0.4 R ≤ lift; critical damping keeps the overshoot small.
    let clear = 2.0 * R - GAP;
    assert!(
        j.max_lift > clear - 0.4 * R && j.max_lift < 1.2 * clear,
        "lift {} for a clearance of {clear}",
        j.max_lift
    );
    assert!(j.max_load > m.preload, "{j:?}");
    assert_eq!(j.max_particles, 1);
    assert!(j.max_overlap_ratio < 0.2, "{j:?}");
    assert!(worst < 0.1, "largest overlap {worst} of a diameter");
    // The blade came back onto its stop once past, and the sphere is still there (moved by less than a radius, on the platform).
    assert!(j.end.is_some(), "{j:?}");
    assert_eq!(sim.mount_state(2).lift, 0.0);
    let p = sim.positions()[0];
    assert!(
        sim.alive()[0] && (p.x - 1.0e-3).abs() < R && p.z < 1.1 * R,
        "{p:?}"
    );
}

#[test]
fn the_mount_is_at_rest_on_its_stop_below_the_preload_and_accelerates_above_it() {
    let m = default_mount();
    assert_eq!(m.acceleration(0.5 * m.preload, 0.0, 0.0), 0.0);
    let a = m.acceleration(2.0 * m.preload, 0.0, 0.0);
    assert!((a - m.preload / m.mass).abs() < 1e-12 * a);
    // Lifted and unloaded, the spring and preload pull it down.
    let z = 1e-6;
    let a = m.acceleration(0.0, z, 0.0);
    assert!((a + (m.preload + m.stiffness * z) / m.mass).abs() < 1e-12 * a.abs());
}

fn assert_same(a: &Simulation, b: &Simulation) {
    assert_eq!(a.steps(), b.steps());
    assert_eq!(a.time().to_bits(), b.time().to_bits());
    for (name, x, y) in [
        ("position", a.positions(), b.positions()),
        ("velocity", a.velocities(), b.velocities()),
        (
            "angular velocity",
            a.angular_velocities(),
            b.angular_velocities(),
        ),
        ("force", a.forces(), b.forces()),
    ] {
        for (i, (p, q)) in x.iter().zip(y).enumerate() {
            for k in 0..3 {
                assert_eq!(p[k].to_bits(), q[k].to_bits(), "{name} of particle {i}");
            }
        }
    }
    assert_eq!(a.contact_pairs(), b.contact_pairs());
    assert_eq!(a.jams(), b.jams());
    assert_eq!(a.rebuilds(), b.rebuilds());
}

/// Runs `spec` to `t1` straight, and to `t0`, through a checkpoint, then to `t1` on `threads`.
fn resume_matches(spec: impl Fn() -> SimulationSpec + Sync, t0: f64, t1: f64, threads: usize) {
    let mut straight = Simulation::new(spec()).unwrap();
    straight.run_until(t1).unwrap();
    let mut first = Simulation::new(spec()).unwrap();
    first.run_until(t0).unwrap();
    let bytes = dem::checkpoint::encode(&first.state(), b"caller");
    drop(first);
    let (state, caller) = dem::checkpoint::decode(&bytes).unwrap();
    assert_eq!(caller, b"caller");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let resumed = pool.install(|| {
        let mut s = Simulation::restore(spec(), state).unwrap();
        s.run_until(t1).unwrap();
        s
    });
    assert_same(&straight, &resumed);
}

#[test]
fn a_run_continued_from_a_checkpoint_in_the_middle_of_a_jam_is_bitwise_the_same() {
    let m = default_mount();
    // Find a time when the blade is lifted.
    let mut probe = Simulation::new(wedge(Some(m))).unwrap();
    while probe.mount_state(2).lift == 0.0 {
        let t = probe.time() + 2e-5;
        probe.run_until(t).unwrap();
    }
    let t0 = probe.time() + 1e-4;
    resume_matches(|| wedge(Some(m)), t0, t0 + 2e-3, 2);
}

/// A settling bed of clumps and spheres with rolling resistance and cohesion.
fn clumped_bed() -> SimulationSpec {
    let mut powder = ti64(0.5, 0.5, 1e-4);
    powder.rolling_friction = 0.1;
    let d = DiameterDistribution::UniformNumber {
        min: 45e-6,
        max: 75e-6,
    };
    let (block, clumps) = dem::generate_clumped_block(
        150,
        &d,
        V3::zeros(),
        V3::new(1.2e-3, 0.6e-3, 1.2e-3),
        Placement::Lattice,
        7,
        Some(&Satellites {
            fraction: 0.3,
            ratio: 0.3,
        }),
    )
    .unwrap();
    SimulationSpec {
        materials: vec![powder, steel()],
        overrides: vec![],
        contact: ContactModel::default(),
        gravity: V3::new(0.0, 0.0, -9.81),
        domain: Domain {
            min: V3::new(0.0, 0.0, -1e-4),
            max: V3::new(1.2e-3, 0.6e-3, 2e-3),
            periodic: [false, true, false],
        },
        particles: block
            .into_iter()
            .map(|(p, r)| ParticleInit {
                material: 0,
                radius: r,
                position: p,
                velocity: V3::zeros(),
                angular_velocity: V3::zeros(),
            })
            .collect(),
        walls: vec![Wall::fixed(
            WallShape::Plane {
                point: V3::zeros(),
                normal: V3::z(),
            },
            1,
        )],
        remove_below: None,
        time_step: TimeStep::Auto { fraction: 0.2 },
        skin: None,
        max_overlap_fraction: 0.2,
        allow_initial_overlap: false,
        clumps,
    }
}

#[test]
fn a_clumped_rolling_bed_continued_from_a_checkpoint_is_bitwise_the_same_on_one_and_two_threads() {
    for threads in [1, 2] {
        resume_matches(clumped_bed, 4e-3, 6e-3, threads);
    }
}

#[test]
fn a_checkpoint_from_another_engine_or_a_damaged_one_is_refused() {
    let sim = Simulation::new(clumped_bed()).unwrap();
    let bytes = dem::checkpoint::encode(&sim.state(), b"");
    let mut cut = bytes.clone();
    cut.truncate(bytes.len() / 2);
    let e = dem::checkpoint::decode(&cut).unwrap_err();
    assert!(e.to_string().contains("damaged"), "{e}");
    // Another engine build: the fingerprint in the envelope differs.
    let ours = dem::checkpoint::ENGINE_FINGERPRINT.as_bytes();
    let at = bytes
        .windows(ours.len())
        .position(|w| w == ours)
        .expect("the fingerprint is in the envelope");
    let mut other = bytes.clone();
    other[at] = if other[at] == b'0' { b'1' } else { b'0' };
    let e = dem::checkpoint::decode(&other).unwrap_err();
    assert!(e.to_string().contains("another engine"), "{e}");
    // A state restored into a spec of another size.
    let (state, _) = dem::checkpoint::decode(&bytes).unwrap();
    let e = Simulation::restore(wedge(None), state.clone())
        .err()
        .unwrap();
    assert!(e.to_string().contains("does not fit"), "{e}");
    // Rolling history is kept only where there is rolling friction: a state from the bed with
    // μ_r = 0.1 does not fit the same bed without it, nor the other way round (it would run
    // without the rolling history it needs).
    let no_rolling = || {
        let mut spec = clumped_bed();
        spec.materials[0].rolling_friction = 0.0;
        spec
    };
    // (States of the settled bed, which has contacts and so rolling history to hold.)
    let settled = |spec: SimulationSpec| {
        let mut sim = Simulation::new(spec).unwrap();
        sim.run_until(4e-3).unwrap();
        assert!(sim.contact_counts().0 > 0);
        sim.state()
    };
    let rolling = settled(clumped_bed());
    let e = Simulation::restore(no_rolling(), rolling.clone())
        .err()
        .unwrap();
    assert!(e.to_string().contains("does not fit"), "{e}");
    let e = Simulation::restore(clumped_bed(), settled(no_rolling()))
        .err()
        .unwrap();
    assert!(e.to_string().contains("does not fit"), "{e}");
    // And the state restores into its own spec.
    assert!(Simulation::restore(clumped_bed(), rolling).is_ok());
}
