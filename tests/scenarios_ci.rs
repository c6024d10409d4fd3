//! The paper's experiments at `ci` scale: what must hold physically (mass accounted for, the
//! blade sweeps the whole platform, no particle below the platform, the pile forms on the dish).

use rakedem::dem::{DiameterDistribution, Material, WallShape};
use rakedem::scenario::{DropSpec, Experiment, PourMethod, RakeSpec};

fn ti64(gamma: f64) -> Material {
    Material::ti64(gamma)
}

fn steel() -> Material {
    Material {
        density: 7900.0,
        poisson_ratio: 0.3,
        ..ti64(1.0e-4)
    }
}

fn rake(diameter: DiameterDistribution, count: usize, speed: f64, gap: f64) -> RakeSpec {
    RakeSpec {
        powder: ti64(1.0e-4),
        steel: steel(),
        wall_contact: Default::default(),
        diameter,
        satellites: None,
        count,
        length: 4.0e-3,
        width: 1.0e-3,
        height: 2.0e-3,
        speed,
        gap,
        blade_thickness: 2.0e-4,
        blade_edge_radius: None,
        blade_mount: Some(Default::default()),
        heap_height: 1.5e-3,
        settle_time: 0.04,
        seed: 3,
        rayleigh_fraction: 0.2,
        contact: Default::default(),
        sample_interval: 2.0e-3,
        angle_window_diameters: 5.0,
    }
}

#[test]
fn raking_sweeps_the_platform_and_accounts_for_every_particle() {
    let spec = rake(
        DiameterDistribution::UniformNumber {
            min: 45e-6,
            max: 75e-6,
        },
        333,
        0.15,
        1.5e-4,
    );
    let (r, sim) = spec.run().unwrap();
    // The blade's rear face passed the platform's end.
    assert!(
        r.blade_rear_final >= spec.length,
        "blade stopped at {}",
        r.blade_rear_final
    );
    // Every particle is in the bed, in front of the blade, or removed past the end.
    let alive = sim.alive().iter().filter(|a| **a).count();
    assert_eq!(alive + r.removed, r.particles);
    assert!(r.in_bed <= alive);
    // Nothing sank through the platform: bottoms above −1 % of a diameter (the contact overlap).
    assert!(
        r.lowest_bottom_over_d > -0.01,
        "lowest bottom {}",
        r.lowest_bottom_over_d
    );
    // A bed was left on the platform, behind the blade, no thicker than the gap allows.
    assert!(r.in_bed > 0 && r.area_ratio_mean > 0.0);
    let dmax = 75e-6;
    for (i, p) in sim.positions().iter().enumerate() {
        if sim.alive()[i] && p.x < spec.length - 2.0 * dmax {
            assert!(
                p.z + sim.radii()[i] < spec.gap + 0.5 * dmax,
                "particle {i} above the gap at x = {}",
                p.x
            );
        }
    }
    assert_eq!(r.cells, [10, 2]);
    assert!(r.mean_z_over_d.unwrap() >= 0.99);
    // This bed does not lift the mounted blade: the heap's thrust and the friction on the
    // blade's face stay below the preload. (The default profile's 150 mm/s jobs do lift it, by
    // a few µm for 0.4 ms when the blade starts at full speed into the heap: reported as jams.)
    assert!(r.jams.is_empty(), "{:?}", r.jams);
}

/// 600 particles of 106–150 µm at 0.1 mJ/m² poured through the paper's funnel (50 mm over a
/// 60 mm dish, scaled) with an outlet `outlet_diameters` largest diameters wide.
fn funnel_pile(outlet_diameters: f64) -> DropSpec {
    DropSpec {
        powder: ti64(1.0e-4),
        steel: steel(),
        wall_contact: Default::default(),
        satellites: None,
        diameter: DiameterDistribution::UniformNumber {
            min: 106e-6,
            max: 150e-6,
        },
        count: 600,
        method: PourMethod::Funnel {
            drop_ratio: 50.0 / 60.0,
            outlet_diameters,
        },
        dish_radius: None,
        fill_time: 0.05,
        max_time: 0.6,
        seed: 2,
        rayleigh_fraction: 0.2,
        contact: Default::default(),
    }
}

#[test]
fn funnel_pile_forms_on_the_dish() {
    let (r, sim) = funnel_pile(8.0).run().unwrap();
    // Mass accounted for: on the dish, removed below it, or still in the funnel.
    let alive = sim.alive().iter().filter(|a| **a).count();
    assert_eq!(alive + r.removed, r.particles);
    assert_eq!(r.in_funnel, 0, "the funnel should have emptied");
    assert!(
        r.on_dish > r.particles / 2,
        "only {} of {} on the dish",
        r.on_dish,
        r.particles
    );
    let angle = r.angle_deg.expect("a pile");
    assert!(angle > 0.0 && angle < 60.0, "{angle}");
}

