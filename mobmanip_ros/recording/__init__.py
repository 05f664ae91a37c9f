"""rosbag2-compatible MCAP recording on the mcap library (no rclpy in here: bytes in, files out)."""
