"""The paper's mathematics: numpy and pinocchio only, no ROS, CAN or MCAP."""
