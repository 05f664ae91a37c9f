# fake_hardware: the simulated robot on the CAN bus. Its "true" robot differs on purpose from the
# controller's nominal model: a 1.5 kg payload at the flange and joint friction the model lacks.
/**/fake_hardware:
  ros__parameters:
    can_interface: socketcan
    wheel_bus_channel: can0
    arm_bus_channel: can1
    control_rate: 250.0                 # Hz, feedback frames per drive
    physics_step: 0.004                 # s, largest integration sub-step (one per 250 Hz period)
    # initial_arm_positions: rad; left out: robot.yaml's arm.home_posture
    initial_base_pose: [0.0, 0.0, 0.0]  # x m, y m, yaw rad in odom
    slip_ratio: [0.8, 0.8, 0.8, 0.8]    # Eq. 14 ratio per wheel inside the slip windows
    slip_windows: []                    # [start, end, start, end, ...] s of sim time; paper: [50, 100, 200, 250]
    slip_noise_std: 0.0                 # std of random extra slip per wheel and feedback cycle
    position_noise_std: 0.0             # rad, on encoder positions
    velocity_noise_std: 0.0             # rad/s
    current_noise_std: 0.0              # A
    feedback_latency: 0.0               # s, from the plant to the bus
    drop_probability: 0.0               # chance a feedback frame is lost
    seed: 1
    payload_mass: 1.5                   # kg
    payload_com: [0.0, 0.0, 0.05]       # m, flange frame
    arm_viscous_friction: [0.8, 0.8, 0.6, 0.2, 0.2, 0.2]    # N*m*s/rad
    arm_coulomb_friction: [1.5, 1.5, 1.0, 0.4, 0.4, 0.4]    # N*m
    calibration_mass: 0.0               # kg, known extra flange mass for a current calibration run
    calibration_com: [0.08, 0.0, 0.05]  # m, flange frame
    # The drives' true Eq. 38, relative to drives.yaml (wheels A-D, then the arm): the datasheet K_id is a
    # few % off and there is a small offset, as on real drives; identify --payload-bag recovers them.
    torque_constant_scale: [1.0, 1.0, 1.0, 1.0, 1.06, 0.95, 1.04, 0.93, 1.05, 0.97]
    torque_offset_error: [0.0, 0.0, 0.0, 0.0, 0.8, -0.6, 0.5, 0.1, -0.15, 0.1]   # N*m
    ground_truth_rate: 50.0             # Hz
