"""Completing a front-end observation and writing one frame's output folder.

``OUT/`` holds (maps on the canonical grid, row 0 = the forward edge, camera at cell
``(192, 128)``; 8-bit grey PNGs):

- ``observed_floor.png``, ``unobserved.png``: F_obs and U (0 / 255);
- ``sample_<k>.png``, ``k = 0 .. K-1``: the K clamped completions (0 / 255);
- ``floor_probability.png``: the floor probability p, ``round(255 p)``: the fraction of the
  samples saying floor, or a deterministic learned method's own probability (its sigmoid);
- ``variance.png``: the per-cell variance ``p (1 - p)``, ``round(255 v / 0.25)``;
- ``overlay.png``: for people: the image with the floor mask tinted, and the BEV (needs
  matplotlib, the ``report`` extra; without it the file is left out and the summary says
  so);
- ``completion.yaml`` + ``completion.pgm``: the ROS ``map_server`` trinary map (observed
  cells as seen; a completed cell free where p >= the free threshold and the samples agree,
  occupied where p <= the occupied threshold, else unknown), ``completion_scale.png`` +
  ``.yaml`` (``mode: scale``: the probability itself) and ``occupancy_grid.npz``
  (nav_msgs/OccupancyGrid values) (:mod:`flatlands.frontend.rosmap_writer`);
- ``summary.json``: the run's settings and the frame's facts.

The folder is written under a hidden staging name next to ``OUT`` and renamed into place
at the end, so an error leaves nothing behind.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from flatlands.files import check_replaceable, folder_writer
from flatlands.frontend.pipeline import FrameObservation
from flatlands.frontend.rosmap_writer import (
    DEFAULT_FREE_THRESHOLD,
    DEFAULT_OCCUPIED_THRESHOLD,
    FREE_VALUE,
    OCCUPIED_VALUE,
    UNKNOWN_VALUE,
    trinary_levels,
    write_ros_map,
)
from flatlands.grid import CAMERA_CELL, GRID_SIZE

MAP_RULE = ("completion.pgm (trinary): observed floor free, observed non-floor occupied; a "
            "completed cell free where P(floor) >= {free:g} and every sample says floor, "
            "occupied where P(floor) <= {occupied:g}, unknown otherwise and outside V; P is "
            "the mean of the samples or a deterministic learned method's own probability. "
            "completion_scale.png (mode scale): grey 255 P, alpha 0 where unknown. "
            "occupancy_grid.npz: nav_msgs/OccupancyGrid values, round(100 (1 - P)), -1 "
            "unknown.")
"""The maps' rule, recorded in ``summary.json``."""

MAX_VARIANCE: float = 0.25
"""Largest per-cell variance ``p (1 - p)`` (at p = 0.5): drawn as 255."""


@dataclass(frozen=True, eq=False)
class Completion:
    """K completions of one frame.

    Attributes:
        samples: bool ``(K, 256, 256)``, clamped (equal to F_obs outside U).
        floor_probability: float32 ``(256, 256)``: the mean of the samples, or a
            deterministic learned method's own probability.
        variance: float32 ``(256, 256)``, ``p (1 - p)`` in ``[0, 0.25]``.
    """

    samples: np.ndarray
    floor_probability: np.ndarray
    variance: np.ndarray

    @property
    def samples_agree(self) -> np.ndarray | None:
        """bool ``(256, 256)``: every sample says floor (None for one sample)."""
        return self.samples.all(axis=0) if len(self.samples) > 1 else None


def completion_from_samples(samples: np.ndarray, probability: np.ndarray | None = None
                            ) -> Completion:
    """:class:`Completion` of bool ``(K, 256, 256)`` samples; ``probability`` (float
    ``(256, 256)``) defaults to their mean."""
    samples = np.asarray(samples, dtype=bool)
    if samples.ndim != 3 or samples.shape[1:] != (GRID_SIZE, GRID_SIZE) or len(samples) < 1:
        raise ValueError(f"samples must have shape (K, {GRID_SIZE}, {GRID_SIZE}) with K >= 1, "
                         f"got {samples.shape}")
    if probability is None:
        probability = samples.mean(axis=0, dtype=np.float64)
    probability = np.asarray(probability, dtype=np.float32)
    return Completion(samples=samples, floor_probability=probability,
                      variance=(probability * (1.0 - probability)).astype(np.float32))


def complete_observation(frame: FrameObservation, method: Any, samples: int, seed: int
                         ) -> Completion:
    """Draw K completions of a frame's evidence with a completion method.

    Args:
        frame: the front end's observation (its F_obs and U are the evidence).
        method: a :class:`~flatlands.methods.CompletionMethod`.
        samples: K >= 1.
        seed: the observation's seed, passed to the method as is.
    """
    result, probability = method.complete_with_probability(
        frame.observed_floor[None], frame.unobserved[None], samples=samples, seed=[int(seed)])
    return completion_from_samples(result[0], probability[0])


def _binary_png(mask: np.ndarray) -> Image.Image:
    return Image.fromarray(np.where(mask, 255, 0).astype(np.uint8))


def _grey_png(values: np.ndarray, full_scale: float) -> Image.Image:
    levels = np.clip(np.round(np.asarray(values, dtype=np.float64) * (255.0 / full_scale)),
                     0, 255)
    return Image.fromarray(levels.astype(np.uint8))


