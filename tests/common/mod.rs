//! Builders shared by the physics tests.
#![allow(dead_code)]

use rakedem::dem::{
    ContactModel, Domain, Material, ParticleInit, Simulation, SimulationSpec, TimeStep, V3, Wall,
};

pub fn ti64(e: f64, mu: f64, gamma: f64) -> Material {
    Material {
        density: 4430.0,
        youngs_modulus: 1.0e7,
        poisson_ratio: 0.34,
        restitution: e,
        friction: mu,
        rolling_friction: 0.0,
        surface_energy: gamma,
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
