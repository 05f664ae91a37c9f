"""The controller's and the planner's logic without ROS: the stack built once (``stack``), the supervisor that
decides what the drives get each period (``supervisor``, with ``timing``, ``braking`` and ``settling``), the
platform guard's (``platform_guard``), and the planner as task_arbitration builds and steps it (``planning``).
The nodes, the offline loop and the supervised loop (``sim``) run them."""
