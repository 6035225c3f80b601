"""Observation synthesis: camera placement, egocentric rasterisation, visibility, curation.

scene (:class:`~flatlands.scenes.scene.BEVScene`) + camera pose -> observation
(:class:`~flatlands.observation.Observation`), following SPEC §1-§4.
"""

from flatlands.synthesis.camera import (
    CameraPose,
    candidate_positions,
    candidate_weights,
    sample_poses,
)
from flatlands.synthesis.config import CameraConfig, SynthesisConfig
from flatlands.synthesis.observe import (
    REJECTION_RULES,
    Rejection,
    assign_split,
    egocentric_layers,
    empty_counts,
    observe_scene,
    synthesize,
)
from flatlands.synthesis.visibility import viewshed

__all__ = [
    "REJECTION_RULES",
    "CameraConfig",
    "CameraPose",
    "Rejection",
    "SynthesisConfig",
    "assign_split",
    "candidate_positions",
    "candidate_weights",
    "egocentric_layers",
    "empty_counts",
    "observe_scene",
    "sample_poses",
    "synthesize",
    "viewshed",
]
