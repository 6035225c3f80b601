"""The planning-aware study of fusion: a robot drives through a procedural scene, its frames
are rendered and fused, and the map is judged as frames accumulate, with and without
completion, and by the paths it allows (``flatlands e2e --trajectory``).

Per scene: the robot's free space is the scene's floor eroded by :data:`ROBOT_RADIUS_M`;
the path runs from a random free cell to the free cell farthest from it along the floor
(shortest paths of :mod:`flatlands.planning`), and ``frames`` poses are spread evenly along
it, each heading along the path. Each pose is rendered (:func:`render_view`: depth and the
perfect floor labels) and fused (:class:`~flatlands.workflows.fuse.Fusion`) at the pose the
robot believes, which with ``odometry_noise_m`` / ``odometry_noise_deg`` drifts from the true
one as a random walk. After every frame the window at the camera is completed (U = never
observed) and written back.

Scores on a fixed region (the scene's valid cells within :data:`CORRIDOR_RADIUS_M` of the
robot's path, on the final map): IoU and UMR of the fused floor against the truth after
each frame, without completion (observed floor only) and with it (observed floor and
completed cells with P(floor) >= 0.5); the frame at which completion first reaches the
final no-completion IoU (the saving is the share of frames it spares); and path
feasibility at the last pose for
``goals`` goals on true free floor (:func:`flatlands.planning.path_feasibility`), planned on
the observed map alone and on the completed map; both know the cells the robot drove
through (its trail, :data:`ROBOT_RADIUS_M` wide) as free, since the camera never sees the
floor under and just ahead of itself.

The planner's view of the final map (issue 16) on the cells the robot never observed within
the region: of those its map marks free (completed P(floor) >= the free threshold, 0.8,
with the K samples agreeing: ``flatlands fuse``'s rule) the share truly floor (free
precision) and of those truly floor the share marked (free recall), per scene; and pooled
over the scenes the free-space curve of P (:mod:`flatlands.evaluation.calibration`) and its
highest recall at precision 0.98; and the same goals planned on those free cells (with the
observed floor and the trail), as a planner given ``fuse``'s trinary map would.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy import ndimage

from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.calibration import (
    HISTOGRAM_KEYS,
    free_curve,
    histogram,
    pooled,
    recall_at_precision,
)
from flatlands.evaluation.scoring import FREE_THRESHOLD, free_scores
from flatlands.evaluation.trajectory_tables import means_table
from flatlands.files import atomic_write_json, atomic_write_text
from flatlands.grid import CELL_SIZE_M
from flatlands.report.results import TRAJECTORY_STUDY_FILE
from flatlands.workflows.fuse import marked_free

ROBOT_RADIUS_M = 0.25
"""The robot's free space is the floor eroded by this."""

CORRIDOR_RADIUS_M = 2.5
"""The map is scored within this distance of the robot's path: what it drives through and
the rooms it passes."""

HEADING_LOOKAHEAD_M = 1.0
"""A pose heads towards the point this far ahead on the path (a smooth heading on a
grid path that zigzags)."""

MIN_PATH_M = 4.0
"""A scene's path must be at least this long (else another start is drawn)."""


@dataclass(frozen=True)
class TrajectoryStudyConfig:
    """The study's settings.

    Attributes:
        scenes: procedural scenes (generated with ``seed``, indices 0 ..).
        frames: poses per trajectory.
        seed: scene and path seed.
        profile: procedural layout profile (``default`` or ``real``).
        odometry_noise_m, odometry_noise_deg: per-step random-walk drift of the believed
            pose (standard deviations).
        goals: path-feasibility goals per scene.
        image_size: rendered ``(width, height)`` pixels (the SPEC camera's field of view).
    """

    scenes: int = 10
    frames: int = 20
    seed: int = 0
    profile: str = "default"
    odometry_noise_m: float = 0.0
    odometry_noise_deg: float = 0.0
    goals: int = 50
    image_size: tuple[int, int] = (320, 240)


