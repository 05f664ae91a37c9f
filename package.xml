<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mobmanip_ros</name>
  <version>0.1.0</version>
  <description>
    Whole-body control of a four-mecanum-wheel mobile manipulator with a UR5e-class arm:
    null-space task arbitration and hybrid (dynamic feed-forward + sliding-mode) torque control,
    after Zhang, Cheng and Jin, Machines 2022, 10, 1222. Motors on CAN (ODrive CAN Simple).
  </description>
  <maintainer email="mobmanip@example.com">mobmanip_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key resolves in rosdistro for Jazzy on Ubuntu Noble; where and how is in
       test/rosdep_keys.yaml, which test/test_package_metadata.py checks this list against.
       No rmw is named: the middleware is the user's choice (RMW_IMPLEMENTATION), not the package's.
       No buildtool_depend either: ament_python is a build type (export below), not a rosdep key. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>joint_state_publisher</exec_depend>
  <exec_depend>diagnostic_aggregator</exec_depend>
  <!-- launch/*.launch.yaml: `ros2 launch` and its YAML front end -->
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>launch_yaml</exec_depend>
  <!-- pinocchio: a ROS package of its own in jazzy/distribution.yaml (ros-jazzy-pinocchio) -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <!-- no apt package of cantools or mcap: rosdep's pip keys. mcap-ros2-support pulls mcap (with lz4 and
       zstandard, which bag_recover uses); there is no key for mcap alone. -->
  <exec_depend>python3-cantools-pip</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <!-- what the tests run: scripts/test (two at a time), test_colcon_build, test_wheel_install. Dask
       (test_cluster) has no rosdep key: that test skips with the reason when it is absent. -->
  <test_depend>python3-pytest-xdist</test_depend>
  <test_depend>python3-colcon-common-extensions</test_depend>
  <test_depend>python3-pip</test_depend>
  <test_depend>python3-wheel</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
