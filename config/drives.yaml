# Motor drives on the CAN buses: ODrive CAN Simple (config/odrive_cansimple.dbc).
# One entry per actuator, in the robot's actuator order (robot.yaml: wheels A-D, then arm joints).
#   bus:          which bus the drive is on ("wheels" or "arm"; each bus is its own CAN channel)
#   node_id:      CAN Simple axis id (0-63), unique per bus
#   gear_ratio:   motor turns per joint turn; drive positions and torques are at the motor
#   torque_constant / torque_offset: K_id and B_id of Eq. 38, joint torque = K_id * I + B_id (N*m/A, N*m)
# Torque constants: wheels, 100 W hub motors ~0.35 N*m/A [assumption]; arm, UR5e-class joints
# behind 101:1 harmonic drives, expressed at the joint [assumption, docs/robot-model.md].
bitrate: 1000000          # bit/s, classical CAN
heartbeat_rate: 10.0      # Hz, per drive (ODrive default 100 ms)
command_timeout: 0.1      # s, drive watchdog: no torque command for this long -> safe state
drives:
  - {bus: wheels, node_id: 0, gear_ratio: 1.0, torque_constant: 0.35, torque_offset: 0.0}
  - {bus: wheels, node_id: 1, gear_ratio: 1.0, torque_constant: 0.35, torque_offset: 0.0}
  - {bus: wheels, node_id: 2, gear_ratio: 1.0, torque_constant: 0.35, torque_offset: 0.0}
  - {bus: wheels, node_id: 3, gear_ratio: 1.0, torque_constant: 0.35, torque_offset: 0.0}
  - {bus: arm, node_id: 0, gear_ratio: 1.0, torque_constant: 11.0, torque_offset: 0.0}
  - {bus: arm, node_id: 1, gear_ratio: 1.0, torque_constant: 11.0, torque_offset: 0.0}
  - {bus: arm, node_id: 2, gear_ratio: 1.0, torque_constant: 11.0, torque_offset: 0.0}
  - {bus: arm, node_id: 3, gear_ratio: 1.0, torque_constant: 3.8, torque_offset: 0.0}
  - {bus: arm, node_id: 4, gear_ratio: 1.0, torque_constant: 3.8, torque_offset: 0.0}
  - {bus: arm, node_id: 5, gear_ratio: 1.0, torque_constant: 3.8, torque_offset: 0.0}