#[test]
fn the_funnel_outlet_is_its_width_in_largest_diameters() {
    // The funnel is the third wall (dish, lip, funnel); its lower rim is the outlet.
    for w in [8.0, 16.0] {
        let sim = funnel_pile(w).simulation_spec().unwrap();
        match sim.walls[2].shape {
            WallShape::Revolved { rho0, .. } => {
                assert!((rho0 - 0.5 * w * 150e-6).abs() < 1e-15, "{w}: {rho0}")
            }
            ref s => panic!("{s:?}"),
        }
    }
    let err = funnel_pile(0.5).simulation_spec().unwrap_err().to_string();
    assert!(err.contains("method.outlet_diameters is 0.5"), "{err}");
}

/// 400 particles of 106–150 µm in a cylinder lifted off the dish at 10 mm/s, powder and steel
/// at surface energy `gamma` [J/m²], run to at most `max_time` [s].
fn cylinder_pile(gamma: f64, max_time: f64) -> DropSpec {
    DropSpec {
        powder: ti64(gamma),
        steel: Material {
            density: 7900.0,
            poisson_ratio: 0.3,
            ..ti64(gamma)
        },
        wall_contact: Default::default(),
        satellites: None,
        diameter: DiameterDistribution::UniformNumber {
            min: 106e-6,
            max: 150e-6,
        },
        count: 400,
        method: PourMethod::Cylinder {
            radius_ratio: 0.5,
            lift_speed: 0.01,
        },
        dish_radius: None,
        fill_time: 0.05,
        max_time,
        seed: 4,
        rayleigh_fraction: 0.2,
        contact: Default::default(),
    }
}

#[test]
fn lifted_cylinder_pile_forms_on_the_dish() {
    // The pipeline's method: a cylinder lifted off the dish leaves a fixed-base pile, and mass is
    // accounted for. (That cohesion steepens the pile is a band on the default profile: with 400
    // particles the difference between 0 and 1 mJ/m² is within the run-to-run noise.)
    for gamma in [0.0, 1.0e-3] {
        let spec = cylinder_pile(gamma, 0.3);
        let (r, sim) = spec.run().unwrap();
        let alive = sim.alive().iter().filter(|a| **a).count();
        assert_eq!(alive + r.removed, r.particles);
        assert!(
            r.on_dish > r.particles * 3 / 4,
            "{} of {} on the dish",
            r.on_dish,
            r.particles
        );
        let angle = r.angle_deg.expect("a pile");
        assert!(angle > 5.0 && angle < 45.0, "γ = {gamma}: {angle}°");
    }
}

#[test]
fn a_plug_lifted_with_the_cylinder_is_reported_and_ends_the_run() {
    // At 10 mJ/m² on powder and steel the column sticks to the cylinder's wall and rises with it;
    // the few particles left on the dish come to rest. The run ends there (it used to run to
    // `max_time`, because the rising plug kept the rms speed at the cylinder's), and says why
    // no angle is given.
    let spec = cylinder_pile(1.0e-2, 0.45);
    let (r, sim) = spec.run().unwrap();
    let alive = sim.alive().iter().filter(|a| **a).count();
    assert_eq!(alive + r.removed, r.particles);
    assert!(r.angle_deg.is_none());
    let failure = r.failure.expect("a reason");
    assert!(2 * r.on_dish < r.particles, "{} on the dish", r.on_dish);
    // The message accounts for every particle not on the dish, and most of them rose.
    let count_before = |what: &str| -> usize {
        let head = &failure[..failure.find(what).unwrap_or_else(|| panic!("{failure}"))];
        head.trim_end().rsplit(' ').next().unwrap().parse().unwrap()
    };
    let (rose, fell) = (
        count_before(" rose with the cylinder"),
        count_before(" fell off the dish"),
    );
    assert!(
        failure.starts_with(&format!(
            "only {} of {} particles stayed on the dish",
            r.on_dish, r.particles
        )),
        "{failure}"
    );
    assert_eq!(rose + fell + r.on_dish, r.particles, "{failure}");
    assert!(rose > fell, "{failure}");
    assert!(
        r.simulated_time < 0.5 * spec.max_time,
        "ended at {} s",
        r.simulated_time
    );
}
