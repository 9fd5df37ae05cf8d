# Calibrated geometry from bags/sample-campaign (indirect_48), written by `hexapod calibrate`.
# Frames: the paper's (§3.1): base frame from the measured base joints, platform frame from the
# measured platform joints. Load it as geometry_file in kinematics_server, workspace_guard and
# trajectory_planner; they apply actuator_corrections.
# UNITS: lengths in mm (see units), gains dimensionless, angles nowhere.
name: MOOG FCS 5000E nominal (Table 1, B1/B6 x-sign corrected) (calibrated, indirect_48)
units:
  length: mm
base_joints:
  leg_1:
  - -1066.4951040825792
  - 127.31581219983731
  - 0.4793950309825723
  leg_2:
  - 422.46799784287714
  - 988.0994720771357
  - -0.2390392649374049
  leg_3:
  - 643.8082021038387
  - 860.3796756209218
  - 0.13949480806435074
  leg_4:
  - 644.2314929070669
  - -861.6568319146935
  - 0.2953034614914999
  leg_5:
  - 422.18976891621315
  - -988.2472725122476
  - -0.2604445535170905
  leg_6:
  - -1066.2023576874165
  - -125.89085547095408
  - -0.41470948208392755
platform_joints:
  leg_1:
  - -516.9643901132841
  - 640.6582007829257
  - 0.22308936377740674
  leg_2:
  - -295.6893582458438
  - 766.7565096565393
  - -0.30586462179068435
  leg_3:
  - 814.7024500426365
  - 127.49231654452403
  - -0.5428819593971124
  leg_4:
  - 812.1068376866108
  - -126.70659864787531
  - 0.7963990431670218
  leg_5:
  - -296.40887190715137
  - -766.9686232777168
  - -1.2107580340210422
  leg_6:
  - -517.746667462968
  - -641.231805058397
  - 1.0400162082644244
leg_length:
  min:
  - 1146.4764719511365
  - 1139.0781690474291
  - 1144.351551461399
  - 1148.451698828881
  - 1132.474318693784
  - 1140.3133063442892
  max:
  - 1655.1030593383136
  - 1646.067056718859
  - 1652.6053168681692
  - 1658.0282766113899
  - 1637.5953352728577
  - 1646.893170401654
actuator_corrections:
  model: real = offset + (1 + gain) * commanded
  offset:
    leg_1: 2.06665
    leg_2: -1.646828
    leg_3: 0.780579
    leg_4: 1.904399
    leg_5: -4.047969
    leg_6: 0.508612
  gain:
    leg_1: 0.0012334397385381092
    leg_2: -0.0019903785995475597
    leg_3: 0.0004995382023037363
    leg_4: 0.003103499571867416
    leg_5: -0.0056672901986740114
    leg_6: -0.002795543194163655
metrology:
  base_frame:
    from: tracker nest frame
    translation_mm:
    - -0.3243967308843129
    - 0.18403797362625152
    - -0.20067899833906105
    rotation:
    - - 0.9999997971398054
      - 0.0005182124396205558
      - 0.00037037307600787785
    - - -0.0005180413197383581
      - 0.9999997591098108
      - -0.00046196700280482585
    - - -0.00037061238383618515
      - 0.0004617750405330191
      - 0.999999824705121
  reflectors_mm:
  - - 550.0042423603933
    - -0.5970451295089327
    - 50.18768942879218
  - - -274.81183265355656
    - 475.72558950193525
    - 49.995487773662994
  - - -275.1841929982868
    - -476.2730446718728
    - 50.114297080156526
thermal_compensation:
  model: real = (offset + (1 + gain) * commanded) * (1 + expansion_per_kelvin * (T
    - reference_c))
  expansion_per_kelvin: 1.17e-05
  reference_c: 20.0
calibration:
  bag: bags/sample-campaign
  temperature_compensation:
    min_c: 20.001
    max_c: 20.067
    reference_c: 20.0
    expansion_per_kelvin: 1.17e-05
  method: 'indirect (48 parameters: A_i, B_i, length offsets, gains; closure least
    squares on the reflector poses)'
  date: '2026-12-24T00:59:31Z'
  method_key: indirect_48
  validation_position_rms_mm: 0.0099
