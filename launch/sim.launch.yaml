# The simulated robot: the same nodes with fake_hardware standing in for the drives, over the
# cross-process `unix` CAN bus (no vcan needed), with each node's config and config/stack.yaml as `sim` and
# the mission use them. `ros2 launch mobmanip_ros sim.launch.yaml`; to send goals from RViz's "2D Goal
# Pose" tool, start with goal_topic:=/goal_pose. The managed nodes configure themselves at start; the
# `activate` step brings them to active in order, the drives first, as the launcher does.
# test/test_launch_files.py checks this file statically.
launch:
- arg: {name: namespace, default: "", description: "namespace of this robot's topics (e.g. /robot1)"}
- arg: {name: wheel_bus, default: sim_wheels, description: "unix CAN channel of the wheel drives"}
- arg: {name: arm_bus, default: sim_arm, description: "unix CAN channel of the arm drives"}
- arg: {name: goal_topic, default: whole_body/goal, description: "where TCP goals come from; /goal_pose: RViz's tool"}

- node:
    pkg: mobmanip_ros
    exec: fake_hardware
    namespace: $(var namespace)
    param:
    - {from: $(find-pkg-share mobmanip_ros)/config/fake_hardware.yaml}
    - {from: $(find-pkg-share mobmanip_ros)/config/stack.yaml}
    - {name: wheel_bus_channel, value: $(var wheel_bus)}
    - {name: arm_bus_channel, value: $(var arm_bus)}
- node:
    pkg: mobmanip_ros
    exec: wheel_odometry
    namespace: $(var namespace)
    param:
    - {from: $(find-pkg-share mobmanip_ros)/config/stack.yaml}
    - {name: wheel_bus_channel, value: $(var wheel_bus)}
    - {name: arm_bus_channel, value: $(var arm_bus)}
- node:
    pkg: mobmanip_ros
    exec: arm_joint_state
    namespace: $(var namespace)
    param:
    - {from: $(find-pkg-share mobmanip_ros)/config/stack.yaml}
    - {name: wheel_bus_channel, value: $(var wheel_bus)}
    - {name: arm_bus_channel, value: $(var arm_bus)}
- node:
    pkg: mobmanip_ros
    exec: task_arbitration
    namespace: $(var namespace)
    param:
    - {from: $(find-pkg-share mobmanip_ros)/config/task_arbitration.yaml}
    - {from: $(find-pkg-share mobmanip_ros)/config/stack.yaml}
    remap:
    - {from: whole_body/goal, to: $(var goal_topic)}
- node:
    pkg: mobmanip_ros
    exec: hybrid_controller
    namespace: $(var namespace)
    param:
    - {from: $(find-pkg-share mobmanip_ros)/config/hybrid_controller.yaml}
    - {from: $(find-pkg-share mobmanip_ros)/config/stack.yaml}
    - {name: wheel_bus_channel, value: $(var wheel_bus)}
    - {name: arm_bus_channel, value: $(var arm_bus)}
- node:
    pkg: mobmanip_ros
    exec: platform_guard
    namespace: $(var namespace)
    param:
    - {from: $(find-pkg-share mobmanip_ros)/config/stack.yaml}
    - {name: wheel_bus_channel, value: $(var wheel_bus)}
# All ten joints for robot_state_publisher: joint_state_publisher merges the arm's joint_states and the
# wheels' wheel_states onto robot/joint_states (in a namespace of its own, so its output is not one of its
# sources), and robot_state_publisher reads that.
- node:
    pkg: joint_state_publisher
    exec: joint_state_publisher
    namespace: $(var namespace)/robot
    param:
    - {name: source_list, value: ["$(var namespace)/joint_states", "$(var namespace)/wheel_states"]}
    - {name: rate, value: 50}
    # Nothing for a joint no source has reported (the state nodes publish once active): no zero-pose arm on /tf.
    - {name: publish_default_positions, value: false}
    - {name: publish_default_velocities, value: false}
    - {name: publish_default_efforts, value: false}
    remap:
    - {from: robot_description, to: $(var namespace)/robot_description}
- node:
    pkg: robot_state_publisher
    exec: robot_state_publisher
    namespace: $(var namespace)
    param:
    - {name: robot_description, value: "$(command 'ros2 run mobmanip_ros mobmanip_export_urdf')"}
    remap:
    - {from: joint_states, to: robot/joint_states}
# The stack's statuses grouped as config/diagnostic_aggregator.yaml says, on /diagnostics_agg.
- node:
    pkg: diagnostic_aggregator
    exec: aggregator_node
    namespace: $(var namespace)
    param:
    - {from: $(find-pkg-share mobmanip_ros)/config/diagnostic_aggregator.yaml}
- node:
    pkg: mobmanip_ros
    exec: mobmanip_activate
    namespace: $(var namespace)
    args: fake_hardware wheel_odometry arm_joint_state hybrid_controller
