# tune pid + feed-forward on docs/results/identified_arm.yaml: PSO 30 particles x 30 generations, seed 0; training J 3.541 -> 0.4614; held-out J 3.574 -> 0.4916
/**/hybrid_controller:
  ros__parameters:
    law: pid
    smc:
      alpha: 20.0
      beta: 20.0
      gamma: 1.8
      rho: 0.7777777777777778
      k0: 35.0
      kp: 39.0
      kd: 0.1
      boundary_layer: 0.5
      epsilon: 0.001
      integral_gain: 0.0
      integral_limit: 0.2
      error_rate_filter: 0.0
    pid:
      kp:
      - 245.47341117606547
      - 245.47341117606547
      - 245.47341117606547
      - 245.47341117606547
      - 7364.202335281964
      - 7364.202335281964
      - 4909.4682235213095
      - 981.8936447042619
      - 981.8936447042619
      - 736.4202335281964
      ki:
      - 500.0
      - 500.0
      - 500.0
      - 500.0
      - 30000.0
      - 30000.0
      - 20000.0
      - 4000.0
      - 4000.0
      - 3000.0
      kd:
      - 1.5887037790025282
      - 1.5887037790025282
      - 1.5887037790025282
      - 1.5887037790025282
      - 47.661113370075846
      - 47.661113370075846
      - 31.774075580050564
      - 6.354815116010113
      - 6.354815116010113
      - 4.766111337007585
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
      derivative_filter: 0.0002943103160161053
      feedforward: true
    feedback_inertia: eq11
