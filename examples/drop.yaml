# A small angle-of-repose run: 1000 Ti-6Al-4V particles (106-150 um, gamma = 0.1 mJ/m^2) poured
# through a funnel onto a fixed-base dish. Prints and writes the angle (measurements.json).
kind: drop
powder: {density: 4430.0, youngs_modulus: 1.0e7, poisson_ratio: 0.34, restitution: 0.5,
         friction: 0.5, rolling_friction: 0.0, surface_energy: 1.0e-4}
steel:  {density: 7900.0, youngs_modulus: 1.0e7, poisson_ratio: 0.30, restitution: 0.5,
         friction: 0.5, rolling_friction: 0.0, surface_energy: 1.0e-4}
diameter: {distribution: uniform_number, min: 106.0e-6, max: 150.0e-6}
count: 1000
method: {method: funnel}
seed: 1
