# A small raking run: 45-75 um Ti-6Al-4V (gamma = 0.1 mJ/m^2), 4 mm x 1 mm platform, blade at
# 40 mm/s with a 150 um gap. Prints and writes the bed measurements (measurements.json).
kind: rake
powder: {density: 4430.0, youngs_modulus: 1.0e7, poisson_ratio: 0.34, restitution: 0.5,
         friction: 0.5, rolling_friction: 0.0, surface_energy: 1.0e-4}
steel:  {density: 7900.0, youngs_modulus: 1.0e7, poisson_ratio: 0.30, restitution: 0.5,
         friction: 0.5, rolling_friction: 0.0, surface_energy: 1.0e-4}
diameter: {distribution: uniform_number, min: 45.0e-6, max: 75.0e-6}
count: 333
length: 4.0e-3
width: 1.0e-3
height: 2.0e-3
speed: 0.04
gap: 1.5e-4
seed: 1
