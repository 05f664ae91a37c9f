# hybrid_controller: dynamic feed-forward + double-power NTSM (paper §4.2), or plain SMC / PID.
/**/hybrid_controller:
  ros__parameters:
    can_interface: socketcan
    wheel_bus_channel: can0
    arm_bus_channel: can1
    control_rate: 250.0
    law: hybrid                  # hybrid | smc | pid
    identified_parameters: ""    # identify's output file; empty: nominal model
    # Beyond the paper: the feedback's inertia couples arm and platform (core/coupled_inertia.py). Eq. 11's
    # block-diagonal one is up to 2.5x too large in the arm-against-platform modes, and with it the paper's
    # gains chatter from 3 ms of feedback-to-torque latency (offline, the mission's goals); coupled: smooth
    # to 4 ms, a whole 250 Hz period.
    feedback_inertia: coupled    # eq11 | coupled
    smc:                         # Eq. 42-44, paper §5 (the hybrid law's feedback, and plain SMC)
      alpha: 20.0
      beta: 20.0
      gamma: 1.8
      rho: 0.7777777777777778    # 7/9
      k0: 35.0
      kp: 39.0
      kd: 0.1
      boundary_layer: 1.0        # rad/s (not the paper's: it writes sign(s)); >= K0 dt / (1 - kp dt) = 0.167
                                 # at 250 Hz, and (K0/Phi + kp) dt < 1 holds for gaps up to 13.5 ms (3.4 periods)
      epsilon: 0.001             # rad
      # Beyond the paper: the conditional integral of s (core/sliding_mode.py). Without it the layer holds the
      # payload the model lacks only with a standing error (4.4 mrad on wrist_1 at Phi = 1.0, 2.7 at 0.5).
      # k_I = 300 1/s^2 is overdamped (zeta = 2.1) against (K0/Phi + kp) = 74 1/s.
      integral_gain: 300.0       # 1/s^2
      integral_limit: 0.2        # share of each actuator's effort limit it may hold (the fake's 1.5 kg payload:
                                 # up to 7 N m of 150 on shoulder_lift, 2 of 28 on wrist_1)
    max_state_age: 0.05          # s
    max_reference_age: 0.05      # s
    safe_mode: hold              # hold | brake
    initial_state: inactive      # lifecycle: buses open, drives idle until activated; a restart never arms itself
