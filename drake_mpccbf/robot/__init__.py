"""The TurtleBot3 Burger: its kinematics, limits and clock, the simulated plants, and the controller's model of it."""
