# tune hybrid on docs/results/identified_arm.yaml: PSO 30 particles x 30 generations, seed 0; training J 6.864 -> 0.2337; held-out J 6.841 -> 0.2668
/**/hybrid_controller:
  ros__parameters:
    law: hybrid
    smc:
      alpha: 160.66047079730714
      beta: 9.591991970445628
      gamma: 1.6504865658694747
      rho: 0.6313687741558183
      k0: 33.94447662169697
      kp: 27.08014999546127
      kd: 0.1
      boundary_layer: 33.70661656445706
      epsilon: 0.06836568714437913
      integral_gain: 0.0
      integral_limit: 0.2
      error_rate_filter: 0.05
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
