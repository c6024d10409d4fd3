# rakedem replication pipeline. SI units throughout; every parameter says its unit and where it
# comes from. Stages run in the order their `needs` imply; each is a set of jobs (one simulation
# each), cached by content hash under results/<profile>/. `replicate dag` shows the graph.
version: 1

materials:
  # Ti-6Al-4V powder. The paper states none of these except that it used Hertz-Mindlin + JKR.
  powder:
    density: 4430.0          # kg/m^3, handbook value for Ti-6Al-4V (paper-facts: not stated)
    youngs_modulus: 1.0e7    # Pa. Reduced from ~110 GPa for a usable time step (DEM practice; the
                             # paper's 3.75 M steps per 1.5 s raking run imply dt ~ 4e-7 s, the
                             # Rayleigh step of ~10 MPa spheres). JKR pull-off (3 pi gamma R) does
                             # not depend on E; the contact radius and overlap do.
    poisson_ratio: 0.34      # -, Ti-6Al-4V handbook value
    restitution: 0.5         # -, a common DEM value for metal powders (paper: not stated)
    friction: 0.5            # -, particle-particle sliding friction, common for Ti-6Al-4V DEM
    rolling_friction: 0.0    # -, the paper names no rolling resistance: off
    surface_energy: 1.0e-4   # J/m^2, replaced per job by the calibration or a stage's value
  # Stainless steel platform, blade, funnel and dish.
  steel:
    density: 7900.0          # kg/m^3, stainless steel handbook value
    youngs_modulus: 1.0e7    # Pa, reduced like the powder's (the paper: "the same Young's modulus
                             # of stainless steel as in the experiments" - a softer wall keeps the
                             # particle-wall contact resolved at the same step)
    poisson_ratio: 0.30      # -, stainless steel handbook value
    restitution: 0.5         # -, as the powder
    friction: 0.5            # -, as the powder (smooth walls; rough walls are a discovery candidate)
    rolling_friction: 0.0    # -
    surface_energy: 1.0e-4   # J/m^2, powder-steel contacts use the job's powder value

contact:
  damping: restitution                       # exact alpha(e) for Hertz (src/dem/restitution.rs)
  tangential: {model: mindlin, damping_ratio: 1.0}
  rolling: {model: sds, stiffness_ratio: 1.0, damping_ratio: 1.0}   # inactive: rolling_friction = 0

rayleigh_fraction: 0.2       # time step = 0.2 x the Rayleigh time of the smallest particle.
                             # Rule (stages::TIMESTEP_RULE): stage timestep_convergence reruns one
                             # job per stage at a half and a quarter of its stage's step; a stage's
                             # step is lowered with its own `rayleigh_fraction` where an
                             # observable's change from the smallest step is significant (Welch's
                             # t test of the two seed means, two-sided p < 0.05), larger than the
                             # seed error at the stage's step and above 0.1 % of the value
                             # (figure tsc_timestep_convergence, tsc_timestep_decision.csv).
                             # Measured at 0.2 (engine a72a66f1f1d6): raking 106-150 um moved by
                             # 4.5 seed errors in area ratio and 7.9 in volume fraction, so
                             # rake_size_ranges runs its coarse ranges at 0.1 (README, "The time
                             # step"); on engine 17c252c25c67 the rule lowers nothing more
                             # (smallest p 0.30).

# The blade's compliant mount (src/scenario/rake.rs, BladeMount; `blade_mount: null` is a rigid
# blade). With the reduced modulus a particle wedged under a rigid blade is squeezed ~1e4 times
# deeper than the real one for the same force, until the 20 % overlap guard ends the run; a real
# recoater resolves such a jam with micrometre deflections of its blade and gantry. Keeping the
# ratio of mount to contact compliance, as the modulus reduction requires, the blade yields at a
# small overlap and every lift is reported as a jam event in the job's result.
blade_mount:
  preload_overlap: 0.05      # -, lifts once pushed up harder than one smallest-particle blade
                             # contact (Hertz) at 5 % overlap: a quarter of the guard, above the
                             # ~1-2 % overlaps of ordinary raking at the blade's impact speeds
  travel_diameters: 0.5      # -, one more preload of load lifts it half a smallest diameter
  mass_particles: 10.0       # -, moving mass in largest-particle masses: stable at the particles'
                             # step, period (~0.5 ms at 45-75 um) below the time to pass a particle
  damping_ratio: 1.0         # -, of the mount's spring: critical, no ringing after a jam

size_ranges:                 # m, the paper's sieve ranges; diameters uniform by number inside
  "45-75":   {min: 45.0e-6,  max: 75.0e-6}
  "75-106":  {min: 75.0e-6,  max: 106.0e-6}
  "106-150": {min: 106.0e-6, max: 150.0e-6}

