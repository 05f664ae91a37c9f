# The robot: every node of the stack on the drives' CAN buses (socketcan), each its own process, plus
# robot_state_publisher with the package's URDF. `ros2 launch mobmanip_ros robot.launch.yaml`.
# The drive nodes are lifecycle nodes that configure themselves at start (buses open, drives idle); nothing
# arms a motor until hybrid_controller is activated: by hand (`ros2 lifecycle set /hybrid_controller
# activate`, or `ros2 run mobmanip_ros mobmanip_activate`), or here with activate:=true (docs/safety.md).
# test/test_launch_files.py checks this file statically.
launch:
- arg: {name: namespace, default: "", description: "namespace of this robot's topics (e.g. /robot1)"}
- arg: {name: wheel_bus, default: can0, description: "socketcan interface of the wheel drives"}
- arg: {name: arm_bus, default: can1, description: "socketcan interface of the arm drives"}
- arg: {name: activate, default: "false",
        description: "activate the managed nodes in order once configured (true: the drives arm with no operator)"}
- arg: {name: params_file, default: "$(find-pkg-share mobmanip_ros)/config/robot_params.yaml",
        description: "site parameters, applied after the package's (the real-time priorities are here)"}

- node:
    pkg: mobmanip_ros
    exec: wheel_odometry
    namespace: $(var namespace)
    param:
    - {name: can_interface, value: socketcan}
    - {name: wheel_bus_channel, value: $(var wheel_bus)}
    - {name: arm_bus_channel, value: $(var arm_bus)}
    - {from: $(var params_file)}
- node:
    pkg: mobmanip_ros
    exec: arm_joint_state
    namespace: $(var namespace)
    param:
    - {name: can_interface, value: socketcan}
    - {name: wheel_bus_channel, value: $(var wheel_bus)}
    - {name: arm_bus_channel, value: $(var arm_bus)}
    - {from: $(var params_file)}
- node:
    pkg: mobmanip_ros
    exec: task_arbitration
    namespace: $(var namespace)
    param:
    - {from: $(find-pkg-share mobmanip_ros)/config/task_arbitration.yaml}
    - {from: $(var params_file)}
- node:
    pkg: mobmanip_ros
    exec: hybrid_controller
    namespace: $(var namespace)
    param:
    - {from: $(find-pkg-share mobmanip_ros)/config/hybrid_controller.yaml}
    - {name: can_interface, value: socketcan}
    - {name: wheel_bus_channel, value: $(var wheel_bus)}
    - {name: arm_bus_channel, value: $(var arm_bus)}
    - {from: $(var params_file)}
- node:
    pkg: mobmanip_ros
    exec: platform_guard
    namespace: $(var namespace)
    param:
    - {name: can_interface, value: socketcan}
    - {name: wheel_bus_channel, value: $(var wheel_bus)}
    - {from: $(var params_file)}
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
    if: $(var activate)
