"""The simulated robot: one plant and its emulated drives behind the fake hardware node, the offline loop of the
experiments and the tuner (``closed_loop``), and the supervised loop that runs the deployed controller and
planner against the drives in simulated time (``supervised_loop``)."""
