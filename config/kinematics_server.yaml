# Parameters of kinematics_server. UNITS: SI (m, rad, s).
# Use: kinematics_server --ros-args --params-file config/kinematics_server.yaml
#      (on a ROS install: ros2 run hexapod_ros kinematics_server --ros-args --params-file ...)
/**/kinematics_server:
  ros__parameters:
    geometry_file: ""              # geometry YAML; "" = nominal MOOG FCS 5000E (config/moog_5000e.yaml)
    base_frame_id: hexapod_base    # frame_id of /hexapod/platform_pose
    joint_state_topic: /hexapod/joint_states
    pose_topic: /hexapod/platform_pose
    joint_state_reliability: reliable  # or best_effort for best-effort drivers
    fk_tolerance: 1.0e-12          # m, largest leg-length residual at which FK stops
    fk_max_iterations: 30
    marker_rate: 10.0              # Hz of /hexapod/markers (MarkerArray for RViz / Foxglove); 0 = off
