# Parameters of workspace_guard. UNITS: SI (m, rad).
# Use: workspace_guard --ros-args --params-file config/workspace_guard.yaml
/**/workspace_guard:
  ros__parameters:
    geometry_file: ""                 # "" = nominal MOOG FCS 5000E; load a calibrated one to move the limits with it
    base_joint_half_angle: 0.6981     # rad (40 deg): Cardan joint cone half-angle about the leg direction at home
    platform_joint_half_angle: 0.6981 # rad (40 deg)
    leg_diameter: 0.15                # m: legs as cylinders; least distance between leg axes
    min_singular_value: 0.05          # singularity margin on the length-normalised Jacobian
    envelope_enabled: false           # user envelope (e.g. the inscribed cylinder of `hexapod workspace --tilt 10`)
    envelope_centre_xy: [0.0, 0.0]    # m
    envelope_radius: 0.14             # m
    envelope_z_min: 1.13              # m
    envelope_z_max: 1.22              # m
    envelope_max_tilt: 0.1745         # rad (10 deg)
    setpoint_topic: /hexapod/planner/setpoint
    command_topic: /hexapod/driver/command
