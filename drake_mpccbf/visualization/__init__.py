"""Seeing a run: the Meshcat scene (live and replayed), the GIF animation and the run report."""
