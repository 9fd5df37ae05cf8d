"""hexapod_ros: kinematic characterisation and calibration of a 6-6 hexapod on ROS 2 Jazzy."""

__version__ = "0.1.0"
