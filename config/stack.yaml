# The stack as separate processes on the fake hardware (mission, sim, the multi-process tests): each node
# is started with its own config/<node>.yaml, then this file, then the run's own overrides. Every node runs
# at the paper's 250 Hz with the package's default (the paper's §5) sliding-mode gains, over the
# cross-process CAN bus (python-can interface "unix", loopback only). The channels here are placeholders:
# each run gets channels of its own (mobmanip_ros.ros.launcher.stack_commands).
/**:
  ros__parameters:
    can_interface: unix
    wheel_bus_channel: sim_wheels
    arm_bus_channel: sim_arm
    control_rate: 250.0
