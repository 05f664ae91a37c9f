# The stack as separate processes on the fake hardware (mission, sim, the multi-process tests). Each node
# is started with its own config/<node>.yaml, then config/sim.yaml, then this file, then the run's own
# overrides (mobmanip_ros.ros.launcher.stack_commands), over the cross-process CAN bus (python-can
# interface "unix", loopback only); each run gets channels of its own.
#
# Rate and gains are still sim.yaml's 100 Hz and softened sliding-mode gains (the five processes: 62 % of a
# core here). Measured with the paper's 250 Hz and gains (bench_realtime, mission): goals reached within
# 0.5 mm, hold within 1 mrad, but 108 % of a core on this 2-core machine, 2-8 % late cycles, and chattering
# bursts at the torque limits during platform motion (shoulder_pan RMS 16 N m, peaks 150 N m; 1.6 / 11 N m
# at 100 Hz). docs/performance.md has the figures.
/**:
  ros__parameters:
    can_interface: unix
