# The sim executable: every node in one process on python-can's in-process virtual buses.
/**:
  ros__parameters:
    can_interface: virtual
    wheel_bus_channel: sim_wheels
    arm_bus_channel: sim_arm
    control_rate: 250.0
