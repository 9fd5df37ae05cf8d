"""Motion: the workspace guard's rules and the trajectories (Cartesian and leg space)."""
