"""mobmanip_ros: whole-body control of a mecanum mobile manipulator (Zhang et al., Machines 2022)."""
