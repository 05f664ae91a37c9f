# Robot description of the mobile manipulator: the paper's Table 2 plus the
# constants the model needs. SI units throughout (m, kg, kg*m^2, rad, N*m).
# Frames (REP 103/105): base_link is the platform's geometric centre projected
# onto the floor, x forward, y left, z up. Every number cites its source:
#   [T2]   Zhang, Cheng, Jin, Machines 2022, 10, 1222, Table 2 and its footnote.
#   [UR]   Universal Robots, "DH parameters for calculations of kinematics and
#          dynamics" (UR5e row); the same numbers as Table 2.
#   [URD]  ur_description (ROS-Industrial), config/ur5e/joint_limits.yaml.
#   [ASM]  assumption of this package, stated in docs/robot-model.md.
arm:
  # Standard (classic) Denavit-Hartenberg, as Universal Robots publishes it:
  # T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i). Table 2 is written in this
  # convention, not in the modified DH of Eq. 4-5 (see docs/paper-mapping.md).
  joint_names: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
                wrist_1_joint, wrist_2_joint, wrist_3_joint]
  dh:
    theta_offset: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]            # [T2]
    a: [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0]                 # [T2][UR]
    d: [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996]           # [T2][UR]; T2 prints d4 = 0.133
    alpha: [1.5707963267948966, 0.0, 0.0, 1.5707963267948966, -1.5707963267948966, 0.0]  # [T2][UR]
  mass: [3.761, 8.058, 2.846, 1.37, 1.3, 0.365]             # [T2][UR]
  # Centre of mass of link i in DH frame i [T2][UR].
  center_of_mass:
    - [0.0, -0.02561, 0.00193]
    - [0.2125, 0.0, 0.11336]
    - [0.15, 0.0, 0.0265]
    - [0.0, -0.0018, 0.01634]
    - [0.0, 0.0018, 0.01634]
    - [0.0, 0.0, -0.001159]
  # Table 2 gives no inertia tensors. Each link is approximated by a uniform
  # solid cylinder about its centre of mass [ASM]: radius and length from the
  # UR5e's outer dimensions, axis along the DH frame axis the link extends in.
  inertia_cylinder:
    radius: [0.060, 0.054, 0.045, 0.040, 0.040, 0.032]
    length: [0.150, 0.425, 0.392, 0.120, 0.120, 0.040]
    axis: [z, x, x, z, z, z]
  # Rotor inertia reflected through each joint's ~100:1 harmonic drive (pinocchio's armature), added
  # to H(q)'s diagonal [ASM: UR5e-class rotors of ~3.4e-5 (size 3) and ~7e-6 (size 1) kg*m^2 times 101^2].
  rotor_inertia: [0.35, 0.35, 0.35, 0.07, 0.07, 0.07]
  position_limit: [6.283185307179586, 6.283185307179586, 3.141592653589793,
                   6.283185307179586, 6.283185307179586, 6.283185307179586]  # [URD] +-
  velocity_limit: [3.14159, 3.14159, 3.14159, 3.14159, 3.14159, 3.14159]       # [URD] rad/s
  effort_limit: [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]                       # [URD] N*m
  # The arm's home posture [ASM: elbow up, the flange pointing down in front of the platform]: where the
  # fake hardware starts, what the planner's posture task draws the redundancy to, and where plain SMC's
  # constant inertia is taken (each node's parameter may override it; empty there means this).
  home_posture: [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]                 # rad
  # Arm base (DH frame 0) in base_link: on the platform's top face, forward of
  # centre, rotated so that the arm's x axis points backwards as on a UR base
  # flange mounted with its cable to the rear [ASM].
  mount:
    xyz: [0.30, 0.0, 0.35]
    rpy: [0.0, 0.0, 3.141592653589793]
  # Tool centre point in DH frame 6 (flange) [ASM: bare flange].
  tcp:
    xyz: [0.0, 0.0, 0.0]
    rpy: [0.0, 0.0, 0.0]

platform:
  mass: 36.7                               # [T2] kg, body including wheels
  center_of_mass: [0.0, -0.0312, 0.0463]   # [T2] m, in the body frame of T2
  length: 1.25                             # [T2] m, along x
  width: 0.625                             # [T2] m, along y
  height: 0.35                             # [T2] m, floor to top face
  # Wheel contact points sit at (+-half_wheelbase, +-half_track) in base_link.
  # The paper's W and L are these half-distances (Eq. 1, see docs) [ASM].
  half_wheelbase: 0.45                     # [ASM] m, L in Eq. 1
  half_track: 0.25                         # [ASM] m, W in Eq. 1
  wheel_radius: 0.0825                     # [T2] m, diameter 0.165
  wheel_mass: 1.5                          # [ASM] kg, solid disc of 165 mm mecanum wheel
  wheel_width: 0.06                        # [ASM] m, for the URDF visual
  # Wheel order A-D of Eq. 1: front-left, rear-left, rear-right, front-right
  # (counter-clockwise seen from above); rollers in the X (O-) arrangement.
  wheel_names: [wheel_front_left_joint, wheel_rear_left_joint,
                wheel_rear_right_joint, wheel_front_right_joint]
  wheel_viscous_friction: [0.02, 0.02, 0.02, 0.02]   # [ASM] N*m*s/rad, f_i in Eq. 9
  rolling_resistance_coefficient: 0.015              # [ASM] mu in Eq. 9, rubber on concrete
  wheel_effort_limit: 6.0                            # [ASM] N*m, 100 W hub motor peak
  wheel_velocity_limit: 30.0                         # [ASM] rad/s (2.5 m/s)

gravity: [0.0, 0.0, -9.81]
