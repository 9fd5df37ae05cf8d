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
