"""rclpy nodes: thin adapters from topics and CAN frames to the core."""