def robot_path(scene: Any, frames: int, rng: np.random.Generator
               ) -> list[tuple[float, float, float]] | None:
    """``frames`` poses ``(x_m, y_m, heading_deg)`` along a long free path of ``scene``
    (world frame, heading counter-clockwise from +x), or None when none is long enough."""
    from flatlands.planning import path_cells, shortest_paths

    radius = max(1, round(ROBOT_RADIUS_M / scene.resolution_m))
    free = ndimage.binary_erosion(scene.floor & scene.valid, iterations=radius)
    cells = np.argwhere(free)
    for _ in range(10):
        if not len(cells):
            return None
        start = tuple(cells[rng.integers(len(cells))])
        distances, predecessors = shortest_paths(free, start)
        reachable = np.isfinite(distances)
        goal = np.unravel_index(np.argmax(np.where(reachable, distances, -1)), free.shape)
        if distances[goal] * scene.resolution_m < MIN_PATH_M:
            continue
        path = path_cells(predecessors, goal).astype(np.float64)
        xs = scene.origin_m[0] + (path[:, 1] + 0.5) * scene.resolution_m
        ys = scene.origin_m[1] + (scene.shape[0] - path[:, 0] - 0.5) * scene.resolution_m
        steps = np.hypot(np.diff(xs), np.diff(ys))
        along = np.concatenate([[0.0], np.cumsum(steps)])
        marks = np.linspace(0.0, along[-1], frames)
        x, y = np.interp(marks, along, xs), np.interp(marks, along, ys)
        ahead = np.minimum(marks + HEADING_LOOKAHEAD_M, along[-1])
        dx = np.interp(ahead, along, xs) - x
        dy = np.interp(ahead, along, ys) - y
        dx[-1], dy[-1] = (dx[-2], dy[-2]) if frames > 1 else (1.0, 0.0)
        headings = np.degrees(np.arctan2(dy, dx))
        return [(float(a), float(b), float(c)) for a, b, c in zip(x, y, headings, strict=True)]
    return None


def _pose_matrix(view: Any) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = view.camera_to_world, view.camera_origin_m
    return transform


def _noisy(poses: list[np.ndarray], noise_m: float, noise_deg: float,
           rng: np.random.Generator) -> list[np.ndarray]:
    """The believed poses: the true ones with a random-walk drift in x, y and heading."""
    drift, believed = np.zeros(3), []
    for index, pose in enumerate(poses):
        if index:
            drift += rng.normal(0.0, [noise_m, noise_m, math.radians(noise_deg)])
        turn = np.eye(4)
        cos, sin = math.cos(drift[2]), math.sin(drift[2])
        turn[:2, :2] = [[cos, -sin], [sin, cos]]
        moved = turn @ pose
        moved[:2, 3] += drift[:2]
        believed.append(moved)
    return believed


def _align(array: np.ndarray, origin: tuple[float, float], final_origin: tuple[float, float],
           shape: tuple[int, int]) -> np.ndarray:
    """A snapshot of the growing grid placed on the final grid (zeros where it had not
    grown yet)."""
    top, left = int(final_origin[0] - origin[0]), int(final_origin[1] - origin[1])
    placed = np.zeros(shape, dtype=array.dtype)
    placed[top:top + array.shape[0], left:left + array.shape[1]] = array
    return placed


