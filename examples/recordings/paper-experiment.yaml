# The measured recordings that the paper's text gives: the experimental angles of repose of the
# three sieve ranges (Ti-6Al-4V, funnel onto a petri dish). The paper's experimental area ratios
# (Figs. 9 and 10) are plots only, with no number in the text, so they are not here.
version: 1
description: >-
  Experimental angles of repose of gas-atomised Ti-6Al-4V powder, Sect. 2.1 and 3.1 of "Raking
  Process for Powder Bed Fusion of Ti-6Al-4V Alloy Powder Analyzed by Discrete Element Method"
  (Materials Transactions, doi:10.2320/matertrans.MT-MLA2022010). 50 g poured through a metal
  funnel onto a 60 mm petri dish 50 mm below it, on an electric balance; measured three times per
  size range. The paper's "±" is read as one standard deviation of the three repeats. The funnel's
  own dimensions are drawn in its Fig. 2(b) but not given in the text, so they are left to the
  default.
observations:
  - id: repose-45-75-exp
    observable: angle_of_repose
    conditions:
      range: [45.0e-6, 75.0e-6]
    setup:
      method: funnel
      funnel_height: 0.05
      dish_radius: 0.03
    value: 25.6
    uncertainty: 0.7
    unit: deg
    source: >-
      paper Sect. 3.1, the sentence after Table 1: "for which the angle of repose was measured at
      25.6° ± 0.7°, 26.2° ± 0.2°, and 25.7° ± 0.3°, respectively" (first value, 45-75 µm); three
      repeats (Sect. 2.1: "measured three times for each powder classification"), ± read as their
      standard deviation; set-up Sect. 2.1: "a petri dish having a 60 mm diameter", "The distance
      between the metal funnel and petri dish was 50 mm"
  - id: repose-75-106-exp
    observable: angle_of_repose
    conditions:
      range: [75.0e-6, 106.0e-6]
    setup:
      method: funnel
      funnel_height: 0.05
      dish_radius: 0.03
    value: 26.2
    uncertainty: 0.2
    unit: deg
    source: >-
      paper Sect. 3.1, the sentence after Table 1: "for which the angle of repose was measured at
      25.6° ± 0.7°, 26.2° ± 0.2°, and 25.7° ± 0.3°, respectively" (second value, 75-106 µm); three
      repeats (Sect. 2.1), ± read as their standard deviation; set-up Sect. 2.1 (60 mm dish, funnel
      50 mm above it)
  - id: repose-106-150-exp
    observable: angle_of_repose
    conditions:
      range: [106.0e-6, 150.0e-6]
    setup:
      method: funnel
      funnel_height: 0.05
      dish_radius: 0.03
    value: 25.7
    uncertainty: 0.3
    unit: deg
    source: >-
      paper Sect. 3.1, the sentence after Table 1: "for which the angle of repose was measured at
      25.6° ± 0.7°, 26.2° ± 0.2°, and 25.7° ± 0.3°, respectively" (third value, 106-150 µm); three
      repeats (Sect. 2.1), ± read as their standard deviation; set-up Sect. 2.1 (60 mm dish, funnel
      50 mm above it)
