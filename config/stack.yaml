# The stack as separate processes on the fake hardware (mission, sim, the multi-process tests). Each node
# is started with its own config/<node>.yaml, then this file, then the run's own overrides
# (mobmanip_ros.ros.launcher.stack_commands), over the cross-process CAN bus (python-can interface "unix",
# loopback only); each run gets channels of its own.
#
# So it runs as the robot does: 250 Hz, the paper's sliding-mode gains with config/hybrid_controller.yaml's
# extensions (coupled feedback inertia, boundary layer 1.0, surface integral). Measured (bench_realtime,
# mission; docs/performance.md): the five processes use about one core here, 0.01 % late cycles over 60 s
# with a 1.5 m goal, every goal within 1 mm, the arm held within 1 mrad.
/**:
  ros__parameters:
    can_interface: unix
    initial_state: inactive      # each process configures itself; the launcher activates them, drives first
# Real-time scheduling (control/realtime.py): SCHED_FIFO for every process on the torque path, the fake
# drives highest (on the robot they are the drives' own firmware), then the controller (ros2_control's
# default, 50) and the state nodes. Refused without CAP_SYS_NICE / an rtprio limit: a warning. The planner
# stays under the normal scheduler: it is the outer loop (a late step costs accuracy, not safety), and at
# FIFO its start-up and catch-up bursts took whole cores for seconds, long enough for the kernel's RT
# throttling to stall the drives past their watchdog (seen with two stacks on this 2-core machine).
/**/fake_hardware:
  ros__parameters:
    realtime_priority: 60
/**/hybrid_controller:
  ros__parameters:
    realtime_priority: 50
/**/wheel_odometry:
  ros__parameters:
    realtime_priority: 45
/**/arm_joint_state:
  ros__parameters:
    realtime_priority: 45
/**/platform_guard:
  ros__parameters:
    realtime_priority: 0         # normal scheduler here: see docs/safety.md (on the robot: 55, above the controller)
/**/task_arbitration:
  ros__parameters:
    realtime_priority: 0         # the outer loop: under the normal scheduler (see the comment above)
