# The cell's tracker targets (the calibration campaign's nests, tooling balls and reflectors). UNITS: m.
# `tracker_ingester` and `calibration` read it through their `target_layout_file` parameter; the calibration
# node records it in the bag (register_station's summary), so `hexapod calibrate` uses the layout of the run.
nests:              # base frame, m: the reference nests that define the base frame (at least 3, not collinear)
  - [1.25, 0.0, 0.02]
  - [-0.625, 1.0825, 0.02]
  - [-0.625, -1.0825, 0.02]
reflectors:         # platform frame, m: the platform reflectors (three: a six-degree-of-freedom target)
  - [0.55, 0.0, 0.05]
  - [-0.275, 0.476, 0.05]
  - [-0.275, -0.476, 0.05]
leg_ball_offset: 0.30   # m from the base joint A_i along leg i: leg_<i>_ball (turns about A_i, paper §3.1)
rod_ball_offset: 0.12   # m from the platform joint B_i along leg i, towards A_i: rod_<i>_ball (paper §3.2)
