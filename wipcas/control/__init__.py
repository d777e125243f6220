"""Reference trajectories, the planner, the fuzzy systems and the controllers."""
