# Ground truth of the simulated cell (/hexapod/sim/ground_truth), for SIMULATED INSTRUMENTS ONLY
# (tracker simulator, tests): never use it for control. SI units, nominal base frame.
std_msgs/Header header
bool valid                              # false when the true pose could not be solved
geometry_msgs/Pose platform_pose        # true pose of the platform frame
float64[6] leg_lengths                  # m, true joint-centre distances
float64[6] commanded_equivalent         # m, what an ideal encoder would read (controller units)
geometry_msgs/Point[6] base_joints      # true A_i, base frame
geometry_msgs/Point[6] platform_joints  # true B_i at the pose, base frame
