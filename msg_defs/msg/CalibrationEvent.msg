# What the calibration node is doing (/hexapod/calibration/events, recorded with the run). SI units.
std_msgs/Header header
string run_id
string step                       # register_station | base_joints | platform_joints | actuators | accuracy_check
string event                      # started | pose_reached | measured | completed | failed
uint32 index                      # pose index within the step
uint32 total                      # poses in the step
geometry_msgs/Pose commanded_pose # platform pose commanded (base frame)
float64[6] commanded_legs         # m, the controller's leg lengths at that pose
string message
