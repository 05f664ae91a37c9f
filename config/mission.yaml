# The README's main job: a sequence of TCP goals for the simulated robot, in odom (m).
# The robot starts at the origin, arm in robot.yaml's arm.home_posture (TCP near (0.79, 0.13, 0.84)).
# Orientation: the tool keeps the orientation it starts with.
timeout: 30.0            # s per goal
settle_time: 1.0         # s the TCP must stay reached before the next goal
goals:
  - name: far ahead (platform and arm)
    position: [2.30, 0.13, 0.74]
  - name: to the left and up
    position: [2.30, 0.90, 0.95]
  - name: within reach (arm mostly)
    position: [2.20, 0.80, 0.80]
