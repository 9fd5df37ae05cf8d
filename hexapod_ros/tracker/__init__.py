"""Real tracker links (I/O, no rclpy): the T2SA client, and the emulator that serves T2SA and the stream adapter
protocol from the simulated cell's ground truth."""