def _bev_colours(frame: FrameObservation, completion: Completion) -> np.ndarray:
    """float ``(256, 256, 3)``: F_obs green, observed non-floor red, U grey by p (white =
    floor), outside V black."""
    image = np.zeros((GRID_SIZE, GRID_SIZE, 3))
    p = completion.floor_probability
    image[frame.unobserved] = (0.15 + 0.75 * p[frame.unobserved])[:, None]
    image[frame.footprint & ~frame.observed_floor] = (0.75, 0.2, 0.2)
    image[frame.observed_floor] = (0.2, 0.75, 0.3)
    return image


def render_overlay(path: Path, rgb: np.ndarray | None, frame: FrameObservation,
                   completion: Completion) -> None:
    """Write the two-panel overlay PNG (matplotlib, Agg; no global pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(11.0, 5.4), dpi=100, layout="constrained")
    FigureCanvasAgg(figure)
    left, right = figure.subplots(1, 2, width_ratios=[frame.floor_mask.shape[1] /
                                                      frame.floor_mask.shape[0], 1.0])
    if rgb is None:
        base = np.repeat(np.clip(frame.depth_m / max(float(frame.depth_m.max()), 1e-6), 0, 1)
                         [..., None], 3, axis=2)
    else:
        base = np.asarray(rgb, dtype=np.float64) / 255.0
    tinted = base.copy()
    tinted[frame.floor_mask] = 0.5 * base[frame.floor_mask] + 0.5 * np.array([0.1, 0.9, 0.2])
    left.imshow(tinted)
    left.set_title(f"floor mask ({100.0 * frame.floor_coverage:.1f} % of the image)")
    left.axis("off")
    right.imshow(_bev_colours(frame, completion), interpolation="nearest")
    camera_row, camera_col = CAMERA_CELL
    right.plot([camera_col], [camera_row], marker="^", markersize=9, color="orange",
               markeredgecolor="black", linestyle="none")
    right.set_title("BEV: F_obs green, seen non-floor red, U: P(floor)", fontsize=10)
    right.set_xlabel(f"camera {frame.camera_height_m:.2f} m above the floor, pitch "
                     f"{frame.pitch_deg:.1f} deg, K = {len(completion.samples)}", fontsize=9)
    right.set_xticks([])
    right.set_yticks([])
    figure.savefig(path, format="png")


def write_outputs(
    out: str | Path,
    frame: FrameObservation,
    completion: Completion,
    rgb: np.ndarray | None,
    summary: dict[str, Any],
    overwrite: bool = False,
    free_threshold: float = DEFAULT_FREE_THRESHOLD,
    occupied_threshold: float = DEFAULT_OCCUPIED_THRESHOLD,
) -> dict[str, Any]:
    """Write one frame's output folder (module doc), all or nothing.

    Args:
        out: the folder to create.
        frame: the front end's observation.
        completion: its K completions.
        rgb: uint8 ``(H, W, 3)`` image for the overlay (``None``: the depth is drawn).
        summary: JSON-ready facts for ``summary.json``; its ``timings`` gain ``writing``
            (seconds spent writing the other files) and a ``files`` list is added.
        overwrite: replace an existing ``out``.
        free_threshold, occupied_threshold: the trinary map's thresholds on P(floor).

    Returns:
        The summary as written.

    Raises:
        FlatLandsDataError: ``out`` exists and ``overwrite`` is False, is not a folder, or
            holds files but no ``summary.json`` (:func:`flatlands.files.check_replaceable`).
    """
    out = Path(out)
    check_replaceable(out, "summary.json", "flatlands complete", overwrite)
    with folder_writer(out) as staging:
        start = time.perf_counter()
        _binary_png(frame.observed_floor).save(staging / "observed_floor.png")
        _binary_png(frame.unobserved).save(staging / "unobserved.png")
        for index, sample in enumerate(completion.samples):
            _binary_png(sample).save(staging / f"sample_{index}.png")
        _grey_png(completion.floor_probability, 1.0).save(staging / "floor_probability.png")
        _grey_png(completion.variance, MAX_VARIANCE).save(staging / "variance.png")
        summary = dict(summary)
        try:
            render_overlay(staging / "overlay.png", rgb, frame, completion)
        except ImportError:
            # the overlay is for people; the maps do not depend on the optional extra
            summary["overlay"] = "not written: matplotlib is not installed (flatlands[report])"
        levels = trinary_levels(frame.observed_floor, frame.unobserved, frame.valid,
                                completion.floor_probability, completion.samples_agree,
                                free_threshold, occupied_threshold)
        write_ros_map(staging, levels, name="completion",
                      probability=completion.floor_probability, known=frame.valid)
        summary["map_rule"] = MAP_RULE.format(free=free_threshold, occupied=occupied_threshold)
        summary["map_cells"] = {name: int((levels == value).sum()) for name, value in (
            ("free", FREE_VALUE), ("occupied", OCCUPIED_VALUE), ("unknown", UNKNOWN_VALUE))}
        summary["timings"] = {**summary.get("timings", {}),
                              "writing": time.perf_counter() - start}
        summary["files"] = sorted([path.name for path in staging.iterdir()] + ["summary.json"])
        (staging / "summary.json").write_text(json.dumps(summary, indent=2) + "\n",
                                              encoding="utf-8")
        # another writer may have created it meanwhile
        check_replaceable(out, "summary.json", "flatlands complete", overwrite)
    return summary
