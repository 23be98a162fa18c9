"""The viability kernel of a moving obstacle: tables proven ahead of time (discrete.py, build.py), read with numpy."""
