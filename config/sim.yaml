# The one-process composition (`sim --one-process`, `mission --one-process`, the test harness, `excite`):
# every node in ONE Python process on python-can's in-process virtual buses. The separate processes
# (`sim`, `mission`, the launch files) do not use this file: they run each node's own config at the
# paper's 250 Hz (config/stack.yaml). Measured on this 2-core machine (docs/performance.md,
# bench_realtime): one process at 250 Hz achieves 181 Hz with 37 % of its cycles late and 7-340 ms from
# a CAN frame to its topic, as all nodes share one GIL. So the composition runs at 100 Hz, with the
# sliding-mode gains softened for its ~10 ms feedback-to-torque latency: the paper's gains limit-cycle
# there (offline check in test/test_closed_loop_offline.py). The surface integral (an extension beyond the
# paper, core/sliding_mode.py) holds the fake's payload: 42.6 mrad on wrist_1 without it, 0.56 with it
# (offline, 100 Hz, 10 ms).
/**:
  ros__parameters:
    can_interface: virtual
    wheel_bus_channel: sim_wheels
    arm_bus_channel: sim_arm
    control_rate: 100.0
    initial_state: active        # the composition brings its managed nodes up at start, drives first
/**/fake_hardware:
  ros__parameters:
    physics_step: 0.005          # (its true robot, payload to Eq. 38, is config/fake_hardware.yaml's: the defaults)
/**/hybrid_controller:
  ros__parameters:
    feedback_inertia: coupled    # as config/hybrid_controller.yaml; with Eq. 11's the loop chatters at 10 ms
    smc:
      alpha: 8.0
      beta: 8.0
      k0: 15.0
      kp: 15.0
      boundary_layer: 1.0
      epsilon: 0.01
      integral_gain: 100.0       # 1/s^2: zeta = 1.5 against K0/Phi + kp = 30 1/s
    max_reference_age: 0.1       # s: the shared executor can stall a 10 ms timer for tens of ms
    max_sample_gap: 0.045        # s: likewise its receive threads (one GIL); the robot's 0.02 would hold often
    # No start-up settling here (docs/safety.md): it needs 0.5 mrad held for 10 samples, which these soft gains
    # reach ~1.2 s after each arming (offline, 100 Hz, 10 ms; 7 mrad of wrist_1 sag meanwhile), and the
    # composition's planner is up before the drives arm, so the sag it prevents (a planner silent for 1.75 s
    # after arming, issue 20) did not occur here: 0.0 mrad over the issue's one-process start-ups.
    settle_timeout: 0.0
    # PID (excite's law): the arm's gains are half the robot's (core/controller_settings.PidGains). Offline on an
    # excitation at 100 Hz the robot's gains are stable up to 10 ms of latency and diverge at 20 ms (the wrists at
    # 10 rad/s; this composition's cycles come up to 20-30 ms apart); halved, the joints stay below 1.6 rad/s at
    # 20 ms (tracking within 40 mrad RMS), not at 30 ms (a third would, at 70 mrad:
    # test_identification_loop.py).
    pid:
      kp: [20.0, 20.0, 20.0, 20.0, 300.0, 300.0, 200.0, 40.0, 40.0, 30.0]
      ki: [5.0, 5.0, 5.0, 5.0, 150.0, 150.0, 100.0, 20.0, 20.0, 15.0]
      kd: [2.0, 2.0, 2.0, 2.0, 30.0, 30.0, 20.0, 4.0, 4.0, 3.0]
/**/task_arbitration:
  ros__parameters:
    max_state_age: 0.15
