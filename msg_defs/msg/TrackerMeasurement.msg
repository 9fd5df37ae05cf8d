# One laser-tracker measurement, published on /tracker/measurements. SI units (m, m^2).
std_msgs/Header header            # stamp: time of the measurement; frame_id: the base frame id
string name                       # point name, given by the client (nest_1, leg_3_ball, platform_reflector_2, ...)
string station                    # station id: the tracker frame changes each time the tracker moves
string source                     # simulated | file | stream
bool valid                        # false: lost beam, or no station registration for point_base
bool registered                   # point_base holds the point in the base frame (station registered)
geometry_msgs/Point point_tracker # in the tracker frame
geometry_msgs/Point point_base    # in the base frame (NaN until the station is registered)
float64[9] covariance_tracker     # 3 x 3, row-major, m^2
float64[9] covariance_base        # 3 x 3, row-major, m^2
string message                    # why not valid, or the source's remark
