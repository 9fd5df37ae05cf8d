# The simulated as-built MOOG FCS 5000E: what the machine really is, for joint_driver_sim only.
#
# UNITS: lengths in millimetres (see `units`), mass in kg, gains dimensionless.
# The controller never sees this file: it commands leg lengths on the nominal model
# (moog_5000e.yaml), and the simulator moves the legs of THIS machine.
#
# Magnitudes follow what Blaise, Bonev et al. (2010) measured on the real 5000E:
#   joint centre errors 0.43-2.35 mm (Tables 2 and 3): the norms below span that range;
#   actuator length errors 0.1-0.9 % of length (Table 4; e.g. leg 5 -10.7 mm at 1183.64 mm):
#   real length = offset + (1 + gain) * commanded length, per leg.
# The SIGNS and the split into x, y, z components are our own choice, not the paper's values.
name: simulated as-built MOOG FCS 5000E
units: {length: mm}
nominal_geometry: moog_5000e.yaml     # relative to this file
base_joint_errors:         # as-built minus nominal A_i, base frame, mm   (norm)
  leg_1: [ 0.62, -0.35,  0.28]     # 0.77
  leg_2: [-1.10,  0.85, -0.40]     # 1.45
  leg_3: [ 0.30,  0.25,  0.18]     # 0.43
  leg_4: [ 1.60, -1.25,  1.05]     # 2.29
  leg_5: [-0.45, -0.90,  0.60]     # 1.17
  leg_6: [ 0.95,  0.40, -0.70]     # 1.25
platform_joint_errors:     # as-built minus nominal B_i, platform frame, mm
  leg_1: [-0.80,  0.55,  0.35]     # 1.03
  leg_2: [ 0.40, -0.30, -0.20]     # 0.54
  leg_3: [ 1.85,  1.20, -0.75]     # 2.33
  leg_4: [-0.65,  0.95,  0.45]     # 1.24
  leg_5: [ 0.25,  0.65, -1.30]     # 1.48
  leg_6: [-1.15, -0.70,  0.90]     # 1.62
actuator_errors:           # real = offset + (1 + gain) * commanded; error at 1183.64 mm in brackets
  offset:                  # mm
    leg_1:  2.1            # (+3.5 mm, 0.30 %)
    leg_2: -1.5            # (-3.9 mm, 0.33 %)
    leg_3:  0.8            # (+1.4 mm, 0.12 %)
    leg_4:  1.9            # (+5.6 mm, 0.47 %)
    leg_5: -4.0            # (-10.7 mm, 0.91 %, as Table 4's leg 5)
    leg_6:  0.6            # (-2.7 mm, 0.23 %)
  gain:                    # dimensionless
    leg_1:  0.0012
    leg_2: -0.0020
    leg_3:  0.0005
    leg_4:  0.0031
    leg_5: -0.0057
    leg_6: -0.0028
hard_stop_margin: 3.0      # mm of real travel beyond the nominal stroke ends before the mechanical stop
platform_mass_kg: 2500.0   # platform plus payload
centre_of_mass: [0.0, 0.0, 150.0]   # mm, platform frame
settling:                  # each rod rings on its leg after the nut stops (absent: rigid rods)
  # The leg's share of the platform (platform_mass_kg / 6) on the leg's axial stiffness: 25 Hz is our
  # estimate for a 2.5 t payload on electric legs (ball screws of about 100 N/um in series with the
  # joints, frames and floor: platform modes of large motion bases sit in the tens of Hz, above the
  # ~10 Hz of motion cueing); 3 % damping is bolted steel's (1-5 %). The rod's guide and wiper seals
  # rub with about 10 N: the rod rests within friction / stiffness = 1.0 um of its nut, and a ring
  # dies by 4 x that a cycle. Stiff: the planner's jerk-limited profiles barely excite it (README).
  frequency_hz: 25.0       # Hz, one value or per leg
  damping_ratio: 0.03      # of critical
  guide_friction_n: 10.0   # N, Coulomb (stiction equal)
# Each rod follows its nut within this dead band: a preloaded ball nut has no backlash, what is left is
# the screw's and the coupling's elastic wind-up under the friction torque, a few um on precision
# screws (our estimate; absent: none).
lost_motion: 0.003         # mm, one value or per leg
# The legs grow with the cell's temperature (steel, 11.7 um/m/K; the encoders do not see it). The cell:
# an assembly hall held at 20 +- 2 deg C that warms by 1 K in the first hour after the machine starts
# (the morning's HVAC and the drives' own heat; our assumption), then by 0.5 K in the next. The
# calibration compensates it with the cell's temperature sensor (README, Temperature compensation).
thermal:
  expansion_per_kelvin: 11.7e-6   # 1/K
  reference_c: 20.0               # deg C at which the lengths above hold
  profile_c: [[0, 20.0], [3600, 21.0], [7200, 21.5]]   # [s since the driver started, deg C]
