"""The simulated robot: one plant behind the fake hardware node and the offline experiments."""
