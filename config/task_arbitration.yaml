# task_arbitration: null-space task arbitration (paper §3). SI units; frames REP 105.
/**/task_arbitration:
  ros__parameters:
    control_rate: 250.0
    status_rate: 10.0
    odom_frame: odom
    max_goal_age: 5.0            # s; 0 accepts any stamp
    max_goal_future: 0.5         # s of clock skew a goal's stamp may lead the node's clock by
    max_goal_distance: 10.0      # m, workspace bound: goal from the platform's current position (horizontal)
    keep_out_margin: 0.05        # m around the platform body (robot.yaml length x width x height)
    rejection_warn_time: 3.0     # s the status stays WARN after a rejection or a failed callback
    controller_tracking_topic: hybrid_controller/tracking   # std_msgs/Bool, relative; "" = do not wait for a controller
    controller_tracking_timeout: 0.5   # s
    max_state_age: 0.1           # s
    resync_threshold: 0.2        # rad / m
    priority_formulation: successive   # Eq. 24-25 as printed | recursive: exact priority (docs/paper-mapping.md §3)
    tcp_gain: 1.5
    tcp_max_speed: 0.25          # m/s
    orientation_gain: 1.0
    orientation_max_speed: 0.5   # rad/s
    base_gain: 0.8
    base_max_speed: 0.4          # m/s
    base_max_yaw_rate: 0.4       # rad/s
    posture_gain: 0.3
    # posture: the arm posture the redundancy is drawn to; left out: robot.yaml's arm.home_posture
    wheel_max_acceleration: 8.0  # rad/s^2
    joint_max_acceleration: 2.0  # rad/s^2
    velocity_scale: 0.5
    position_tolerance: 0.003    # m
    orientation_tolerance: 0.03  # rad
    base_standoff: 0.75          # m
    reach: 0.7                   # m, Eq. 27 criterion
    reach_hysteresis: 0.1
    mu_max: 400.0                # Eq. 28 criterion
    mu_hysteresis: 100.0
    max_tcp_time: 20.0           # s, motion-time criterion
    psi_rate: 1.0                # 1/s
    localization_topic: ""       # nav_msgs/Odometry of an external localisation; "" = wheel odometry only
    traction_time_constant: 0.3  # s, low-pass of the traction estimate (core/traction.py)
