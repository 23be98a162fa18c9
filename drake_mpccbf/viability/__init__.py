"""The viability kernel of a moving obstacle: tables built ahead of time (build.py, JAX), queried with numpy."""
