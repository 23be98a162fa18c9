"""The reference planner and the static route it follows."""
