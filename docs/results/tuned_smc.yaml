# tune smc: PSO 30 particles x 30 generations, seed 0; training J 47.13 -> 1.073; held-out J 31.99 -> 1.101
/**/hybrid_controller:
  ros__parameters:
    law: smc
    smc:
      alpha: 59.97138122141256
      beta: 22.695314214498673
      gamma: 1.1521440087624772
      rho: 0.94961417513622
      k0: 54.32460456421334
      kp: 29.777259417898623
      kd: 0.1
      boundary_layer: 8.717137202803872
      epsilon: 0.03837060511007345
      integral_gain: 998.8775911495749
      integral_limit: 0.2
      error_rate_filter: 0.008162843539555882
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
