"""Command-line tools (URDF export, identification, experiments, benchmarks) on the core."""
