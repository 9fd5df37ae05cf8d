# Nominal geometry of the MOOG FCS 5000E motion base (Blaise, Bonev et al. 2010, Table 1).
#
# UNITS: every length in this file is in millimetres (see `units`); the loader converts to metres.
# Frames: base frame origin at the barycentre of the A_i, z up; platform frame origin P at the
# barycentre of the B_i, z along the platform normal. Leg i joins base joint A_i to platform joint B_i.
#
# CORRECTION of Table 1: the paper prints B1 = (516.382, 640.334) and B6 = (516.382, -640.334).
# With those values the horizontal span of leg 1, |A1 - B1| in the xy plane, is 1664 mm, longer than
# the longest leg (1651 mm), so the nominal platform could not even be assembled level. The other
# joints have three-fold symmetry (platform pairs at 0 deg and +-120 deg, base pairs at 180 deg and
# +-60 deg; every |A_i| = 1074.3 mm, every |B_i| = 822.6 mm); that symmetry, and every leg's reach,
# hold only with B1 = (-516.382, 640.334) and B6 = (-516.382, -640.334), which are used here.
# With them, all legs at 1397 mm (mid-stroke) put P at z = 1176.9 mm.
name: MOOG FCS 5000E nominal (Table 1, B1/B6 x-sign corrected)
units:
  length: mm
base_joints:        # A_i in the base frame
  leg_1: [-1066.8,    127.0,   0.0]
  leg_2: [  423.418,  987.298, 0.0]
  leg_3: [  643.382,  860.298, 0.0]
  leg_4: [  643.382, -860.298, 0.0]
  leg_5: [  423.418, -987.298, 0.0]
  leg_6: [-1066.8,   -127.0,   0.0]
platform_joints:    # B_i in the platform frame
  leg_1: [ -516.382,  640.334, 0.0]
  leg_2: [ -296.418,  767.334, 0.0]
  leg_3: [  812.8,    127.0,   0.0]
  leg_4: [  812.8,   -127.0,   0.0]
  leg_5: [ -296.418, -767.334, 0.0]
  leg_6: [ -516.382, -640.334, 0.0]
leg_length:         # joint centre to joint centre, same for every leg (a per-leg list is accepted)
  min: 1143.0
  max: 1651.0
