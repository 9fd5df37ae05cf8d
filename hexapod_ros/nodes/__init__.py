"""rclpy nodes: parameters, topics, services and actions; every computation is in hexapod_ros.core."""
