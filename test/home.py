"""The arm's home posture from the package's robot description, for tests with and without ROS (``harness``
imports rclpy; the ROS-free tests of ``scripts/test --compat`` take it from here)."""
from __future__ import annotations

from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.resources import config_file

HOME = load_robot_config(config_file("robot.yaml")).arm.home_posture
"""rad, the six arm joints."""
