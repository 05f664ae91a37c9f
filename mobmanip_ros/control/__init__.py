"""The controller's logic without ROS: the stack built once (``stack``), and the supervisor that decides what
the drives get each period (``supervisor``). The hybrid_controller node and the offline loop both run it."""
