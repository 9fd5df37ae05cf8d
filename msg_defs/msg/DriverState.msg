# State of the joint driver (published on /hexapod/driver/state, TRANSIENT_LOCAL, at about 20 Hz and on change). SI.
std_msgs/Header header
uint8 DISABLED = 0   # drives off, brakes holding
uint8 ENABLED = 1    # servoing on the setpoint stream (or holding)
uint8 HOMING = 2     # driver's own move to mid-stroke
uint8 STOPPING = 3   # controlled, jerk-limited deceleration
uint8 FAULT = 4      # stopped after a fault; enable clears it
uint8 state
string state_name
string fault                   # why the last FAULT happened ("" when none)
string lifecycle_state         # unconfigured | inactive | active | finalized
bool moving
float64[6] tracking_error      # m, desired minus measured leg length (controller units)
float64 max_tracking_error     # m, largest |tracking_error| since enable
float64[6] motor_force         # N, drive force on each leg
bool[6] at_hard_stop
uint64 setpoints_accepted
uint64 setpoints_refused
float64 servo_rate             # Hz, measured over the last window
float64 servo_period_jitter_p99  # s, 99th percentile of |period - nominal| over the last window
float64 servo_period_jitter_max  # s
float64[6] position            # m, measured (encoder) leg lengths, controller units
# The leg-space trajectory the driver executes from its queue (LegTrajectorySegment).
uint8 TRAJECTORY_NONE = 0      # no trajectory since enable
uint8 TRAJECTORY_QUEUED = 1    # accepted, waiting for its first sample's time
uint8 TRAJECTORY_RUNNING = 2
uint8 TRAJECTORY_DONE = 3      # its last sample reached; holding there
uint8 TRAJECTORY_ABORTED = 4   # stopped: queue ran dry, refused segment, stop, fault
uint8 trajectory_state
uint64 trajectory_id
float64 trajectory_time        # s along the trajectory (time_from_start of the sample being executed)
float64 trajectory_queued_until  # s along the trajectory: the end of what is queued
float64 trajectory_offset      # s the driver shifted the trajectory by (a first segment that came late)
float64 trajectory_max_tracking_error  # m, largest |desired - measured| since the trajectory started
uint64 segments_accepted
uint64 segments_refused
string trajectory_message      # why it was aborted or a segment refused ("" when none)
# Commands refused because the workspace guard's seal was missing, wrong or replayed (core.motion.seal),
# and the last one's reason: the driver executes only what the guard passed.
uint64 seal_refused
string seal_message
