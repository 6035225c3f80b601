"""Fusion: a moving camera's frames in one map.

- :mod:`~flatlands.fusion.trajectory`: TUM RGB-D and Redwood ``.log`` trajectories, and
  frames associated to poses by timestamp;
- :mod:`~flatlands.fusion.grid`: the growing fused grid in log-odds of floor, the
  egocentric window a completion method sees, and completions written back;
- :mod:`~flatlands.fusion.pose`: a camera's 3D pose as its place on the fused map and the
  common floor plane in its coordinates.
"""
