# Where each package.xml dependency key resolves for ROS 2 Jazzy on Ubuntu Noble (rosdep), looked up in
# github.com/ros/rosdistro at commit 8468e88ccd523427f9131e39d2af0938f1c298b2 (2026-08-22).
# source: the rosdistro file that defines the key; noble: what rosdep installs there
# (apt: <package>, pip: <package>, ros: the released ROS package of that repository).
# test/test_package_metadata.py checks package.xml's keys against this list, both ways.
rosdistro_commit: 8468e88ccd523427f9131e39d2af0938f1c298b2
keys:
  rclpy:               {source: jazzy/distribution.yaml, noble: "ros: rclpy"}
  ament_index_python:  {source: jazzy/distribution.yaml, noble: "ros: ament_index"}
  builtin_interfaces:  {source: jazzy/distribution.yaml, noble: "ros: rcl_interfaces"}
  rcl_interfaces:      {source: jazzy/distribution.yaml, noble: "ros: rcl_interfaces"}
  std_msgs:            {source: jazzy/distribution.yaml, noble: "ros: common_interfaces"}
  std_srvs:            {source: jazzy/distribution.yaml, noble: "ros: common_interfaces"}
  sensor_msgs:         {source: jazzy/distribution.yaml, noble: "ros: common_interfaces"}
  geometry_msgs:       {source: jazzy/distribution.yaml, noble: "ros: common_interfaces"}
  nav_msgs:            {source: jazzy/distribution.yaml, noble: "ros: common_interfaces"}
  trajectory_msgs:     {source: jazzy/distribution.yaml, noble: "ros: common_interfaces"}
  diagnostic_msgs:     {source: jazzy/distribution.yaml, noble: "ros: common_interfaces"}
  tf2_msgs:            {source: jazzy/distribution.yaml, noble: "ros: geometry2"}
  lifecycle_msgs:      {source: jazzy/distribution.yaml, noble: "ros: rcl_interfaces"}
  robot_state_publisher: {source: jazzy/distribution.yaml, noble: "ros: robot_state_publisher (launch files)"}
  joint_state_publisher: {source: jazzy/distribution.yaml, noble: "ros: joint_state_publisher 2.4.3-1 (launch files)"}
  diagnostic_aggregator: {source: jazzy/distribution.yaml, noble: "ros: diagnostics (config/diagnostic_aggregator.yaml)"}
  ros2launch:          {source: jazzy/distribution.yaml, noble: "ros: launch_ros 0.26.12-1 (launch files)"}
  launch_yaml:         {source: jazzy/distribution.yaml, noble: "ros: launch 3.4.11-1 (launch files)"}
  pinocchio:           {source: jazzy/distribution.yaml, noble: "ros: pinocchio 4.1.0-1 (ros2-gbp/pinocchio-release)"}
  python3-numpy:       {source: rosdep/python.yaml, noble: "apt: python3-numpy"}
  python3-scipy:       {source: rosdep/python.yaml, noble: "apt: python3-scipy"}
  python3-yaml:        {source: rosdep/python.yaml, noble: "apt: python3-yaml"}
  python3-can:         {source: rosdep/python.yaml, noble: "apt: python3-can"}
  python3-cantools-pip: {source: rosdep/python.yaml, noble: "pip: cantools"}
  mcap-ros2-support:   {source: rosdep/python.yaml, noble: "pip: mcap-ros2-support (requires mcap)"}
  python3-matplotlib:  {source: rosdep/python.yaml, noble: "apt: python3-matplotlib"}
  python3-tqdm:        {source: rosdep/python.yaml, noble: "apt: python3-tqdm"}
  python3-pytest:      {source: rosdep/python.yaml, noble: "apt: python3-pytest"}
  python3-hypothesis:  {source: rosdep/python.yaml, noble: "apt: python3-hypothesis"}
  python3-rosbags-pip: {source: rosdep/python.yaml, noble: "pip: rosbags"}
  python3-pytest-xdist: {source: rosdep/python.yaml, noble: "apt: python3-pytest-xdist"}
  python3-colcon-common-extensions: {source: rosdep/python.yaml, noble: "apt: python3-colcon-common-extensions"}
  python3-pip:         {source: rosdep/python.yaml, noble: "apt: python3-pip"}
  python3-wheel:       {source: rosdep/python.yaml, noble: "apt: python3-wheel"}
