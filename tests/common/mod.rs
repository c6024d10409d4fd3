//! Builders shared by the physics tests.
#![allow(dead_code)]

use rakedem::dem::{
    ContactModel, Domain, Material, ParticleInit, Simulation, SimulationSpec, TimeStep, V3, Wall,
};

pub fn ti64(e: f64, mu: f64, gamma: f64) -> Material {
    Material {
        restitution: e,
        friction: mu,
        ..Material::ti64(gamma)
    }
}

pub fn particle(material: usize, radius: f64, position: V3, velocity: V3) -> ParticleInit {
    ParticleInit {
        material,
        radius,
        position,
        velocity,
        angular_velocity: V3::zeros(),
    }
}

pub fn open_box(half: f64) -> Domain {
    Domain {
        min: V3::repeat(-half),
        max: V3::repeat(half),
        periodic: [false; 3],
    }
}

pub fn spec(
    materials: Vec<Material>,
    particles: Vec<ParticleInit>,
    walls: Vec<Wall>,
    dt: f64,
) -> SimulationSpec {
    SimulationSpec {
        materials,
        overrides: vec![],
        contact: ContactModel::default(),
        gravity: V3::zeros(),
        domain: open_box(1e-2),
        particles,
        walls,
        remove_below: None,
        time_step: TimeStep::Fixed(dt),
        skin: None,
        max_overlap_fraction: 0.2,
        allow_initial_overlap: false,
        clumps: vec![],
    }
}

pub fn sim(spec: SimulationSpec) -> Simulation {
    Simulation::new(spec).expect("valid spec")
}

/// E* of two identical materials, Eq. (2).
pub fn e_star(m: &Material) -> f64 {
    m.youngs_modulus / (2.0 * (1.0 - m.poisson_ratio.powi(2)))
}

/// E* of a material against another, Eq. (2).
pub fn e_star2(a: &Material, b: &Material) -> f64 {
    1.0 / ((1.0 - a.poisson_ratio.powi(2)) / a.youngs_modulus
        + (1.0 - b.poisson_ratio.powi(2)) / b.youngs_modulus)
}

pub fn mass(m: &Material, r: f64) -> f64 {
    m.density * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3)
}

/// Relative error.
pub fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// A sphere of material 0 resting on a plane of material 1 (steel-like: the sphere's material
/// with ρ = 7900 kg/m³, ν = 0.3) at its Hertz static overlap, launched with v0 and w0, under
/// gravity g along −z; `over` overrides the sphere–plane pair's coefficients.
pub fn on_plane(
    sphere: Material,
    over: Option<rakedem::dem::PairOverride>,
    r: f64,
    v0: V3,
    w0: V3,
    g: f64,
) -> Simulation {
    let steel = Material {
        density: 7900.0,
        poisson_ratio: 0.3,
        ..sphere.clone()
    };
    let m = mass(&sphere, r);
    // Hertz static overlap: m g = (4/3) E* sqrt(R) δ^{3/2}.
    let delta = (3.0 * m * g / (4.0 * e_star2(&sphere, &steel) * r.sqrt())).powf(2.0 / 3.0);
    let mut p = particle(0, r, V3::new(0.0, 0.0, r - delta), v0);
    p.angular_velocity = w0;
    let wall = rakedem::dem::Wall::fixed(
        rakedem::dem::WallShape::Plane {
            point: V3::zeros(),
            normal: V3::z(),
        },
        1,
    );
    let mut sp = spec(vec![sphere, steel], vec![p], vec![wall], 2.0e-7);
    sp.gravity = V3::new(0.0, 0.0, -g);
    if let Some(o) = over {
        sp.overrides = vec![((0, 1), o)];
    }
    // The overlap at the start is the static one, not an input error (only pairs are checked).
    sim(sp)
}

/// Whether LAMMPS' `lmp` is on the PATH; a missing `lmp` panics when RAKEDEM_REQUIRE_LAMMPS is
/// set (CI), and is reported as a skip otherwise.
pub fn lmp_available() -> bool {
    let found = std::process::Command::new("lmp")
        .arg("-h")
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !found && std::env::var_os("RAKEDEM_REQUIRE_LAMMPS").is_some() {
        panic!(
            "RAKEDEM_REQUIRE_LAMMPS is set but `lmp` is not on the PATH (apt-get install lammps)"
        );
    }
    if !found {
        eprintln!("skipped: `lmp` not on the PATH");
    }
    found
}

/// The mean deceleration of particle 0 along x between 20 % and 70 % of the time `v0/expect`
/// it would take to stop: the middle of the deceleration, away from the start-up transient.
pub fn mid_deceleration(s: &mut Simulation, v0: f64, expect: f64) -> f64 {
    let t_stop = v0 / expect;
    let (t1, t2) = (0.2 * t_stop, 0.7 * t_stop);
    s.run_until(t1).unwrap();
    let v1 = s.velocities()[0].x;
    s.run_until(t2).unwrap();
    let v2 = s.velocities()[0].x;
    (v1 - v2) / (t2 - t1)
}

/// Runs a sphere (particle 0, radius r, launched at v0 along x) until `t_end`; returns the first
/// time its slip v_x − ω_y·r fell below 1e-3·v0 (rolling without sliding), if it did.
pub fn run_until_rolling(s: &mut Simulation, r: f64, v0: f64, t_end: f64) -> Option<f64> {
    let mut t_roll = None;
    s.run_while(|s| {
        let slip = s.velocities()[0].x - s.angular_velocities()[0].y * r;
        if t_roll.is_none() && slip.abs() < 1e-3 * v0 {
            t_roll = Some(s.time());
        }
        s.time() < t_end
    })
    .unwrap();
    t_roll
}

/// Runs `f` inside a rayon pool of `threads` threads (for the thread-count determinism tests).
pub fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}
