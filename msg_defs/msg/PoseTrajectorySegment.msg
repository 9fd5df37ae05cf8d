# A piece of a validated, timed platform trajectory, handed over ahead of the clock (SI units).
# /hexapod/planner/trajectory: trajectory_planner -> workspace_guard, which checks every sample, converts
# the segment to leg space and forwards it whole (LegTrajectorySegment) or refuses it whole.
# header.stamp: the time time_from_start = 0 refers to (the node clock); header.frame_id: the base frame.
std_msgs/Header header
uint64 trajectory_id              # one motion (a goal); segments of one motion share it
uint32 sequence                   # 0, 1, 2, ... within the motion
uint8 APPEND = 0                  # queued after the previous segment of the motion
uint8 REPLACE = 1                 # replaces the queue from its first sample on (a stop along the path)
uint8 mode
bool last                         # the motion ends (at rest) with the last sample of this segment
float64[] time_from_start         # s, increasing, one per sample
geometry_msgs/Pose[] poses        # platform frame in the base frame, one per sample
geometry_msgs/Twist[] twists      # velocity of the platform origin P and angular velocity, base frame
