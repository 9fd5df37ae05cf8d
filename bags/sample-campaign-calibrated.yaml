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
  - -1066.4926641742786
  - 127.31336168326243
  - 0.47953752444111447
  leg_2:
  - 422.4659894370566
  - 988.101175257991
  - -0.23508706612567168
  leg_3:
  - 643.8039976571825
  - 860.3868939348648
  - 0.13552724794290238
  leg_4:
  - 644.2337441498879
  - -861.6562219996775
  - 0.29527664020768374
  leg_5:
  - 422.1888637850155
  - -988.2463758400065
  - -0.25980896684714827
  leg_6:
  - -1066.1999308548636
  - -125.89883303643398
  - -0.4154453796188807
platform_joints:
  leg_1:
  - -516.9642707781414
  - 640.6583039851456
  - 0.22259232936472362
  leg_2:
  - -295.68906502949744
  - 766.7556919667092
  - -0.30525413022562675
  leg_3:
  - 814.7030253080168
  - 127.49324933137
  - -0.5439357561269204
  leg_4:
  - 812.1049561185417
  - -126.70524074849926
  - 0.7974280924732957
  leg_5:
  - -296.4091922608516
  - -766.9697624237036
  - -1.2112066897727036
  leg_6:
  - -517.7454533580682
  - -641.2322421110216
  - 1.0403761542871899
leg_length:
  min:
  - 1146.4725394024626
  - 1139.0833561753948
  - 1144.3645094649212
  - 1148.4533283631392
  - 1132.4703891432862
  - 1140.3098426593206
  max:
  - 1655.09903933285
  - 1646.0713941002118
  - 1652.6177687530887
  - 1658.0294073183036
  - 1637.5912160989635
  - 1646.888565512035
actuator_corrections:
  model: real = offset + (1 + gain) * commanded
  offset:
    leg_1: 2.062915
    leg_2: -1.639729
    leg_3: 0.794676
    leg_4: 1.907151
    leg_5: -4.051472
    leg_6: 0.507716
  gain:
    leg_1: 0.0012332675795026686
    leg_2: -0.001992051329100299
    leg_3: 0.0004985419058419382
    leg_4: 0.0031025176282759932
    leg_5: -0.005667663473076149
    leg_6: -0.0027977896600105993
metrology:
  base_frame:
    from: tracker nest frame
    translation_mm:
    - -0.324974754171211
    - 0.1830731447798197
    - -0.19948534593987893
    rotation:
    - - 0.9999998010665119
      - 0.0005134257433365694
      - 0.00036641635177416323
    - - -0.0005132545892757212
      - 0.9999997592198069
      - -0.0004670439537954374
    - - -0.0003666560559375116
      - 0.0004668557960106208
      - 0.9999998238044857
  reflectors_mm:
  - - 550.0041234952395
    - -0.595890962056443
    - 50.187173427883465
  - - -274.8131292837626
    - 475.72470423993576
    - 49.995042845214236
  - - -275.18313574381494
    - -476.27393082947464
    - 50.114019869861075
calibration:
  bag: bags/sample-campaign
  method: 'indirect (48 parameters: A_i, B_i, length offsets, gains; closure least
    squares on the reflector poses)'
  date: '2026-12-15T02:19:28Z'
  method_key: indirect_48
  validation_position_rms_mm: 0.0094
