# The stack as separate processes on the fake hardware (mission, sim, the multi-process tests). Each node
# is started with its own config/<node>.yaml, then config/sim.yaml, then this file, then the run's own
# overrides (mobmanip_ros.ros.launcher.stack_commands), over the cross-process CAN bus (python-can
# interface "unix", loopback only); each run gets channels of its own.
#
# Rate and gains are still sim.yaml's 100 Hz and softened sliding-mode gains. Measured here with the
# paper's 250 Hz and gains: fake_hardware 40 %, task_arbitration 43 %, hybrid_controller 37 %,
# wheel_odometry 19 %, arm_joint_state 17 % of a core, 1.56 cores in all on this 2-core machine; the
# feedback goes stale and the arm limit-cycles. docs/performance.md has the figures.
/**:
  ros__parameters:
    can_interface: unix
