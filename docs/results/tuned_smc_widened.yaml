# tune smc on the nominal model: PSO 30 particles x 30 generations, seed 0; training J 46.93 -> 0.9508; held-out J 31.95 -> 0.982
/**/hybrid_controller:
  ros__parameters:
    law: smc
    smc:
      alpha: 200.0
      beta: 9.283431281216261
      gamma: 1.3190437631616962
      rho: 0.8238762612867057
      k0: 57.064624697421934
      kp: 39.14010460607518
      kd: 0.1
      boundary_layer: 22.505283426342434
      epsilon: 0.16798286454804562
      integral_gain: 1752.4073980613389
      integral_limit: 0.2
      error_rate_filter: 0.005460385040346651
    pid:
      kp:
      - 20.0
      - 20.0
      - 20.0
      - 20.0
      - 600.0
      - 600.0
      - 400.0
      - 80.0
      - 80.0
      - 60.0
      ki:
      - 5.0
      - 5.0
      - 5.0
      - 5.0
      - 300.0
      - 300.0
      - 200.0
      - 40.0
      - 40.0
      - 30.0
      kd:
      - 2.0
      - 2.0
      - 2.0
      - 2.0
      - 60.0
      - 60.0
      - 40.0
      - 8.0
      - 8.0
      - 6.0
      integral_limit:
      - 2.0
      - 2.0
      - 2.0
      - 2.0
      - 40.0
      - 40.0
      - 30.0
      - 8.0
      - 8.0
      - 8.0
      derivative_filter: 0.0
      feedforward: false
    feedback_inertia: eq11
