"""Scene sources: every one ends in a :class:`BEVScene`."""

from flatlands.scenes.scene import ROBOT_CEILING_M, BEVScene, SceneMetadata

__all__ = ["ROBOT_CEILING_M", "BEVScene", "SceneMetadata"]
