"""Camera placement (SPEC §3): candidate positions, centre-biased weights, pose stream.

Positions are world ``(x, y)`` metres in the :mod:`flatlands.scenes.scene` frame; headings
are degrees counter-clockwise from +x.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from flatlands.errors import FlatLandsDataError
from flatlands.scenes.scene import BEVScene
from flatlands.synthesis.config import SynthesisConfig


@dataclass(frozen=True)
class CameraPose:
    """A camera on the floor: world position (metres) and heading (degrees CCW from +x)."""

    x_m: float
    y_m: float
    heading_deg: float


def _scene_name(scene: BEVScene) -> str:
    return f"{scene.metadata.source}/{scene.metadata.scene_id}"


def candidate_positions(scene: BEVScene, config: SynthesisConfig) -> np.ndarray:
    """Candidate camera floor positions.

    Without ``scene.camera_candidates``: the points of a square grid of spacing
    ``config.candidate_spacing_m`` (0.4 m) anchored at the raster's bottom-left corner
    plus half a spacing (``x = origin_x + (i + 1/2) spacing``, likewise ``y``) that fall on
    a floor cell. With them: those of the source's proposals that fall on a floor cell.

    Returns:
        float64 ``(M, 2)`` world ``(x, y)``, metres (``M`` may be 0), grid points in
        row-major order from the bottom-left.
    """
    if scene.camera_candidates is not None:
        points = np.asarray(scene.camera_candidates, dtype=np.float64).reshape(-1, 2)
    else:
        spacing = config.candidate_spacing_m
        rows, cols = scene.shape
        width, height = cols * scene.resolution_m, rows * scene.resolution_m
        xs = scene.origin_m[0] + spacing * (np.arange(int(np.ceil(width / spacing))) + 0.5)
        ys = scene.origin_m[1] + spacing * (np.arange(int(np.ceil(height / spacing))) + 0.5)
        grid_y, grid_x = np.meshgrid(ys, xs, indexing="ij")
        points = np.stack([grid_x.ravel(), grid_y.ravel()], axis=1)
    on_floor, _, _ = scene.lookup(points[:, 0], points[:, 1])
    return points[on_floor]


def candidate_weights(scene: BEVScene, positions: np.ndarray,
                      config: SynthesisConfig) -> np.ndarray:
    """Sampling probabilities of ``positions``, biased toward the scene's centre.

    The centre is the centroid of the candidates; a candidate at distance ``d`` from it
    weighs ``exp(-b d^2 / (2 rho^2))`` with ``b = config.centre_bias`` and ``rho`` the RMS
    of ``d`` over the candidates (so the bias is the same for small and large scenes).

    Args:
        scene: the scene (unused beyond naming errors; the weights depend on positions).
        positions: float ``(M, 2)`` world ``(x, y)``.

    Returns:
        float64 ``(M,)`` positive, summing to 1 (empty for ``M = 0``).
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    if len(positions) == 0:
        return np.zeros(0)
    squared = ((positions - positions.mean(axis=0)) ** 2).sum(axis=1)
    spread = squared.mean()
    if spread <= 0 or config.centre_bias == 0:
        return np.full(len(positions), 1.0 / len(positions))
    log_weights = -config.centre_bias * squared / (2.0 * spread)
    weights = np.exp(log_weights - log_weights.max())
    if not np.isfinite(weights).all() or weights.sum() <= 0:
        raise FlatLandsDataError(_scene_name(scene), "camera candidate weights are not finite")
    return weights / weights.sum()


def sample_poses(scene: BEVScene, config: SynthesisConfig,
                 rng: np.random.Generator) -> Iterator[CameraPose]:
    """Endless, seeded stream of camera poses for ``scene``.

    Spatial coverage with centre bias: the stream runs in rounds; each round visits every
    candidate position once, in a random order drawn by weight without replacement
    (Efraimidis-Spirakis keys ``log(u) / w``), so central positions tend to come first
    but no position repeats before all have been tried. At each visit the heading is
    drawn uniformly among the ``config.headings`` angles (multiples of 360 / headings
    degrees) not yet used at that position, so no pose repeats until a position has had
    every heading.

    Raises:
        FlatLandsDataError: the scene has no candidate position on its floor.
    """
    positions = candidate_positions(scene, config)
    if len(positions) == 0:
        raise FlatLandsDataError(
            _scene_name(scene),
            f"no camera candidate: no floor cell on the {config.candidate_spacing_m} m grid",
        )
    weights = candidate_weights(scene, positions, config)
    step_deg = 360.0 / config.headings
    used = np.zeros((len(positions), config.headings), dtype=bool)
    while True:
        keys = np.log(rng.random(len(positions))) / weights
        for index in np.argsort(-keys, kind="stable"):
            if used[index].all():
                used[index] = False
            free = np.flatnonzero(~used[index])
            heading = int(free[rng.integers(len(free))])
            used[index, heading] = True
            x, y = positions[index]
            yield CameraPose(float(x), float(y), heading * step_deg)


__all__ = ["CameraPose", "candidate_positions", "candidate_weights", "sample_poses"]
