"""A moving camera's RGB-D frames fused into one floor map and completed: the library side of
``flatlands fuse``.

Inputs: a folder of RGB images (sorted by name), their depth (``--depth DIR``: the same
stem, as ``flatlands complete`` matches them, or for a TUM RGB-D folder whose names are
timestamps the nearest depth within 20 ms) and a trajectory
(:mod:`flatlands.fusion.trajectory`): TUM poses are associated to frames by nearest
timestamp (the image stems), ``.log`` poses to frames in order. Or a ROS 1 ``.bag`` file or
ROS 2 bag folder (:mod:`flatlands.fusion.bag`): colour, depth, camera info and poses from
its topics.

Per frame: the first accepted frame fits the floor (RANSAC) and its floor frame becomes the
map's; every later frame is levelled to that floor from its pose
(:func:`flatlands.fusion.pose.frame_on_floor`) and its evidence goes into the
:class:`~flatlands.fusion.grid.FusedGrid`. Every ``--every`` accepted frames and after the
last one, the 256 x 256 window at the camera is completed by the method (U = the cells
never observed: the open conditioning) and its floor probability (the mean of the K
completions) and variance are written back on the cells never observed. A frame with no
pose, no depth or a rejected floor is skipped with the reason counted; bad options stop the
run (exit 2).

Outputs in ``OUT``, as ``flatlands complete`` writes its maps: ``map.pgm`` + ``map.yaml``
(ROS ``map_server``, trinary: :func:`trinary_map`), ``map_scale.png`` + ``map_scale.yaml``
(``mode: scale``, grey ``round(255 P)``, alpha 0 where unknown) and ``occupancy_grid.npz``
(nav_msgs/OccupancyGrid values and info), ``floor_probability.png`` and ``variance.png``
(RGBA, transparent where unknown), ``trajectory.png`` (the map with the path),
``frames.jsonl`` (one record per frame) and ``summary.json``; with ``map_bag``,
``map.bag``: a ROS 1 bag with one ``nav_msgs/OccupancyGrid`` per completion.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from flatlands.errors import FlatLandsDataError
from flatlands.files import (
    atomic_write,
    atomic_write_json,
    atomic_write_text,
    check_replaceable,
)
from flatlands.grid import CELL_SIZE_M

FREE_LEVEL, OCCUPIED_LEVEL, UNKNOWN_LEVEL = 254, 0, 205
"""``map_server`` trinary levels (``negate 0``)."""

DEFAULT_EVERY = 5
"""Complete the map every this many accepted frames (and after the last)."""


@dataclass(frozen=True)
class FuseTask:
    """What ``flatlands fuse`` was asked to do (its options, by the same names).

    Attributes:
        frames: folder of RGB images, or a ROS bag.
        out: output folder.
        trajectory: TUM RGB-D or ``.log`` trajectory file (images).
        depth: folder of depth images (images).
        image_topic, depth_topic, info_topic, pose_topic, pose_convention, camera_frame:
            how a bag is read (:func:`flatlands.fusion.bag.read_bag_frames`).
        map_bag: also write ``OUT/map.bag`` (OccupancyGrid per completion).
        every: complete every N accepted frames (and after the last).
        the rest: as :class:`~flatlands.workflows.complete.CompleteTask`.
    """

    frames: str
    out: str
    trajectory: str | None = None
    depth: str | None = None
    depth_scale: float | None = None
    intrinsics: tuple[float, float, float, float] | None = None
    method: str | None = None
    checkpoint: str | None = None
    samples: int | None = None
    seed: int = 0
    steps: int | None = None
    guidance: float | None = None
    temperature: float | None = None
    solver: str | None = None
    every: int = DEFAULT_EVERY
    free_threshold: float = 0.8
    occupied_threshold: float = 0.2
    floor: str | None = None
    depth_model: str | None = None
    seg_model: str | None = None
    outlier_std_ratio: float | None = None
    outlier_rule: str | None = None
    device: str | None = None
    runtime: str | None = None
    image_topic: str | None = None
    depth_topic: str | None = None
    info_topic: str | None = None
    pose_topic: str | None = None
    pose_convention: str = "optical"
    camera_frame: str | None = None
    map_bag: bool = False
    overwrite: bool = False
    quiet: bool = False


@dataclass
class Frame:
    """One input frame and the pose associated with it (None: no pose).

    A frame from files names its image and depth; one from a bag carries its arrays
    (``rgb``, ``depth_m``) and intrinsics.
    """

    image: Path
    depth: Path | None
    pose: np.ndarray | None
    timestamp: float | None
    rgb: np.ndarray | None = None
    depth_m: np.ndarray | None = None
    intrinsics: tuple[float, float, float, float] | None = None

    @property
    def stem(self) -> str:
        return self.image.stem if self.rgb is None else f"{self.timestamp:.6f}"


def is_bag(path: Path) -> bool:
    """A ROS 1 ``.bag`` file or a ROS 2 bag folder (one holding ``metadata.yaml``)."""
    return (path.is_file() and path.suffix == ".bag") or (path / "metadata.yaml").is_file()


def bag_frames(task: FuseTask) -> list[Frame]:
    """The frames of the bag ``task.frames`` (its arrays in memory)."""
    from flatlands.fusion.bag import read_bag_frames

    topics = {role: topic for role, topic in (
        ("image", task.image_topic), ("depth", task.depth_topic),
        ("camera_info", task.info_topic), ("pose", task.pose_topic)) if topic}
    frames = []
    for frame in read_bag_frames(task.frames, topics, depth_scale=task.depth_scale or 1000.0,
                                 pose_convention=task.pose_convention,
                                 camera_frame=task.camera_frame):
        frames.append(Frame(Path(task.frames), None, frame.camera_to_world, frame.timestamp,
                            rgb=frame.rgb, depth_m=frame.depth,
                            intrinsics=task.intrinsics or frame.intrinsics))
    if not frames:
        raise FlatLandsDataError(task.frames, "no colour image in the bag")
    return frames


def _stamp(path: Path) -> float | None:
    try:
        return float(path.stem)
    except ValueError:
        return None


def list_frames(task: FuseTask) -> list[Frame]:
    """The frames with their depth files and poses (module doc).

    Raises:
        FlatLandsDataError: a missing folder or trajectory, a malformed trajectory, no
            image, or a ``.log`` trajectory with fewer poses than frames.
    """
    from flatlands.fusion.trajectory import associate, nearest_within, read_trajectory
    from flatlands.workflows.complete import list_images, match_depth

    folder = Path(task.frames)
    if is_bag(folder):
        return bag_frames(task)
    if not folder.exists():
        raise FlatLandsDataError(folder, "FRAMES not found (a folder of images or a ROS bag)")
    if not folder.is_dir():
        raise FlatLandsDataError(folder, "FRAMES must be a folder of images or a ROS bag")
    if task.trajectory is None:
        raise FlatLandsDataError(folder, "a folder of images needs --trajectory FILE")
    images = list_images(folder)
    if not images:
        raise FlatLandsDataError(folder, "no .jpg, .jpeg or .png image in the folder")
    poses = read_trajectory(task.trajectory)
    stamps = [_stamp(image) for image in images]
    timed = all(stamp is not None for stamp in stamps)
    depth_dir = Path(task.depth) if task.depth is not None else None
    if depth_dir is not None and not depth_dir.is_dir():
        raise FlatLandsDataError(depth_dir, "--depth must be a folder of depth images")
    depths: list[Path | None] = [None] * len(images)
    if depth_dir is not None:
        depths = [match_depth(image, depth_dir) for image in images]
        if timed and not all(depths):  # TUM: depth files carry their own timestamps
            candidates = sorted((path for path in depth_dir.iterdir()
                                 if path.suffix.lower() in (".png", ".npy")
                                 and _stamp(path) is not None), key=_stamp)
            times = [_stamp(path) for path in candidates]
            for position, stamp in enumerate(stamps):
                index = None if depths[position] else nearest_within(times, stamp)
                if index is not None:
                    depths[position] = candidates[index]
    if poses[0].timestamp is not None:
        if not timed:
            raise FlatLandsDataError(task.trajectory, "a TUM trajectory needs images named by "
                                     "their timestamps (e.g. 1305031102.175304.png)")
        matched = associate(stamps, poses)
        transforms = [None if index is None else poses[index].camera_to_world
                      for index in matched]
    else:
        if len(poses) < len(images):
            raise FlatLandsDataError(task.trajectory, f"{len(poses)} poses for "
                                     f"{len(images)} frames (a .log gives one per frame)")
        transforms = [pose.camera_to_world for pose in poses[:len(images)]]
    return [Frame(image, depth, transform, stamp) for image, depth, transform, stamp
            in zip(images, depths, transforms, stamps, strict=True)]


def default_method() -> tuple[str, str] | None:
    """``(method, model folder)`` of the first shipped open-conditioning sampler, else the
    model for frames (:func:`flatlands.zoo.frame_default`), else None."""
    from flatlands import zoo
    from flatlands.methods import method_classes

    classes = method_classes()
    for model in zoo.shipped_models():
        if (model.conditioning == "open" and model.default and model.method in classes
                and classes[model.method].stochastic):
            return model.method, str(model.folder)
    model = zoo.frame_default()
    return None if model is None else (model.method, str(model.folder))


def fusion_checkpoint(method: str) -> str | None:
    """The folder of the shipped variant of ``method`` for fused maps
    (:func:`flatlands.zoo.fusion_model`), else None (the method's own default serves)."""
    from flatlands import zoo

    model = zoo.fusion_model(method)
    return None if model is None else str(model.folder)


def _complete_task(task: FuseTask) -> Any:
    from flatlands.workflows.complete import CompleteTask, resolve_method

    method, checkpoint = task.method, task.checkpoint
    if method is None:
        if checkpoint is not None:
            raise FlatLandsDataError("--checkpoint", "needs --method (which method it is)")
        chosen = default_method()
        if chosen is None:
            raise FlatLandsDataError("--method", "no shipped model: give --method")
        method, checkpoint = chosen
    elif checkpoint is None:
        checkpoint = fusion_checkpoint(method)
    complete_task = CompleteTask(
        image=task.frames, out=task.out, method=method, checkpoint=checkpoint,
        samples=task.samples, seed=task.seed, steps=task.steps, guidance=task.guidance,
        temperature=task.temperature, solver=task.solver, runtime=task.runtime, depth=task.depth,
        depth_scale=task.depth_scale, intrinsics=task.intrinsics, floor=task.floor,
        depth_model=task.depth_model, seg_model=task.seg_model,
        outlier_std_ratio=task.outlier_std_ratio, outlier_rule=task.outlier_rule,
        device=task.device, overwrite=task.overwrite, quiet=task.quiet)
    return resolve_method(complete_task)


class Fusion:
    """The running fusion of one sequence: the grid (with its completion layers) and the
    camera path."""

    def __init__(self, context: Any) -> None:
        from flatlands.fusion.grid import FusedGrid

        self.context = context
        self.grid = FusedGrid()
        self.world_to_floor: np.ndarray | None = None
        self.path: list[Any] = []
        self.completions = 0

    def add(self, frame: Frame) -> dict[str, Any]:
        """Observe one frame and fuse it; returns its record facts. Raises
        :class:`~flatlands.frontend.validity.FrontEndError` (skipped frames: a file that
        cannot be read, a bad pose, a rejected floor fit)."""
        from flatlands.frontend.geometry import Plane, align_to_floor
        from flatlands.frontend.pipeline import observe_frame
        from flatlands.frontend.validity import FrontEndError
        from flatlands.fusion.pose import frame_on_floor, world_to_floor
        from flatlands.workflows.complete import load_frame

        if frame.rgb is not None:  # from a bag
            from flatlands.frontend.intrinsics import Intrinsics

            rgb, depth = frame.rgb, frame.depth_m
            height, width = rgb.shape[:2]
            intrinsics = Intrinsics(*frame.intrinsics, width=width, height=height)
        else:
            try:
                rgb, depth, intrinsics = load_frame(self.context, frame.image, frame.depth)
            except FlatLandsDataError as error:  # one bad file skips its frame, not the run
                raise FrontEndError(f"unreadable frame: {error}") from error
        options = dict(floor=self.context.floor, depth_model=self.context.depth_model,
                       segmenter=self.context.segmenter, config=self.context.config)
        if self.world_to_floor is None:  # the first frame's floor is the map's
            observed = observe_frame(rgb, depth, intrinsics, **options)
            floor_frame = align_to_floor(Plane(observed.plane_normal_camera,
                                               observed.camera_height_m))
            transform = world_to_floor(frame.pose, floor_frame)
            pose, _ = frame_on_floor(frame.pose, transform)
        else:
            transform = self.world_to_floor
            pose, plane = frame_on_floor(frame.pose, transform)
            if not plane.offset > 0:
                raise FrontEndError("bad pose: the camera is not above the map's floor")
            observed = observe_frame(rgb, depth, intrinsics, plane=plane, **options)
        self.world_to_floor = transform
        cells = self.grid.insert(observed.observed_floor, observed.footprint, pose)
        self.path.append(pose)
        return {"x_m": pose.x_m, "y_m": pose.y_m, "yaw_deg": math.degrees(pose.yaw_rad),
                "camera_height_m": observed.camera_height_m, "observed_cells": cells,
                "observed_floor_cells": observed.observed_floor_cells,
                "timings": observed.timings}

    def complete(self, seed: int) -> dict[str, Any]:
        """Complete the window at the latest pose and write it back: P(floor) is the mean of
        the K completions (a deterministic learned method's own probability), the variance
        ``P (1 - P)``, and for K > 1 whether every completion says floor."""
        pose = self.path[-1]
        observed_floor, unobserved = self.grid.window(pose)
        start = time.perf_counter()
        completions, probability = self.context.method.complete_with_probability(
            observed_floor[None], unobserved[None], self.context.task.samples, seed=[seed])
        seconds = time.perf_counter() - start
        probability = probability[0].astype(np.float64)
        agree = completions[0].all(axis=0) if completions.shape[1] > 1 else None
        written = self.grid.write_completion(probability, pose,
                                             probability * (1 - probability), agree)
        self.completions += 1
        return {"completed_cells": written, "completion_s": seconds}


def _snapshot(fusion: Fusion, frame: Frame, position: int
              ) -> tuple[float, np.ndarray, tuple[float, float]]:
    """``(time s, floor probability, map origin (x, y) m)`` of the map now, for map.bag (a
    frame without a timestamp is stamped by its position)."""
    stamp = frame.timestamp if frame.timestamp is not None else float(position)
    return stamp, fusion.grid.floor_probability(), map_origin_m(fusion.grid.origin,
                                                                fusion.grid.shape[0])


def map_origin_m(origin: tuple[float, float], height: int) -> tuple[float, float]:
    """The map image's lower-left corner in the first frame's floor frame, metres, for the
    fused grid's origin cell ``(R0, C0)`` and ``height`` rows (``map_server``: pixel ``(i, j)``
    has its centre at ``origin + ((j + 0.5) r, (H - i - 0.5) r)``)."""
    return -(origin[1] + 0.5) * CELL_SIZE_M, (origin[0] - height + 0.5) * CELL_SIZE_M


def marked_free(probability: np.ndarray, agree: np.ndarray | None = None,
                free_threshold: float = 0.8) -> np.ndarray:
    """bool ``(H, W)``: the completed cells the fused map marks free (:func:`trinary_map`, the
    trajectory study), P >= ``free_threshold`` (NaN, never completed: not) unless ``agree``
    is 0 there (one of the K samples said
    non-floor; NaN sets no condition)."""
    marked = np.nan_to_num(probability, nan=0.0) >= free_threshold
    if agree is not None:
        marked &= np.asarray(agree) != 0
    return marked


def trinary_map(probability: np.ndarray, observed: np.ndarray | None = None,
                free_threshold: float = 0.8, occupied_threshold: float = 0.2,
                agree: np.ndarray | None = None) -> np.ndarray:
    """uint8 ``map_server`` levels of a fused floor probability (NaN = unknown), by the rule
    of ``flatlands complete``: an observed cell is free where its P >= 0.5 (its log-odds
    favour floor) and occupied below; a completed cell is free where P >= ``free_threshold``
    unless ``agree`` (float, :attr:`~flatlands.fusion.grid.FusedGrid.completed_agree`) is 0
    there (one of its K samples said non-floor; NaN sets no condition), occupied where P <=
    ``occupied_threshold``, unknown otherwise; cells neither observed nor completed are
    unknown. ``observed`` None treats every known cell as observed."""
    levels = np.full(probability.shape, UNKNOWN_LEVEL, dtype=np.uint8)
    known = ~np.isnan(probability)
    seen = known if observed is None else known & observed
    completed = known & ~seen
    free = marked_free(probability, agree, free_threshold)
    levels[seen & (probability >= 0.5)] = FREE_LEVEL
    levels[seen & (probability < 0.5)] = OCCUPIED_LEVEL
    levels[completed & free] = FREE_LEVEL
    levels[completed & (probability <= occupied_threshold)] = OCCUPIED_LEVEL
    return levels


def map_yaml(image_name: str, origin: tuple[float, float], height: int,
             mode: str = "trinary") -> str:
    """``map_server`` YAML of the fused map: image column along the map's x (the first
    frame's right), row 0 at its largest y (the first frame's forward); the origin is the
    image's lower-left corner in the floor frame of the first frame. ``mode`` ``trinary``
    (``map_saver``'s thresholds) or ``scale`` (thresholds 0 and 1, so that Nav2 passes
    ``round(100 (1 - P))`` through)."""
    origin_x, origin_y = map_origin_m(origin, height)
    occupied, free = (0.65, 0.196) if mode == "trinary" else (1.0, 0.0)
    return (f"image: {image_name}\nresolution: {CELL_SIZE_M!r}\n"
            f"origin: [{origin_x!r}, {origin_y!r}, 0.0]\nnegate: 0\n"
            f"occupied_thresh: {occupied!r}\nfree_thresh: {free!r}\nmode: {mode}\n")


def scale_png(probability: np.ndarray) -> Any:
    """The ``mode: scale`` image of a fused floor probability (NaN = unknown): grey
    ``round(255 P)``, alpha 0 where unknown (a greyscale + alpha PNG)."""
    from PIL import Image

    known = ~np.isnan(probability)
    grey = np.round(255 * np.clip(np.nan_to_num(probability), 0.0, 1.0)).astype(np.uint8)
    alpha = np.where(known, 255, 0).astype(np.uint8)
    return Image.fromarray(np.stack([grey, alpha], axis=-1), mode="LA")


def occupancy_grid(probability: np.ndarray, origin: tuple[float, float]
                   ) -> dict[str, np.ndarray]:
    """nav_msgs/OccupancyGrid of a fused floor probability (image rows top-down, NaN =
    unknown) and the grid's origin cell: ``data`` int8 ``(H, W)`` rows from the map's
    bottom, -1 unknown, else ``round(100 (1 - P))``; ``resolution``, ``width``,
    ``height`` and ``origin`` (``x, y, z, qx, qy, qz, qw``, the lower-left corner)."""
    from flatlands.fusion.bag import occupancy_values

    height, width = probability.shape
    origin_x, origin_y = map_origin_m(origin, height)
    return {"data": np.ascontiguousarray(occupancy_values(probability)[::-1]),
            "resolution": np.float64(CELL_SIZE_M), "width": np.int64(width),
            "height": np.int64(height),
            "origin": np.array([origin_x, origin_y, 0.0, 0.0, 0.0, 0.0, 1.0])}


def _rgba(values: np.ndarray, full_scale: float) -> Any:
    from PIL import Image

    known = ~np.isnan(values)
    grey = np.clip(np.nan_to_num(values) / full_scale * 255, 0, 255).round().astype(np.uint8)
    alpha = np.where(known, 255, 0).astype(np.uint8)
    return Image.fromarray(np.stack([grey, grey, grey, alpha], axis=-1), mode="RGBA")


def _trajectory_png(levels: np.ndarray, fusion: Fusion) -> Any:
    from PIL import Image, ImageDraw

    colours = {FREE_LEVEL: (255, 255, 255), OCCUPIED_LEVEL: (40, 40, 40),
               UNKNOWN_LEVEL: (160, 160, 160)}
    image = np.zeros((*levels.shape, 3), dtype=np.uint8)
    for level, colour in colours.items():
        image[levels == level] = colour
    completed = fusion.grid.observations == 0
    image[completed & (levels == FREE_LEVEL)] = (190, 230, 190)  # completed floor
    picture = Image.fromarray(image)
    draw = ImageDraw.Draw(picture)
    points = [fusion.grid.cell_of(pose.x_m, pose.y_m)[::-1] for pose in fusion.path]
    if len(points) > 1:
        draw.line(points, fill=(220, 30, 30), width=2)
    for col, row in points:
        draw.ellipse((col - 2, row - 2, col + 2, row + 2), fill=(220, 30, 30))
    return picture


def write_fused(out: Path, fusion: Fusion, free_threshold: float = 0.8,
                occupied_threshold: float = 0.2) -> dict[str, Any]:
    """Write the map files of ``fusion`` into ``out`` (each atomically); returns their cell
    counts."""
    from PIL import Image

    probability = fusion.grid.floor_probability()
    levels = trinary_map(probability, fusion.grid.observed(), free_threshold,
                         occupied_threshold, fusion.grid.completed_agree)
    height = levels.shape[0]
    observed = fusion.grid.observed()  # a cell completed, then observed, shows no variance
    images = {"map.pgm": (Image.fromarray(levels), "PPM"),
              "map_scale.png": (scale_png(probability), "PNG"),
              "floor_probability.png": (_rgba(probability, 1.0), "PNG"),
              "variance.png": (_rgba(np.where(observed, np.nan,
                                              fusion.grid.completed_variance), 0.25), "PNG"),
              "trajectory.png": (_trajectory_png(levels, fusion), "PNG")}
    for name, (image, image_format) in images.items():
        atomic_write(out / name, lambda file, image=image, image_format=image_format:
                     image.save(file, format=image_format))
    atomic_write_text(out / "map.yaml", map_yaml("map.pgm", fusion.grid.origin, height))
    atomic_write_text(out / "map_scale.yaml", map_yaml("map_scale.png", fusion.grid.origin,
                                                       height, mode="scale"))
    grid = occupancy_grid(probability, fusion.grid.origin)
    atomic_write(out / "occupancy_grid.npz", lambda file: np.savez(file, **grid))
    return {"map_cells": [int(levels.shape[0]), int(levels.shape[1])],
            "observed_cells": int(observed.sum()),
            "observed_floor_cells": int(fusion.grid.observed_floor().sum()),
            "completed_cells": int((~observed & ~np.isnan(probability)).sum()),
            "free_cells": int((levels == FREE_LEVEL).sum()),
            "occupied_cells": int((levels == OCCUPIED_LEVEL).sum()),
            "unknown_cells": int((levels == UNKNOWN_LEVEL).sum())}


def _check_frame_options(task: FuseTask, frames: list[Frame], from_bag: bool) -> None:
    """Options every frame needs, checked once before the first frame (a wrong one would
    otherwise skip every frame as unreadable)."""
    if from_bag:
        return
    if task.depth_scale is None and any(frame.depth is not None
                                        and frame.depth.suffix.lower() == ".png"
                                        for frame in frames):
        raise FlatLandsDataError("--depth-scale", "the depth files are 16-bit PNGs: give "
                                 "their units per metre (TUM: 5000, NYU: 1000)")
    if task.intrinsics is not None and not all(math.isfinite(value) and value > 0
                                               for value in task.intrinsics[:2]):
        raise FlatLandsDataError("--intrinsics", f"fx and fy must be numbers > 0, got "
                                 f"{task.intrinsics[0]:g} and {task.intrinsics[1]:g}")


def fuse(task: FuseTask) -> int:
    """Run ``flatlands fuse`` (module doc); the exit status (0, or 2 when no frame was
    fused)."""
    from tqdm import tqdm

    from flatlands.frontend.validity import FrontEndError
    from flatlands.methods import observation_seed
    from flatlands.workflows.complete import build_context, height_warning

    if task.every < 1:
        raise FlatLandsDataError("--every", f"must be >= 1, got {task.every}")
    if not 0.0 <= task.occupied_threshold < task.free_threshold <= 1.0:
        raise FlatLandsDataError("--free-threshold", "need 0 <= --occupied-threshold < "
                                 f"--free-threshold <= 1, got {task.occupied_threshold} and "
                                 f"{task.free_threshold}")
    out = Path(task.out)
    check_replaceable(out, "summary.json", "flatlands fuse", task.overwrite)
    frames = list_frames(task)
    complete_task = _complete_task(task)
    from_bag = frames[0].rgb is not None
    _check_frame_options(task, frames, from_bag)
    if from_bag:  # the bag holds the depth and the camera info
        complete_task = replace(complete_task, depth=str(task.frames),
                                intrinsics=frames[0].intrinsics)
    context, model_loading = build_context(complete_task)
    fusion = Fusion(context)
    records: list[dict[str, Any]] = []
    skipped: dict[str, int] = {}
    started = time.perf_counter()
    accepted = 0
    lines = []
    snapshots: list[tuple[float, np.ndarray, tuple[float, float]]] = []
    for position, frame in enumerate(tqdm(frames, desc="fuse", unit="frame",
                                          disable=task.quiet)):
        record: dict[str, Any] = {"frame": position, "image": str(frame.image),
                                  "depth": None if frame.depth is None else str(frame.depth),
                                  "stem": frame.stem, "timestamp": frame.timestamp,
                                  "status": "fused"}
        reason = None
        if frame.pose is None:
            reason = "no pose within 20 ms" if frame.timestamp is not None else "no pose"
        elif (frame.depth_m is None) if from_bag else (task.depth is not None
                                                        and frame.depth is None):
            reason = "missing depth"
        if reason is None:
            try:
                record.update(fusion.add(frame))
                accepted += 1
                if accepted % task.every == 0:
                    record.update(fusion.complete(observation_seed(task.seed, frame.stem)))
                    snapshots.append(_snapshot(fusion, frame, position))
            except FrontEndError as error:
                reason = (error.reason if error.reason.startswith(("bad pose", "unreadable"))
                          else f"rejected floor fit: {error.reason}")
        if reason is not None:
            key = reason.split(":")[0]  # no pose, missing depth, unreadable frame, bad pose,
            # rejected floor fit
            skipped[key] = skipped.get(key, 0) + 1
            record.update(status="skipped", reason=reason)
        records.append(record)
        lines.append(json.dumps(record))
    if accepted == 0:  # nothing is written: say why, with the first frame of each reason
        first: dict[str, str] = {}
        for record in records:
            first.setdefault(record["reason"].split(":")[0],
                             f"{Path(record['image']).name}: {record['reason']}")
        raise FlatLandsDataError(task.frames, "no frame could be fused: " + "; ".join(
            f"{count} {key} (first {first[key]})" for key, count in skipped.items()))
    out.mkdir(parents=True, exist_ok=True)
    first_fused = next(record for record in records if record["status"] == "fused")
    warning = height_warning(first_fused["camera_height_m"])
    if warning is not None:  # the first frame's floor is the map's
        print(f"flatlands fuse: warning: {Path(first_fused['image']).name}: {warning}",
              file=sys.stderr)
    if accepted % task.every != 0:  # the last accepted frame is always completed
        last = next(record for record in reversed(records) if record["status"] == "fused")
        last.update(fusion.complete(observation_seed(task.seed, last["stem"])))
        snapshots.append(_snapshot(fusion, frames[last["frame"]], last["frame"]))
        lines = [json.dumps(record) for record in records]
    seconds = time.perf_counter() - started
    atomic_write_text(out / "frames.jsonl", "\n".join(lines) + "\n")
    counts = write_fused(out, fusion, task.free_threshold, task.occupied_threshold)
    (out / "map.bag").unlink(missing_ok=True)  # an --overwrite run keeps no stale bag
    if task.map_bag:
        from flatlands.fusion.bag import write_occupancy_bag

        write_occupancy_bag(out / "map.bag", snapshots, CELL_SIZE_M)
    summary = {"frames": str(task.frames), "depth": task.depth,
               "trajectory": str(task.trajectory), "method": complete_task.method,
               "checkpoint": complete_task.checkpoint, "samples": complete_task.samples,
               "seed": task.seed, "every": task.every,
               "method_settings": context.method.settings(), "floor": context.floor,
               "front_end_config": context.config.to_dict(), "frames_total": len(frames),
               "frames_fused": accepted, "skipped": skipped,
               "completions": fusion.completions, "model_loading_s": model_loading,
               "seconds": seconds, "frames_per_second": len(frames) / seconds,
               "map_rule": "observed cells: P(floor) = sigmoid of the fused log-odds, free "
               "where P >= 0.5, occupied below; cells never observed: the latest "
               "completion's P (the K samples' mean or a deterministic model's own), free "
               f"where P >= {task.free_threshold:g} and, for K > 1, every sample says "
               f"floor, occupied where P <= {task.occupied_threshold:g}, unknown otherwise; "
               "unknown where neither. map_scale.png (mode scale): grey 255 P, alpha 0 "
               "where unknown. occupancy_grid.npz: nav_msgs/OccupancyGrid values, "
               "round(100 (1 - P)), -1 unknown.",
               **counts}
    atomic_write_json(out / "summary.json", summary)
    print(f"fused {accepted} of {len(frames)} frames ({len(frames) / seconds:.1f} frames/s, "
          f"{fusion.completions} completions by {complete_task.method}); map "
          f"{counts['map_cells'][0]} x {counts['map_cells'][1]} cells in {out}")
    return 0


__all__ = ["FuseTask", "default_method", "fuse", "list_frames", "marked_free", "trinary_map"]
