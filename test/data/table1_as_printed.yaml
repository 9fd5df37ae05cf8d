# Table 1 of Blaise, Bonev et al. 2010 exactly as printed. UNITS: mm.
# It cannot be assembled: leg 1's horizontal span at a level pose is 1664 mm > 1651 mm max.
# The geometry loader must refuse it (test/test_geometry.py).
name: MOOG FCS 5000E Table 1 exactly as printed (B1, B6 with +x)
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
  leg_1: [  516.382,  640.334, 0.0]
  leg_2: [ -296.418,  767.334, 0.0]
  leg_3: [  812.8,    127.0,   0.0]
  leg_4: [  812.8,   -127.0,   0.0]
  leg_5: [ -296.418, -767.334, 0.0]
  leg_6: [  516.382, -640.334, 0.0]
leg_length:         # joint centre to joint centre, same for every leg (a per-leg list is accepted)
  min: 1143.0
  max: 1651.0
