# A piece of a leg-space trajectory for the drives (SI units): /hexapod/driver/trajectory,
# workspace_guard -> joint_driver_sim. Every sample was checked by the guard. The driver queues the
# segments of a motion and interpolates them (cubic Hermite on positions and velocities) on its own
# clock at the servo rate; a queue that runs dry while moving is a controlled stop and a FAULT.
# trajectory.header.stamp: the time time_from_start = 0 refers to; trajectory.joint_names leg_1..leg_6;
# each point carries positions (actuator lengths, m) and velocities (m/s).
uint64 trajectory_id
uint32 sequence
uint8 APPEND = 0
uint8 REPLACE = 1
uint8 mode
bool last
trajectory_msgs/JointTrajectory trajectory
# The workspace guard's seal (core.motion.seal): HMAC-SHA256 over the content above, the channel and
# seal_counter, keyed by the cell's secret. The driver refuses an unsealed, wrongly sealed or replayed segment.
uint64 seal_counter
uint8[32] seal
