# tune hybrid: PSO 30 particles x 30 generations, seed 0; training J 6.897 -> 0.4419; held-out J 6.87 -> 0.4709
/**/hybrid_controller:
  ros__parameters:
    law: hybrid
    smc:
      alpha: 60.0
      beta: 2.7915448027579055
      gamma: 1.1450771631034753
      rho: 0.798878888141908
      k0: 19.122988504639864
      kp: 25.097514832791276
      kd: 0.1
      boundary_layer: 10.0
      epsilon: 0.04887268038749834
      integral_gain: 997.8554591698723
      integral_limit: 0.2
      error_rate_filter: 0.007512961251200049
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
    feedback_inertia: eq11