def truth_on_map(scene: Any, world_to_floor: np.ndarray, origin: tuple[float, float],
                 shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The scene's floor and valid layers on the fused grid (nearest scene cell to each map
    cell centre), bool ``(H, W)`` each."""
    rows, cols = np.indices(shape, dtype=np.float64)
    floor_x = (cols - origin[1]) * CELL_SIZE_M
    floor_y = (origin[0] - rows) * CELL_SIZE_M
    points = np.stack([floor_x.ravel(), floor_y.ravel(), np.zeros(floor_x.size),
                       np.ones(floor_x.size)])
    world = np.linalg.inv(world_to_floor) @ points
    col = np.floor((world[0] - scene.origin_m[0]) / scene.resolution_m).astype(np.int64)
    row = (scene.shape[0] - 1
           - np.floor((world[1] - scene.origin_m[1]) / scene.resolution_m).astype(np.int64))
    inside = (row >= 0) & (row < scene.shape[0]) & (col >= 0) & (col < scene.shape[1])
    floor = np.zeros(floor_x.size, dtype=bool)
    valid = np.zeros(floor_x.size, dtype=bool)
    floor[inside] = scene.floor[row[inside], col[inside]]
    valid[inside] = scene.valid[row[inside], col[inside]]
    return floor.reshape(shape), valid.reshape(shape)


def corridor(grid: Any, poses: list[Any], radius_m: float) -> np.ndarray:
    """Cells of the grid within ``radius_m`` of any pose's foot point (bool ``(H, W)``)."""
    centres = np.ones(grid.shape, dtype=bool)
    for pose in poses:
        row, col = grid.cell_of(pose.x_m, pose.y_m)
        if 0 <= row < grid.shape[0] and 0 <= col < grid.shape[1]:
            centres[row, col] = False
    return ndimage.distance_transform_edt(centres) * CELL_SIZE_M <= radius_m


def free_space_scores(probability: np.ndarray, observed: np.ndarray, floor: np.ndarray,
                      region: np.ndarray, free_threshold: float = FREE_THRESHOLD,
                      agree: np.ndarray | None = None) -> dict[str, Any]:
    """The final map's free precision and recall on ``region & ~observed`` and the
    probability histogram of those cells (for the pooled curve).

    Args:
        probability: float ``(H, W)`` completed P(floor), NaN where never completed (an
            unknown cell: never free, P 0 in the histogram).
        observed, floor, region: bool ``(H, W)``: cells ever observed, the truth F*, the
            scored region.
        free_threshold: a completed cell is free where P >= this.
        agree: float ``(H, W)``, :attr:`~flatlands.fusion.grid.FusedGrid.completed_agree`:
            where 0 (one of the K samples said non-floor) a cell is not free, as in
            ``fuse``'s map; None or NaN sets no condition.

    Returns:
        ``free_precision`` and ``free_recall`` (NaN where nothing is marked / truly free)
        and ``pbin`` (:func:`flatlands.evaluation.calibration.histogram`, lists).
    """
    unseen = (region & ~observed)[None]
    p = np.nan_to_num(probability, nan=0.0)[None]
    marked = marked_free(probability, agree, free_threshold)[None]
    scores = free_scores(marked, floor[None], unseen)
    counts = histogram(p, floor[None], unseen)
    return {**{key: float(values[0]) for key, values in scores.items()},
            "pbin": {key: counts[key][0].tolist() for key in HISTOGRAM_KEYS}}


