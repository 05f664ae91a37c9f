# Site parameters of the real robot, applied after each node's own file by launch/robot.launch.yaml.
# The real-time priorities as config/stack.yaml gives them in the simulation (control/realtime.py; they need
# an rtprio limit or CAP_SYS_NICE, README "Real-time scheduling"); the controller at ros2_control's 50,
# the planner under the normal scheduler (config/stack.yaml says why).
/**/hybrid_controller:
  ros__parameters:
    realtime_priority: 50
/**/wheel_odometry:
  ros__parameters:
    realtime_priority: 45
/**/arm_joint_state:
  ros__parameters:
    realtime_priority: 45
/**/task_arbitration:
  ros__parameters:
    realtime_priority: 0         # the outer loop: under the normal scheduler (see the comment above)
