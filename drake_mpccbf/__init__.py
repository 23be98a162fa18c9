"""MPC with discrete-time CBF constraints for a TurtleBot3 Burger, in Drake's systems framework."""
