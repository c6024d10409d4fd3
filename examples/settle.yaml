# A small cohesive settling run: 300 Ti-6Al-4V spheres (45-75 um) poured onto a steel plate in a
# box periodic in y, then a blade at 40 mm/s with a 150 um gap. SI units.
materials:
  ti64:  {density: 4430.0, youngs_modulus: 1.0e7, poisson_ratio: 0.34, restitution: 0.5,
          friction: 0.5, rolling_friction: 0.0, surface_energy: 1.0e-4}
  steel: {density: 7900.0, youngs_modulus: 1.0e7, poisson_ratio: 0.30, restitution: 0.5,
          friction: 0.5, rolling_friction: 0.0, surface_energy: 1.0e-4}
gravity: [0.0, 0.0, -9.81]
domain: {min: [0.0, 0.0, 0.0], max: [3.0e-3, 1.0e-3, 2.0e-3], periodic: [false, true, false]}
particles:
  - {material: ti64, radius: 3.0e-5, position: [2.5e-3, 5.0e-4, 3.0e-5],
     velocity: [0.0, 0.0, 0.0], angular_velocity: [0.0, 0.0, 0.0]}
  - generate:
      material: ti64
      count: 300
      diameter: {distribution: uniform_number, min: 45.0e-6, max: 75.0e-6}
      region: {min: [3.0e-4, 0.0, 1.0e-4], max: [1.3e-3, 1.0e-3, 1.3e-3]}
      placement: lattice
      seed: 7
walls:
  - {plane: {point: [0.0, 0.0, 0.0], normal: [0.0, 0.0, 1.0]}, material: steel}
  - {plane: {point: [0.0, 0.0, 0.0], normal: [1.0, 0.0, 0.0]}, material: steel}
  - {blade: {x: 1.0e-4, gap: 1.5e-4, thickness: 2.0e-4, height: 1.8e-3, velocity: [0.04, 0.0, 0.0], start: 5.0e-3}, material: steel}
time_step: auto
duration: 2.0e-2
output_interval: 1.0e-3
