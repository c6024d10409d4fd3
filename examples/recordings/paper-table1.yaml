# The paper's own SIMULATED angles of repose (its Table 1) as recordings of a LAMMPS model: every
# size range x surface energy the table lists. The model's settings are stated only in part (see
# the description), which is what `replicate discover` is asked to cope with.
version: 1
description: >-
  Table 1 ("Measured value of angle of repose in particle drop simulation") of "Raking Process for
  Powder Bed Fusion of Ti-6Al-4V Alloy Powder Analyzed by Discrete Element Method" (Materials
  Transactions, doi:10.2320/matertrans.MT-MLA2022010): LAMMPS, Hertz-Mindlin with JKR cohesion,
  true spheres, powder filled in a funnel and dropped (Sect. 2.2), gamma = 0, 0.1, 1 and 10 mJ/m^2
  (the table's header prints the unit as J/m^3, a misprint: Sect. 2.2 gives the grid in mJ/m^2).
  The table has no value for 45-75 um at 10 mJ/m^2 (a dash), so 11 recordings. The set-up is
  "a 1/500 scale of the experiment" (Sect. 2.2) without any length: 1/500 of the experiment's
  lengths would make the 60 mm dish 0.12 mm across (two particles), and 1/500 of its 50 g would be
  0.1 g, about 19 times the 5.3 mg of 10,000 particles of 45-75 um; so no funnel or dish size is
  given here, only the method and the particle counts the paper states. The paper states no
  uncertainty for its simulated angles; 0.5 deg is assumed (see each source). Not stated either:
  Young's modulus used, Poisson ratios, restitution, friction, rolling resistance, time step.
observations:
  - id: table1-45-75-g0
    observable: angle_of_repose
    conditions:
      range: [45.0e-6, 75.0e-6]
      surface_energy: 0.0
    setup:
      method: funnel
      count: 10000
    value: 20.5
    uncertainty: 0.5
    unit: deg
    source: >-
      paper Table 1, row gamma = 0, column 45-75 µm: 20.5°; funnel drop (Sect. 2.2:
      "the powder was filled in a funnel and dropped"), 10,000 particles (Sect. 2.2: "The number of
      particles was 10,000 for the size range of 45-75 µm, 6,000 for 75-106 µm, and 4,000 for
      106-150 µm"); uncertainty assumed: the paper states none for its simulations, 0.5° is the
      rms of its experimental spreads 0.7°, 0.2°, 0.3° (0.45°) rounded up, taken as the
      uncertainty of measuring one pile's angle (the table's rounding to 0.1° adds only 0.03°)
  - id: table1-75-106-g0
    observable: angle_of_repose
    conditions:
      range: [75.0e-6, 106.0e-6]
      surface_energy: 0.0
    setup:
      method: funnel
      count: 6000
    value: 21.1
    uncertainty: 0.5
    unit: deg
    source: >-
      paper Table 1, row gamma = 0, column 75-106 µm: 21.1°; funnel drop (Sect. 2.2:
      "the powder was filled in a funnel and dropped"), 6,000 particles (Sect. 2.2: "The number of
      particles was 10,000 for the size range of 45-75 µm, 6,000 for 75-106 µm, and 4,000 for
      106-150 µm"); uncertainty assumed: the paper states none for its simulations, 0.5° is the
      rms of its experimental spreads 0.7°, 0.2°, 0.3° (0.45°) rounded up, taken as the
      uncertainty of measuring one pile's angle (the table's rounding to 0.1° adds only 0.03°)
  - id: table1-106-150-g0
    observable: angle_of_repose
    conditions:
      range: [106.0e-6, 150.0e-6]
      surface_energy: 0.0
    setup:
      method: funnel
      count: 4000
    value: 19.7
    uncertainty: 0.5
    unit: deg
    source: >-
      paper Table 1, row gamma = 0, column 106-150 µm: 19.7°; funnel drop (Sect. 2.2:
      "the powder was filled in a funnel and dropped"), 4,000 particles (Sect. 2.2: "The number of
      particles was 10,000 for the size range of 45-75 µm, 6,000 for 75-106 µm, and 4,000 for
      106-150 µm"); uncertainty assumed: the paper states none for its simulations, 0.5° is the
      rms of its experimental spreads 0.7°, 0.2°, 0.3° (0.45°) rounded up, taken as the
      uncertainty of measuring one pile's angle (the table's rounding to 0.1° adds only 0.03°)
  - id: table1-45-75-g1e-4
    observable: angle_of_repose
    conditions:
      range: [45.0e-6, 75.0e-6]
      surface_energy: 1.0e-4
    setup:
      method: funnel
      count: 10000
    value: 25.4
    uncertainty: 0.5
    unit: deg
    source: >-
      paper Table 1, row gamma = 1.0×10^-4, column 45-75 µm: 25.4°; funnel drop (Sect. 2.2:
      "the powder was filled in a funnel and dropped"), 10,000 particles (Sect. 2.2: "The number of
      particles was 10,000 for the size range of 45-75 µm, 6,000 for 75-106 µm, and 4,000 for
      106-150 µm"); uncertainty assumed: the paper states none for its simulations, 0.5° is the
      rms of its experimental spreads 0.7°, 0.2°, 0.3° (0.45°) rounded up, taken as the
      uncertainty of measuring one pile's angle (the table's rounding to 0.1° adds only 0.03°)
  - id: table1-75-106-g1e-4
    observable: angle_of_repose
    conditions:
      range: [75.0e-6, 106.0e-6]
      surface_energy: 1.0e-4
    setup:
      method: funnel
      count: 6000
    value: 25.3
    uncertainty: 0.5
    unit: deg
    source: >-
      paper Table 1, row gamma = 1.0×10^-4, column 75-106 µm: 25.3°; funnel drop (Sect. 2.2:
      "the powder was filled in a funnel and dropped"), 6,000 particles (Sect. 2.2: "The number of
      particles was 10,000 for the size range of 45-75 µm, 6,000 for 75-106 µm, and 4,000 for
      106-150 µm"); uncertainty assumed: the paper states none for its simulations, 0.5° is the
      rms of its experimental spreads 0.7°, 0.2°, 0.3° (0.45°) rounded up, taken as the
      uncertainty of measuring one pile's angle (the table's rounding to 0.1° adds only 0.03°)
  - id: table1-106-150-g1e-4
    observable: angle_of_repose
    conditions:
      range: [106.0e-6, 150.0e-6]
      surface_energy: 1.0e-4
    setup:
      method: funnel
      count: 4000
    value: 24.5
    uncertainty: 0.5
    unit: deg
    source: >-
      paper Table 1, row gamma = 1.0×10^-4, column 106-150 µm: 24.5°; funnel drop (Sect. 2.2:
      "the powder was filled in a funnel and dropped"), 4,000 particles (Sect. 2.2: "The number of
      particles was 10,000 for the size range of 45-75 µm, 6,000 for 75-106 µm, and 4,000 for
      106-150 µm"); uncertainty assumed: the paper states none for its simulations, 0.5° is the
      rms of its experimental spreads 0.7°, 0.2°, 0.3° (0.45°) rounded up, taken as the
      uncertainty of measuring one pile's angle (the table's rounding to 0.1° adds only 0.03°)
  - id: table1-45-75-g1e-3
    observable: angle_of_repose
    conditions:
      range: [45.0e-6, 75.0e-6]
      surface_energy: 1.0e-3
    setup:
      method: funnel
      count: 10000
    value: 28.5
    uncertainty: 0.5
    unit: deg
    source: >-
      paper Table 1, row gamma = 1.0×10^-3, column 45-75 µm: 28.5°; funnel drop (Sect. 2.2:
      "the powder was filled in a funnel and dropped"), 10,000 particles (Sect. 2.2: "The number of
      particles was 10,000 for the size range of 45-75 µm, 6,000 for 75-106 µm, and 4,000 for
      106-150 µm"); uncertainty assumed: the paper states none for its simulations, 0.5° is the
      rms of its experimental spreads 0.7°, 0.2°, 0.3° (0.45°) rounded up, taken as the
      uncertainty of measuring one pile's angle (the table's rounding to 0.1° adds only 0.03°)
  - id: table1-75-106-g1e-3
    observable: angle_of_repose
    conditions:
      range: [75.0e-6, 106.0e-6]
      surface_energy: 1.0e-3
    setup:
      method: funnel
      count: 6000
    value: 28.4
    uncertainty: 0.5
    unit: deg
    source: >-
      paper Table 1, row gamma = 1.0×10^-3, column 75-106 µm: 28.4°; funnel drop (Sect. 2.2:
      "the powder was filled in a funnel and dropped"), 6,000 particles (Sect. 2.2: "The number of
      particles was 10,000 for the size range of 45-75 µm, 6,000 for 75-106 µm, and 4,000 for
      106-150 µm"); uncertainty assumed: the paper states none for its simulations, 0.5° is the
      rms of its experimental spreads 0.7°, 0.2°, 0.3° (0.45°) rounded up, taken as the
      uncertainty of measuring one pile's angle (the table's rounding to 0.1° adds only 0.03°)
  - id: table1-106-150-g1e-3
    observable: angle_of_repose
    conditions:
      range: [106.0e-6, 150.0e-6]
      surface_energy: 1.0e-3
    setup:
      method: funnel
      count: 4000
    value: 29.5
    uncertainty: 0.5
    unit: deg
    source: >-
      paper Table 1, row gamma = 1.0×10^-3, column 106-150 µm: 29.5°; funnel drop (Sect. 2.2:
      "the powder was filled in a funnel and dropped"), 4,000 particles (Sect. 2.2: "The number of
      particles was 10,000 for the size range of 45-75 µm, 6,000 for 75-106 µm, and 4,000 for
      106-150 µm"); uncertainty assumed: the paper states none for its simulations, 0.5° is the
      rms of its experimental spreads 0.7°, 0.2°, 0.3° (0.45°) rounded up, taken as the
      uncertainty of measuring one pile's angle (the table's rounding to 0.1° adds only 0.03°)
  - id: table1-75-106-g1e-2
    observable: angle_of_repose
    conditions:
      range: [75.0e-6, 106.0e-6]
      surface_energy: 1.0e-2
    setup:
      method: funnel
      count: 6000
    value: 35.1
    uncertainty: 0.5
    unit: deg
    source: >-
      paper Table 1, row gamma = 1.0×10^-2, column 75-106 µm: 35.1°; funnel drop (Sect. 2.2:
      "the powder was filled in a funnel and dropped"), 6,000 particles (Sect. 2.2: "The number of
      particles was 10,000 for the size range of 45-75 µm, 6,000 for 75-106 µm, and 4,000 for
      106-150 µm"); uncertainty assumed: the paper states none for its simulations, 0.5° is the
      rms of its experimental spreads 0.7°, 0.2°, 0.3° (0.45°) rounded up, taken as the
      uncertainty of measuring one pile's angle (the table's rounding to 0.1° adds only 0.03°)
  - id: table1-106-150-g1e-2
    observable: angle_of_repose
    conditions:
      range: [106.0e-6, 150.0e-6]
      surface_energy: 1.0e-2
    setup:
      method: funnel
      count: 4000
    value: 36.1
    uncertainty: 0.5
    unit: deg
    source: >-
      paper Table 1, row gamma = 1.0×10^-2, column 106-150 µm: 36.1°; funnel drop (Sect. 2.2:
      "the powder was filled in a funnel and dropped"), 4,000 particles (Sect. 2.2: "The number of
      particles was 10,000 for the size range of 45-75 µm, 6,000 for 75-106 µm, and 4,000 for
      106-150 µm"); uncertainty assumed: the paper states none for its simulations, 0.5° is the
      rms of its experimental spreads 0.7°, 0.2°, 0.3° (0.45°) rounded up, taken as the
      uncertainty of measuring one pile's angle (the table's rounding to 0.1° adds only 0.03°)
