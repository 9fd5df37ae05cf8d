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
