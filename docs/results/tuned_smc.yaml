# tune smc: PSO 8 particles x 6 generations, seed 0; training J 5.236 -> 4.103; held-out J 4.966 -> 4.71
/**/hybrid_controller:
  ros__parameters:
    mode: smc
    alpha: 47.194286336276306
    beta: 25.20137652014156
    gamma: 1.392649611511286
    rho: 0.7813112232834969
    k0: 38.287886897142826
    kp: 18.907001685044875
    kd: 0.1
    boundary_layer: 0.5
    epsilon: 0.001
    pid_kp:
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
    pid_ki:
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
    pid_kd:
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
    pid_integral_limit:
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
    smc_inertia_posture:
    - 0.0
    - -1.5708
    - 1.5708
    - -1.5708
    - -1.5708
    - 0.0