profiles:
  ci:
    description: >-
      Minutes on 2 cores, for tests: raking on a 4 mm x 1 mm platform (1/30 of the paper's area,
      counts in proportion: 333 / 133 / 100 particles), drops with 7 % of the paper's counts
      (700 / 420 / 280: the smallest count whose dish is still 5 largest diameters in radius).
      Keeps every size, surface energy, speed and gap; loses statistics (10 x 2 cells), so the
      paper's claims are checked on the default data, the invariants here.
    rake: {length: 4.0e-3, width: 1.0e-3, height: 2.0e-3}   # m
    drop: {count_scale: 0.07, max_time: 0.3}                 # -, s
    seeds: [1]
  default:
    description: >-
      The main job, 1.3-2 h on 2 cores from an empty store (seconds on the committed one): raking on a 16 mm x 1 mm platform (2/15 of the
      paper's area; 1,333 / 533 / 400 particles; 40 x 2 cells), drops with 1/4 of the paper's
      counts (2,500 / 1,500 / 1,000), each at most 0.45 s (the cylinder clears the pile by 0.25 s). Keeps sizes, surface energies, speeds, gaps and the powder
      per platform area; loses the length over which a bed forms (so the edge effects of the
      heap and the end weigh more) and width (2 cells across instead of 4).
    rake: {length: 16.0e-3, width: 1.0e-3, height: 3.0e-3}
    drop: {count_scale: 0.25, max_time: 0.45}
    seeds: [1, 2, 3]         # every number is a mean over 3 seeds with its standard error
  paper:
    description: >-
      The paper's own sizes and counts: 60 x 2 x 4 mm raking box (150 x 4 cells), 10,000 / 4,000 /
      3,000 raking particles and 10,000 / 6,000 / 4,000 in the drops. Days on 2 cores.
    rake: {length: 60.0e-3, width: 2.0e-3, height: 4.0e-3}
    drop: {count_scale: 1.0, max_time: 2.0}
    seeds: [1]
    # The raking and sweep jobs take γ from the default profile's calibration (3 seeds) instead
    # of paper-scale drops: those 12 piles of up to 10,000 particles cost up to 1.4e11
    # particle-steps (`replicate run calibrate_gamma --profile paper --dry-run`; 5 h each at
    # 45-75 um) before a single raking job could start, and at default scale no grid interval
    # brackets the experiment, so γ is the paper's own 0.1 mJ/m^2 either way. Every paper
    # figure says "calibrate_gamma from profile default" in its caption. Remove this line to
    # calibrate at paper scale.
    borrow: {calibrate_gamma: default}

stages:
  calibrate_gamma:
    kind: calibrate_gamma
    surface_energies: [0.0, 1.0e-4, 1.0e-3, 1.0e-2]          # J/m^2, the paper's grid (Table 1)
    ranges: ["45-75", "75-106", "106-150"]
    counts: {"45-75": 10000, "75-106": 6000, "106-150": 4000}  # the paper's drop simulations
    experiment_deg:                                          # deg, mean and std of 3 repeats (paper)
      "45-75": [25.6, 0.7]
      "75-106": [26.2, 0.2]
      "106-150": [25.7, 0.3]
    # The pile is made by lifting a cylinder (radius 0.5 x the dish's, 10 mm/s) off the dish, not
    # through the paper's funnel: at the profiles' scale (1,000-2,500 particles) the funnel's
    # stream covers much of the dish and flattens the pile (4-10 deg for 106-150 um at 0.1 mJ/m^2),
    # and its outlet arches at >= 1 mJ/m^2; the lifted cylinder leaves a fixed-base cone without an
    # outlet (measured: 15.6, 16.9, 21.3 deg at 0, 0.1, 1 mJ/m^2 for 1,000 particles of 106-150 um).
    # The paper's funnel remains available: {method: funnel, drop_ratio: 0.8333} (50 mm over 60 mm).
    # 10 mm/s is not quasi-static: the 45-75 um pile at 0.1 mJ/m^2 stands 17.7 deg here and
    # 23.4 / 24.4 deg at 5 / 2.5 mm/s (scripts/pile-cost-study; README, "What a pile costs, and
    # the lift speed"). At 5 mm/s doubling every pile moves it by +0.4, -0.7, -1.7 deg (<= 1.6
    # seed errors; at 10 mm/s +1.7 to +2.5 deg). Not changed yet: a slower lift reruns the
    # calibration and may move gamma.
    method: {method: cylinder, radius_ratio: 0.5, lift_speed: 0.01}
    fallback_gamma: 1.0e-4   # J/m^2, the paper's pick: used downstream (and reported) if no range brackets its experiment

  rake_size_ranges:
    kind: rake_size_ranges
    needs: [calibrate_gamma]
    surface_energy: calibrated                               # or a number to pin it [J/m^2]
    ranges: ["45-75", "75-106", "106-150"]
    counts: {"45-75": 10000, "75-106": 4000, "106-150": 3000}  # paper, for its 60 x 2 mm box
    speed: 0.04                                              # m/s (paper)
    gap: 1.5e-4                                              # m (paper)
    # The convergence rule above, by size range: 106-150 um moved by 4.5 and 7.9 seed errors at
    # 0.2, so it runs at 0.1; 75-106 um was not tested at 0.2 and runs at 0.1 with it; 45-75 um
    # keeps the file's 0.2, the step that stage rake_speed_gap passes the rule at for the same
    # range and gap. Its job is then the (40 mm/s, 150 um) job of rake_speed_gap, which the
    # store runs once and copies (a twin: the same engine and spec).
    rayleigh_fraction_by_range: {"75-106": 0.1, "106-150": 0.1}

  rake_speed_gap:
    kind: rake_speed_gap
    needs: [calibrate_gamma]
    surface_energy: calibrated
    range: "45-75"
    count: 10000                                             # paper, for its 60 x 2 mm box
    speeds: [0.04, 0.15]                                     # m/s (paper)
    gaps: [8.0e-5, 1.5e-4]                                   # m (paper)

  monodisperse_sweep:
    kind: monodisperse_sweep
    needs: [calibrate_gamma]
    surface_energy: calibrated
    diameters: [50.0e-6, 60.0e-6, 70.0e-6, 80.0e-6, 90.0e-6, 100.0e-6, 110.0e-6, 120.0e-6, 130.0e-6, 140.0e-6, 150.0e-6]  # m (paper)
    speed: 0.04                                              # m/s (paper)
    gap: 1.5e-4                                              # m (paper)
    volume_of: {range: "45-75", count: 10000}                # the same powder volume as the 45-75 raking run (paper: "the same")

  contact_angles:
    kind: contact_angles
    needs: [monodisperse_sweep]
    diameter: 80.0e-6                                        # m, the paper's Fig. 12 case

  timestep_convergence:
    kind: timestep_convergence
    # One representative job of every stage that simulates, rerun at half and a quarter of its
    # stage's step with every seed; figure tsc_timestep_convergence shows each observable's
    # change against its seed error. The cheapest job of each stage where its physics is
    # fastest: the coarse range (fewest particles), the blade's 150 mm/s, a diameter at the
    # sweep's threshold.
    needs: [calibrate_gamma, rake_size_ranges, rake_speed_gap, monodisperse_sweep]
    profiles: [default]      # at ci scale the seed error hides everything; paper scale: days
    refinements: [2, 4]      # -, each job also runs at its stage's step / 2 and / 4
    jobs:
      - {stage: calibrate_gamma, params: {range: "106-150", gamma: 1.0e-4}}
      - {stage: rake_size_ranges, params: {range: "106-150"}}
      - {stage: rake_speed_gap, params: {speed: 0.15, gap: 1.5e-4}}
      - {stage: monodisperse_sweep, params: {diameter: 100.0e-6}}

  pile_size_convergence:
    kind: pile_size_convergence
    # How large must a pile be (#15 item 1)? The angle of repose against the particle count, the
    # dish radius growing with the powder volume (the drop module's rule, dish_radius unset), for
    # the lifted cylinder of calibrate_gamma and the paper's funnel, every seed of the profile.
    # Rule (stages::PILE_SIZE_RULE): the converged count of a range and method is the smallest
    # count whose seed-mean angle agrees with that of *every* larger count run, each pair within
    # their seed standard errors in quadrature (|change| <= sqrt(se1^2 + se2^2)), with every
    # seed of it and of every larger count forming a pile; none: not converged at the largest
    # count run. The summary also gives the smallest count at which every seed formed a pile
    # (for the funnel: where it starts to form one) and the large-pile extrapolation. Figure
    # pile_size_convergence.svg. Discovery follows the rule (README, "How large must a pile
    # be?"): the converged count, else the largest count at which every seed piled; a range
    # the study did not run takes the largest its method asks. calibrate_gamma keeps the
    # paper's counts scaled by the profile (2,500 / 1,500 / 1,000 at default; its 45-75 um
    # piles are the study's 2,500 piles, and `replicate check` prints the study's angle at the
    # calibration's count and at 5,000). The rule needs a seed error, i.e. two or more seeds
    # per count: with one seed it cannot decide.
    profiles: [paper]        # the long-running profile; counts here are not scaled by it
    seeds: [1, 2, 3]         # the paper profile's one seed cannot give a seed error
    ranges: ["45-75", "106-150"]
    surface_energy: 1.0e-4   # J/m^2, the paper's pick (calibrate_gamma's fallback)
    counts: [625, 1250, 2500, 5000]          # particles, doubling up to half the paper's 10,000
    methods:
      - {method: cylinder, radius_ratio: 0.5, lift_speed: 0.01}   # as calibrate_gamma
      - {method: funnel, drop_ratio: 0.8333}                      # the paper's (50 mm over 60 mm)

  gap_analysis:
    kind: gap_analysis
    needs: [monodisperse_sweep]
    gaps: [5.0e-5, 8.0e-5, 1.0e-4, 1.5e-4, 2.0e-4, 2.5e-4, 3.0e-4]   # m, for the figure's curve
    tolerance: 0.02          # -, mean z/d above 1.02 counts as particles on others (overlaps < 1 %)
