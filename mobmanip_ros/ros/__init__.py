"""ROS adapters shared by the nodes: parameters, message conversion, diagnostics, CAN plumbing."""