def study_scene(index: int, config: TrajectoryStudyConfig, method: Any, samples: int
                ) -> dict[str, Any] | None:
    """Drive, fuse and score one scene (None: no long enough path)."""
    from flatlands import metrics
    from flatlands.frontend.pipeline import FrontEndConfig
    from flatlands.frontend.render import LabelSegmenter, face_is_floor, render_view, scene_mesh
    from flatlands.frontend.validity import FrontEndError
    from flatlands.methods import observation_seed
    from flatlands.planning import path_feasibility, sample_goals
    from flatlands.scenes.procedural import generate_scene, profile_config
    from flatlands.synthesis.config import CameraConfig
    from flatlands.workflows.fuse import Frame, Fusion

    scene = generate_scene(index, config.seed, profile_config(config.profile))
    rng = np.random.default_rng([config.seed, index])
    path = robot_path(scene, config.frames, rng)
    if path is None:
        return None
    mesh = scene_mesh(scene)
    faces = face_is_floor(mesh)
    camera = CameraConfig(image_width=config.image_size[0], image_height=config.image_size[1])
    views = [render_view(mesh, faces, (x, y), heading, camera) for x, y, heading in path]
    true_poses = [_pose_matrix(view) for view in views]
    believed = _noisy(true_poses, config.odometry_noise_m, config.odometry_noise_deg, rng)
    context = SimpleNamespace(floor="segformer", depth_model=None, segmenter=None,
                              config=FrontEndConfig(), method=method,
                              task=SimpleNamespace(samples=samples))
    fusion = Fusion(context)
    snapshots, fused_poses = [], []
    blank = np.zeros((*views[0].depth_m.shape, 3), dtype=np.uint8)
    intrinsics = views[0].intrinsics
    for frame_index, (view, pose) in enumerate(zip(views, believed, strict=True)):
        context.segmenter = LabelSegmenter(view.floor_label)
        frame = Frame(Path(scene.metadata.scene_id), None, pose, float(frame_index), rgb=blank,
                      depth_m=view.depth_m, intrinsics=(intrinsics.fx, intrinsics.fy,
                                                        intrinsics.cx, intrinsics.cy))
        try:
            fusion.add(frame)
        except FrontEndError:
            snapshots.append(None)
            continue
        fused_poses.append(fusion.path[-1])
        fusion.complete(observation_seed(config.seed, f"{index}:{frame_index}"))
        grid = fusion.grid
        completed = (grid.observations == 0) & (np.nan_to_num(grid.completed) >= 0.5)
        snapshots.append((grid.origin, grid.observed_floor().copy(), completed))
    if fusion.world_to_floor is None or not fused_poses:
        return None
    grid = fusion.grid
    floor, valid = truth_on_map(scene, fusion.world_to_floor, grid.origin, grid.shape)
    region = valid & corridor(grid, fused_poses, CORRIDOR_RADIUS_M)
    curves: dict[str, list[float]] = {"iou": [], "iou_completed": [], "umr": [],
                                      "umr_completed": []}
    last = None
    for snapshot in snapshots:
        if snapshot is not None:
            origin, observed_floor, completed = snapshot
            last = (_align(observed_floor, origin, grid.origin, grid.shape),
                    _align(completed, origin, grid.origin, grid.shape))
        if last is None:
            for values in curves.values():
                values.append(math.nan)
            continue
        alone, done = last
        plain = metrics.fidelity(alone[None], floor[None], region[None])
        both = metrics.fidelity((alone | done)[None], floor[None], region[None])
        curves["iou"].append(float(plain["iou"][0]))
        curves["umr"].append(float(plain["umr"][0]))
        curves["iou_completed"].append(float(both["iou"][0]))
        curves["umr_completed"].append(float(both["umr"][0]))
    final = curves["iou"][-1]
    reached = next((k + 1 for k, value in enumerate(curves["iou_completed"])
                    if value >= final), len(snapshots))
    start = grid.cell_of(fused_poses[-1].x_m, fused_poses[-1].y_m)
    goals = sample_goals(floor & region, config.goals, rng)
    alone, done = last
    trail = corridor(grid, fused_poses, ROBOT_RADIUS_M)
    observed_plan = path_feasibility(alone | trail, floor, start, goals)
    completed_plan = path_feasibility(alone | done | trail, floor, start, goals)
    free = marked_free(grid.completed, grid.completed_agree) & (grid.observations == 0)
    free_plan = path_feasibility(alone | free | trail, floor, start, goals)
    return {"scene": scene.metadata.scene_id, "frames": len(snapshots),
            "fused": len(fused_poses), "path_m": float(np.sum(np.hypot(
                np.diff([p[0] for p in path]), np.diff([p[1] for p in path])))),
            **curves, "frames_to_final_iou": reached,
            "frames_saved": 1.0 - reached / len(snapshots),
            "paths_observed": asdict(observed_plan), "paths_completed": asdict(completed_plan),
            "paths_free": asdict(free_plan),
            **free_space_scores(grid.completed, grid.observed(), floor, region,
                                agree=grid.completed_agree)}


def _mean(values: list[float]) -> float:
    kept = [value for value in values if not math.isnan(value)]
    return float(np.mean(kept)) if kept else math.nan


