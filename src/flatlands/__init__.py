"""flatlands: bird's-eye-view floor-map completion from a single egocentric view."""

__version__ = "0.1.0"
