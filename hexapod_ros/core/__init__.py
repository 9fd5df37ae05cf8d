"""Pure numerical core of hexapod_ros (numpy/scipy only; no rclpy anywhere below this package)."""
