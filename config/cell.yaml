# The simulated cell: parameters of the four nodes in one ROS 2 parameters file. UNITS: SI (m, rad, s, Hz, N).
# `hexapod cell` starts each node with `--ros-args --params-file config/cell.yaml`; every node reads its
# own section (keys `/**/<node>`: in any namespace). On a ROS install: ros2 run hexapod_ros <node> --ros-args --params-file <this file>.
/**/kinematics_server:
  ros__parameters:
    geometry_file: ""                 # "" = nominal MOOG FCS 5000E (the controller's model)
    marker_rate: 10.0                 # Hz, /hexapod/markers (MarkerArray for RViz / Foxglove)
    max_pose_rate: 50.0               # Hz of /hexapod/platform_pose in the cell (FK costs CPU every joint state; 0 = all)
/**/workspace_guard:
  ros__parameters:
    geometry_file: ""
    base_joint_half_angle: 0.6981     # rad (40 deg)
    platform_joint_half_angle: 0.6981 # rad (40 deg)
    leg_diameter: 0.15                # m
    min_singular_value: 0.05
    envelope_enabled: false
    driver_connect_timeout: 5.0       # s a checked segment waits for the driver's subscription (discovery), then is dropped
/**/trajectory_planner:
  ros__parameters:
    geometry_file: ""
    sample_rate: 100.0                # Hz, samples of the handed-over trajectory (the driver interpolates them at its 1 kHz servo)
    segment_duration: 0.5             # s of trajectory per segment (planner -> guard -> driver: about 2 messages a second)
    queue_ahead: 1.5                  # s: each segment is sent this far ahead of its time (the stall the cell rides through)
    start_delay: 0.3                  # s from sending a motion to its first sample
    guard_connect_timeout: 5.0        # s a goal waits for the guard's subscription to the trajectory topic
    stop_lead: 0.25                   # s ahead of the clock a stop (cancel, path tolerance) replaces the queue
    linear_velocity: 0.05             # m/s (TCP)
    linear_acceleration: 0.25         # m/s^2
    linear_jerk: 2.5                  # m/s^3
    angular_velocity: 0.1             # rad/s
    angular_acceleration: 0.5         # rad/s^2
    angular_jerk: 5.0                 # rad/s^3
    leg_velocity: 0.1                 # m/s
    leg_acceleration: 0.5             # m/s^2
    leg_jerk: 5.0                     # m/s^3 (point-to-point)
    blend_radius: 0.0                 # m, default LINEAR corner blend
    path_tolerance: 0.0005            # m, leg tracking error that aborts a motion
    goal_tolerance: 0.0001            # m
    goal_time_tolerance: 0.5          # s
    work_frame: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # x, y, z (m), phi, theta, sigma (rad) in the base frame
    tool_frame: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # TCP / pivot in the platform frame
/**/joint_driver_sim:
  ros__parameters:
    as_built_file: ""                 # "" = config/as_built_sim.yaml
    autostart: true                   # configure + activate at start-up (lifecycle)
    enable_on_activate: false         # call /hexapod/driver/enable to release the brakes
    servo_rate: 1000.0                # Hz (>= 500)
    batch_period: 0.02                # s: the simulation thread steps the servo periods due every 20 ms (simulated time at servo_rate;
                                      # joint states go out in pairs: each wake-up of a thread costs more CPU than its work)
    idle_batch_period: 0.04           # s: the same at rest (nothing moving, queued or streamed): the idle cell's largest cost
    realtime_priority: 0              # SCHED_FIFO priority of the simulation thread (0 = normal; see README)
    joint_state_rate: 100.0           # Hz (every subscriber pays per message in Python; the servo runs at 1 kHz regardless)
    ground_truth_rate: 20.0           # Hz (for simulated instruments: the tracker measures at rest)
    watchdog_timeout: 0.35            # s without a valid setpoint while moving -> controlled stop + FAULT
    extrapolation_limit: 0.10         # s a late stream is extrapolated before the driver decelerates
    max_setpoint_jump: 0.002          # m
    stop_deceleration: 2.0            # m/s^2
    stop_jerk: 100.0                  # m/s^3
/**/joint_driver_linuxcnc:           # the same drives on LinuxCNC (`hexapod cell --controller linuxcnc`; README)
  ros__parameters:
    as_built_file: ""                 # the machine behind LinuxCNC's simulated drives; "" = config/as_built_sim.yaml
    autostart: true                   # configure + activate at start-up (lifecycle); LinuxCNC must be running
    enable_on_activate: false         # call /hexapod/driver/enable: LinuxCNC's machine on, homed
    stream_lead: 0.1                  # s of samples handed to LinuxCNC ahead (its servo runs at 1 kHz)
    bridge_period: 0.005              # s between the bridge's wake-ups
    rest_bridge_period: 0.04          # s between them at rest (nothing moving, queued, jogged or stopping)
    realtime_priority: 0              # SCHED_FIFO priority of the bridge thread (0 = normal)
    joint_state_rate: 100.0           # Hz, LinuxCNC's joint feedback
    ground_truth_rate: 20.0           # Hz (simulated instruments)
    watchdog_timeout: 0.35            # s
    extrapolation_limit: 0.10         # s
    max_setpoint_jump: 0.002          # m
    stop_deceleration: 2.0            # m/s^2
    stop_jerk: 100.0                  # m/s^3
/**/operator_console:
  ros__parameters:
    host: "127.0.0.1"                 # loopback: this machine only; another address needs the token (README)
    port: 8080                        # TCP
    token_file: ""                    # off loopback every command needs the token: kept in this file (mode 0600), drawn
                                      # into it when absent; "" = $ROS_HOME/hexapod_ros/operator_console.token (~/.ros/...)
                                      # or HEXAPOD_CONSOLE_TOKEN. Never a parameter, never logged (docs/safety.md)
    read_only: false                  # true: monitoring only (STOP still works)
    update_rate: 20.0                 # Hz, the most snapshots a second the page gets (one per driver state; >= 4 Hz)
    work_frame: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # as the planner's: x, y, z (m), phi, theta, sigma (rad)
    tool_frame: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # as the planner's: the pivot of rotation jogs
    jog_linear_speed: 0.01            # m/s
    jog_angular_speed: 0.02           # rad/s
    jog_linear_acceleration: 0.05     # m/s^2
    jog_angular_acceleration: 0.1     # rad/s^2
    jog_max_travel: 0.3               # m (rad) one continuous jog may go before the button is pressed again
    jog_stream_rate: 50.0             # Hz of the jog stream (the guard checks each setpoint)
    jog_lead: 0.1                     # s each setpoint is stamped ahead
    jog_hold_timeout: 0.4             # s: the page renews a held jog every 0.1 s; without it the jog stops
    full_rate_signals: false          # true: leg lengths and forces at the joint states' 100 Hz (costs CPU; else 20 Hz)
    bag_dir: "bags"                   # recordings started from the page
    signal_seconds: 600.0             # s of signals kept for the plots and the CSV export
