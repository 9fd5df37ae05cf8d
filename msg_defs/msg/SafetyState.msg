# Latched safety state of the workspace guard (published TRANSIENT_LOCAL on /hexapod/guard/safety_state).
std_msgs/Header header
# True while setpoints are forwarded; false once a violation stopped the stream (until reset).
bool forwarding
# Violated tiers of the setpoint that stopped the stream (CheckPose VIOLATION_* bits).
uint32 violations
string reason
# The refused setpoint.
geometry_msgs/Pose refused_pose
uint64 forwarded_count
uint64 refused_count
# One motion at a time (core.motion.arbiter): '' at rest, 'stream' (setpoints) or 'trajectory <id>'.
string motion
# STOPs so far (the guard's stop service, or a stop the driver reported): each ends the motion in force.
uint32 stops
string stop_reason
# Setpoints and segments refused as not the cell's motion (a second stream, a stopped trajectory),
# without stopping the motion in force; the last one's reason and, for a segment, its trajectory id.
uint64 motion_refused
string last_refusal
uint64 refused_trajectory_id
