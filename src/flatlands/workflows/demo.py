"""``flatlands demo``: the whole chain with no input at all.

A procedural scene is generated and a camera pose chosen in it exactly as ``flatlands
build`` would (so the pose has a ground-truth floor map); the existing ray caster renders
its depth and floor labels; the front end turns them into F_obs and U; a completion method
(default: the shipped model for camera frames, K = 4) completes the map. ``OUT`` gets the
outputs of ``flatlands complete`` plus ``demo.png``: depth, observed evidence, the samples,
the floor probability, the variance and the ground truth side by side, and
``summary.json`` gains the scene, the pose and the IoU of each sample against the ground
truth on the cells the camera did not see.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from flatlands import metrics
from flatlands.build.runner import BuildConfig
from flatlands.errors import FlatLandsDataError
from flatlands.files import atomic_write, check_replaceable
from flatlands.grid import GRID_SIZE
from flatlands.observation import Observation
from flatlands.synthesis.config import SynthesisConfig

DEMO_FILE = "demo.png"
"""The panel figure written into ``OUT``."""

SCENES_TRIED = 8
"""Procedural scenes tried (from the seed on) until one gives a frame the front end
accepts."""


@dataclass(frozen=True)
class DemoTask:
    """What ``flatlands demo`` was asked to do.

    Attributes:
        out: the output folder.
        seed: the scene seed (the scene and pose), and the run seed of the samples.
        method: registered completion method (None: the shipped model for frames).
        checkpoint: its model folder (None: the shipped one).
        samples: K (None: 4 for a stochastic method, else 1).
        overwrite: replace an existing ``out``.
    """

    out: str
    seed: int = 0
    method: str | None = None
    checkpoint: str | None = None
    samples: int | None = None
    overwrite: bool = False


def _frame(seed: int) -> tuple[Observation, Any, Any]:
    """The first pose of the first procedural scene from ``seed`` whose rendering the
    front end accepts: (the pipeline's observation, the rendered view, the frame)."""
    from flatlands.frontend.pipeline import FrontEndConfig
    from flatlands.frontend.render import render_view, scene_mesh
    from flatlands.frontend.validity import FrontEndError
    from flatlands.workflows.end_to_end import (
        camera_pose,
        observe_rendering,
        pipeline_observations,
    )

    build = BuildConfig(kind="procedural", scenes=SCENES_TRIED, seed=seed,
                        synthesis=SynthesisConfig(per_scene=2))
    for item in pipeline_observations(build):
        if item.error is not None or not item.observations:
            continue
        mesh = scene_mesh(item.scene)
        for observation in item.observations:
            position, heading = camera_pose(observation)
            view = render_view(mesh, None, position, heading, build.synthesis.camera)
            try:
                frame = observe_rendering(view.depth_m, view.floor_label, view.intrinsics,
                                          "labels", FrontEndConfig(seed=seed))
            except FrontEndError:
                continue
            return observation, view, frame
    raise FlatLandsDataError(f"--seed {seed}", f"none of {SCENES_TRIED} procedural scenes "
                             "gave a frame the front end accepts; try another seed")


def _depth_image(depth_m: np.ndarray) -> np.ndarray:
    """uint8 ``(H, W, 3)``: near bright, far dark, no measurement black."""
    seen = depth_m > 0
    scale = float(depth_m[seen].max()) if seen.any() else 1.0
    level = np.where(seen, 255 * (1 - 0.8 * depth_m / scale), 0).astype(np.uint8)
    return np.repeat(level[..., None], 3, axis=2)


def _evidence_image(observed_floor: np.ndarray, unobserved: np.ndarray) -> np.ndarray:
    image = np.zeros((*observed_floor.shape, 3), np.uint8)
    image[unobserved] = (96, 96, 96)
    image[~unobserved & ~observed_floor] = (200, 40, 40)
    image[observed_floor] = (40, 180, 60)
    return image


def _grey(values: np.ndarray, full_scale: float) -> np.ndarray:
    level = np.clip(np.asarray(values, np.float64) / full_scale * 255, 0, 255).astype(np.uint8)
    return np.repeat(level[..., None], 3, axis=2)


def _truth_image(floor: np.ndarray, valid: np.ndarray) -> np.ndarray:
    image = np.full((*floor.shape, 3), 48, np.uint8)  # outside the scene: dark grey
    image[valid] = 0
    image[floor] = 255
    return image


def demo_figure(view_depth: np.ndarray, frame: Any, completion: Any,
                truth: np.ndarray, valid: np.ndarray) -> Image.Image:
    """The panels of ``demo.png``, each 256 x 256 with a caption.

    Args:
        view_depth: float ``(H, W)`` rendered depth, metres.
        frame: the front end's observation (F_obs, U).
        completion: its completions (samples, probability, variance).
        truth, valid: bool ``(256, 256)`` the pipeline's ground-truth floor and scene.
    """
    depth = Image.fromarray(_depth_image(view_depth)).resize(
        (GRID_SIZE, round(GRID_SIZE * view_depth.shape[0] / view_depth.shape[1])))
    panels: list[tuple[str, Image.Image]] = [("depth", depth),
                                             ("evidence", Image.fromarray(_evidence_image(
                                                 frame.observed_floor, frame.unobserved)))]
    for index, sample in enumerate(completion.samples[:4]):
        panels.append((f"sample {index + 1}", Image.fromarray(_grey(sample, 1.0))))
    panels += [("P(floor)", Image.fromarray(_grey(completion.floor_probability, 1.0))),
               ("variance", Image.fromarray(_grey(completion.variance, 0.25))),
               ("ground truth", Image.fromarray(_truth_image(truth, valid)))]
    caption = 16
    figure = Image.new("RGB", (GRID_SIZE * len(panels), GRID_SIZE + caption), "white")
    draw = ImageDraw.Draw(figure)
    for index, (title, panel) in enumerate(panels):
        left = index * GRID_SIZE
        figure.paste(panel, (left, caption + (GRID_SIZE - panel.height) // 2))
        draw.text((left + 4, 2), title, fill="black")
    return figure


def run_demo(task: DemoTask) -> dict[str, Any]:
    """Render, observe, complete and write ``task.out``; returns the summary written."""
    from flatlands.frontend.outputs import complete_observation, write_outputs
    from flatlands.methods import create_method
    from flatlands.workflows.complete import CompleteTask, resolve_method

    out = Path(task.out)
    check_replaceable(out, "summary.json", "flatlands demo", task.overwrite)
    resolved = resolve_method(CompleteTask(image="", out=task.out, method=task.method,
                                           checkpoint=task.checkpoint, samples=task.samples))
    try:
        method = create_method(resolved.method, resolved.checkpoint, conditioning="open")
    except (KeyError, ValueError) as error:
        raise FlatLandsDataError("--method", str(error.args[0] if error.args else error)
                                 ) from error
    observation, view, frame = _frame(task.seed)
    completion = complete_observation(frame, method, resolved.samples, task.seed)
    region = frame.unobserved & observation.valid
    ious = metrics.per_sample_fidelity(completion.samples[None], observation.floor[None],
                                       region[None])["iou"][0]
    all_floor = metrics.per_sample_fidelity((frame.observed_floor | frame.unobserved)[None, None],
                                            observation.floor[None], region[None])["iou"][0]
    summary = {
        "demo": {"seed": task.seed, "observation": observation.obs_id,
                 "pose": observation.metadata.get("observation"),
                 "sample_iou": [float(value) for value in ious],
                 "all_floor_iou": float(all_floor[0]),
                 "scored_on": "cells the front end left unobserved inside the scene"},
        "method": resolved.method, "checkpoint": resolved.checkpoint,
        "method_settings": method.settings(), "samples": resolved.samples,
        "seed": task.seed, **{key: value for key, value in frame.to_summary().items()
                              if key != "timings"},
        "timings": frame.timings,
    }
    written = write_outputs(out, frame, completion, _depth_image(view.depth_m), summary,
                            overwrite=task.overwrite)
    figure = demo_figure(view.depth_m, frame, completion, observation.floor, observation.valid)
    atomic_write(out / DEMO_FILE, lambda stream: figure.save(stream, format="PNG"))
    return written
