# tune smc: PSO 30 particles x 30 generations, seed 0; training J 8.813 -> 2.185; held-out J 9.243 -> 2.245
/**/hybrid_controller:
  ros__parameters:
    law: smc
    smc:
      alpha: 21.64235501036235
      beta: 9.914825344677263
      gamma: 2.0054485805956066
      rho: 0.7697565406942982
      k0: 50.80687854205771
      kp: 12.318500978677632
      kd: 0.1
      boundary_layer: 9.883749901732871
      epsilon: 0.04030520941909645
      integral_gain: 999.3120592313405
      integral_limit: 0.2
      error_rate_filter: 0.0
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
