"""CAN hardware layer: ODrive CAN Simple codec, drive layout, bus factory and feedback tracking (no rclpy)."""
