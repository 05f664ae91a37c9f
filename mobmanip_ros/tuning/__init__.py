"""Gain tuning (§5): particle swarm optimisation and the objective it minimises."""