def method_means(rows: list[dict[str, Any]]) -> dict[str, float]:
    """A method's figures averaged over the scenes, and the pooled free-space curve's
    highest recall at precision 0.98 (``recall_at_098``, NaN where no point reaches it;
    ``threshold_at_098`` its t)."""
    point = recall_at_precision(free_curve(pooled(rows)))
    return {
        "final_iou": _mean([row["iou"][-1] for row in rows]),
        "final_iou_completed": _mean([row["iou_completed"][-1] for row in rows]),
        "frames_saved": _mean([row["frames_saved"] for row in rows]),
        "feasible_observed": _mean([row["paths_observed"]["feasible"] for row in rows]),
        "feasible_completed": _mean([row["paths_completed"]["feasible"] for row in rows]),
        "found_free": _mean([row["paths_free"]["found"] for row in rows]),
        "feasible_free": _mean([row["paths_free"]["feasible"] for row in rows]),
        "length_ratio_completed": _mean([row["paths_completed"]["length_ratio"]
                                         for row in rows]),
        "free_precision": _mean([row["free_precision"] for row in rows]),
        "free_recall": _mean([row["free_recall"] for row in rows]),
        "recall_at_098": point["recall"], "threshold_at_098": point["threshold"],
    }


def render_markdown(summary: dict[str, Any]) -> str:
    """The study's tables: the methods' means, then each method's scenes."""
    config = summary["config"]
    lines = [
        "# Fusion along trajectories: completion and the paths it allows",
        "",
        f"Procedural scenes (seed {config['seed']}, profile {config['profile']}), "
        f"{config['frames']} frames each along a path through the free space, odometry noise "
        f"{config['odometry_noise_m']} m / {config['odometry_noise_deg']} deg per step; the "
        f"window at the camera completed after every frame; scored within "
        f"{CORRIDOR_RADIUS_M} m of the path. Free precision / recall: on the final map's "
        f"never observed cells, those marked free (completed P(floor) >= {FREE_THRESHOLD}, "
        "the K samples agreeing: fuse's rule) that are truly floor / the truly floor ones "
        "marked, per scene; recall at precision 0.98: the pooled free-space curve's (its "
        "t). Paths on free cells: the goals planned through the observed floor and those "
        "cells.",
        "",
        means_table(summary),
    ]
    for entry in summary["methods"]:
        lines += ["", f"## {entry['method']}", "",
                  "| scene | path (m) | IoU observed | IoU completed | frames to the final "
                  "observed IoU | feasible, observed | feasible, completed | feasible, free "
                  "cells | free precision / recall |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for row in entry["scenes"]:
            lines.append(
                f"| {row['scene']} | {row['path_m']:.1f} | {row['iou'][-1]:.3f} | "
                f"{row['iou_completed'][-1]:.3f} | {row['frames_to_final_iou']} of "
                f"{row['frames']} | {row['paths_observed']['feasible']:.0%} | "
                f"{row['paths_completed']['feasible']:.0%} | "
                f"{row['paths_free']['feasible']:.0%} | {row['free_precision']:.3f} / "
                f"{row['free_recall']:.3f} |")
    return "\n".join(lines) + "\n"


def run_trajectory_study(config: TrajectoryStudyConfig,
                         methods: list[tuple[str, Any, int]], out: str | Path,
                         progress: bool = True) -> dict[str, Any]:
    """Run the study for each ``(label, method, K)`` over ``config.scenes`` scenes (the same
    scenes, paths and noise for every method); writes ``OUT/trajectory_study.json`` and
    ``OUT/trajectory_study.md``; returns the summary."""
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    bar = tqdm(total=config.scenes * len(methods), desc="trajectories", unit="scene",
               disable=not progress)
    for label, method, samples in methods:
        rows = []
        for index in range(config.scenes):
            row = study_scene(index, config, method, samples)
            if row is not None:
                rows.append(row)
            bar.update()
        if not rows:
            raise FlatLandsDataError("--trajectory", "no scene had a path to drive")
        entries.append({"method": label, "samples": samples, "scenes": rows,
                        "means": method_means(rows)})
    bar.close()
    summary = {"config": asdict(config), "methods": entries}
    atomic_write_json(out / TRAJECTORY_STUDY_FILE, summary)
    atomic_write_text(out / "trajectory_study.md", render_markdown(summary))
    return summary
