# diagnostic_aggregator's analyzers for this stack (ros2 run diagnostic_aggregator aggregator_node
# --ros-args --params-file .../diagnostic_aggregator.yaml): every status the nodes publish on /diagnostics
# is named "<node>: <task>", as diagnostic_updater names them ("/<ns>/<node>: <task>" when namespaced, as its
# use_fqn does: hence "contains", not "startswith"), and falls in exactly one group below
# (test/test_diagnostics_names.py runs the stack and checks it; test_namespaces.py a namespaced one).
# Both launch files start the aggregator with this file; its node is "analyzers", in the launch's namespace,
# hence "/**/". It reads the absolute /diagnostics, so with several robots on one graph each one's aggregator
# shows every robot's statuses (their names differ by namespace).
/**/analyzers:
  ros__parameters:
    path: MobileManipulator
    controller:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Controller
      contains: ["hybrid_controller: control loop", "hybrid_controller: scheduling", "platform_guard: "]
    drives:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Drives
      contains: [": drive "]
    state:
      type: diagnostic_aggregator/GenericAnalyzer
      path: State
      contains: ["wheel_odometry: ", "arm_joint_state: "]
    planner:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Planner
      contains: ["task_arbitration: "]
    recording:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Recording
      contains: ["bag_recorder: "]
    simulation:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Simulation
      contains: ["fake_hardware: "]
