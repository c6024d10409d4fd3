# The paper-experiment discovery's rolling-resistance pile at 75-106 µm (mu_r = 0.15, gamma = 0.1 mJ/m^2,
# 5,000 particles, the paper's funnel 50 mm over a 60 mm dish scaled to the pile), with the
# funnel's outlet twice the model's default width: 16 largest diameters instead of 8. The
# discovery's pile at outlet 8 (engine e9df52bfd3ec) was reported jammed at the finer ranges; the
# powder left was a film on the cone (README, paper-experiment, session 15). This asks where the
# pile stands when the outlet is wider. Its measurements: measured/75-106-measurements.json. Run:
#   replicate sim examples/outlet/75-106-rolling-0.15-outlet-16.yaml --out DIR --checkpoint-every 5m
kind: drop
powder: {density: 4430.0, youngs_modulus: 10000000.0, poisson_ratio: 0.34, restitution: 0.5, friction: 0.5, rolling_friction: 0.15, surface_energy: 0.0001}
steel:  {density: 7900.0, youngs_modulus: 10000000.0, poisson_ratio: 0.3, restitution: 0.5, friction: 0.5, rolling_friction: 0.15, surface_energy: 0.0001}
wall_contact: {surface_energy: 0.0001}
diameter: {distribution: uniform_number, min: 7.5e-05, max: 0.000106}
count: 5000
method: {method: funnel, drop_ratio: 0.8333333333333334, outlet_diameters: 16.0}
fill_time: 0.05
max_time: 0.45
rayleigh_fraction: 0.2
seed: 1
