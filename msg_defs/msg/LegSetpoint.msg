# One jog / teleoperation setpoint for the drives, as the workspace guard forwards it (SI units):
# /hexapod/driver/command, workspace_guard -> joint driver. Each one passed every tier of the guard.
# header.stamp: the time the setpoint applies to (0 = on arrival).
std_msgs/Header header
# actuator lengths of leg_1 .. leg_6, m (controller units: the model's corrections applied)
float64[6] position
# The workspace guard's seal (core.motion.seal): HMAC-SHA256 over stamp and position, the channel and
# seal_counter, keyed by the cell's secret. The driver refuses an unsealed, wrongly sealed or replayed setpoint.
uint64 seal_counter
uint8[32] seal
