# tune hybrid: PSO 8 particles x 6 generations, seed 0; training J 0.3046 -> 0.2949; held-out J 0.374 -> 0.3495
/**/hybrid_controller:
  ros__parameters:
    mode: hybrid
    alpha: 52.31229607106346
    beta: 37.575774538800935
    gamma: 1.1649566239207965
    rho: 0.9277820623321504
    k0: 15.386479559057928
    kp: 64.99390992202723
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
