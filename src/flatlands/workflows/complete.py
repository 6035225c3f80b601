"""One camera frame (or a folder of them) to K floor-map completions: the library side of
``flatlands complete``.

Per frame: the front end (:func:`flatlands.frontend.pipeline.observe_frame`) turns the
image and its depth (given, or estimated by Depth Pro) into F_obs and U; a completion
method draws K clamped completions; :func:`flatlands.frontend.outputs.write_outputs`
writes the output folder.

Batch mode (IMAGE is a folder): every ``.jpg``/``.jpeg``/``.png`` in it, sorted by name,
goes to ``OUT/<image stem>/``. With ``--depth DIR``, the depth of image ``rgb_X.<ext>`` is
the first file that exists of ``DIR/depth_X.png``, ``DIR/depth_X.npy``, ``DIR/rgb_X.png``,
``DIR/rgb_X.npy``; of any other image ``S.<ext>`` it is ``DIR/S.png`` or ``DIR/S.npy``
(the image file itself is never its own depth). Files that are some image's depth are not
images (so RGB and depth may share one folder). A rejected frame is reported and the rest
go on; ``OUT/frames.json`` lists every frame with its status (``completed``, ``rejected``:
the front end's validity filter, ``error``: bad input), reason and timings.

Seeds: a single frame's completions use ``--seed`` as is; in batch mode frame ``S`` uses
``observation_seed(seed, S)`` (its image stem), so frames get independent samples and a
frame's samples do not depend on the others. Both are recorded in ``summary.json``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from flatlands.errors import FlatLandsDataError
from flatlands.files import atomic_write_json, check_replaceable, read_json
from flatlands.grid import CAMERA_HEIGHT_M

IMAGE_SUFFIXES: tuple[str, ...] = (".jpg", ".jpeg", ".png")
"""Images batch mode picks up (case-insensitive)."""


@dataclass(frozen=True)
class CompleteTask:
    """What ``flatlands complete`` was asked to do (its options, by the same names).

    Attributes:
        image: an RGB image, or a folder of them (batch mode).
        out: the output folder.
        method: registered completion method; ``checkpoint`` its model folder. None: the
            shipped model for frames (:func:`flatlands.zoo.frame_default`).
        samples: K completions per frame (>= 1; None: 4 for a shipped default sampler,
            else 1).
        seed: run seed.
        steps, guidance, temperature: sampler settings (None: the method's defaults).
        runtime: a learned method's network runtime, ``torch`` or ``onnx`` (None: torch).
        solver: a sampler's ODE solver (None: the method's default).
        free_threshold, occupied_threshold: the trinary map's thresholds on P(floor)
            (:func:`flatlands.frontend.rosmap_writer.trinary_levels`).
        depth: metric depth file (a folder in batch mode); None: Depth Pro estimates it.
        depth_scale: stored depth units per metre (16-bit PNG depth).
        intrinsics: pinhole ``(fx, fy, cx, cy)`` in pixels.
        floor: ``segformer`` or ``geometric`` (None: geometric with a depth, else segformer).
        depth_model, seg_model: Depth Pro / SegFormer model folders or hub ids.
        range_m: radius of the valid disc around the camera, metres (None: the whole map).
        outlier_std_ratio, outlier_rule: the front end's outlier threshold and rule (None:
            the paper's).
        device: where the models run (None: CUDA when available).
        overwrite: replace existing output folders.
        quiet: no progress bar.
    """

    image: str
    out: str
    method: str | None = None
    samples: int | None = None
    seed: int = 0
    checkpoint: str | None = None
    steps: int | None = None
    guidance: float | None = None
    temperature: float | None = None
    runtime: str | None = None
    solver: str | None = None
    free_threshold: float = 0.8
    occupied_threshold: float = 0.2
    depth: str | None = None
    depth_scale: float | None = None
    intrinsics: tuple[float, float, float, float] | None = None
    floor: str | None = None
    depth_model: str | None = None
    seg_model: str | None = None
    range_m: float | None = None
    outlier_std_ratio: float | None = None
    outlier_rule: str | None = None
    device: str | None = None
    overwrite: bool = False
    quiet: bool = False


def front_end_config(outlier_std_ratio: float | None = None,
                     outlier_rule: str | None = None, **settings: Any) -> Any:
    """The front end's :class:`~flatlands.frontend.pipeline.FrontEndConfig` from ``settings``
    and an optional outlier threshold and rule; a bad value is refused naming
    ``--outlier-std-ratio``."""
    from flatlands.frontend.pipeline import FrontEndConfig  # the frontend extra, imported late

    if outlier_std_ratio is not None:
        settings["outlier_std_ratio"] = outlier_std_ratio
    if outlier_rule is not None:
        settings["outlier_rule"] = outlier_rule
    try:
        return FrontEndConfig(**settings)
    except ValueError as error:
        raise FlatLandsDataError("--outlier-std-ratio", str(error)) from error


# ------------------------------------------------------------------ inputs
def list_images(folder: Path) -> list[Path]:
    """The images of a batch folder: visible ``.jpg``/``.jpeg``/``.png`` files, sorted."""
    return sorted(path for path in folder.iterdir()
                  if path.is_file() and not path.name.startswith(".")
                  and path.suffix.lower() in IMAGE_SUFFIXES)


def depth_candidates(image: Path, depth_dir: Path) -> list[Path]:
    """Where the depth of ``image`` may be, in order (module doc)."""
    stems = [image.stem]
    if image.stem.startswith("rgb_"):
        stems.insert(0, "depth_" + image.stem[len("rgb_"):])
    return [depth_dir / f"{stem}{suffix}" for stem in stems for suffix in (".png", ".npy")]


def match_depth(image: Path, depth_dir: Path) -> Path | None:
    """The first existing depth candidate of ``image`` that is not the image itself."""
    for candidate in depth_candidates(image, depth_dir):
        if candidate.is_file() and not (image.exists() and candidate.samefile(image)):
            return candidate
    return None


@dataclass
class Context:
    """What every frame of a run shares: task, models and the method (built once)."""

    task: CompleteTask
    floor: str
    config: Any
    method: Any
    depth_model: Any = None
    segmenter: Any = None


def _intrinsics(task: CompleteTask, image: Path, width: int, height: int):
    from flatlands.frontend.intrinsics import Intrinsics

    if task.intrinsics is None:
        return None
    fx, fy, cx, cy = task.intrinsics
    where = f"{image} (--intrinsics)"
    try:
        intrinsics = Intrinsics(fx=fx, fy=fy, cx=cx, cy=cy, width=width, height=height)
    except ValueError as error:
        raise FlatLandsDataError(where, str(error)) from error
    if not (-0.5 <= cx <= width - 0.5 and -0.5 <= cy <= height - 0.5):
        raise FlatLandsDataError(where, f"principal point ({cx:g}, {cy:g}) lies outside the "
                                        f"{width} x {height} image")
    return intrinsics


def _check_arguments(task: CompleteTask, floor: str) -> None:
    """Rules between options that hold for every frame (bad ones: exit 2)."""
    if task.samples < 1:
        raise FlatLandsDataError("--samples", f"K must be >= 1, got {task.samples}")
    if task.depth_scale is not None and not (math.isfinite(task.depth_scale)
                                             and task.depth_scale > 0):
        raise FlatLandsDataError("--depth-scale", f"must be a number > 0, got "
                                                  f"{task.depth_scale}")
    if task.range_m is not None and not (math.isfinite(task.range_m) and task.range_m > 0):
        raise FlatLandsDataError("--range", f"must be a number > 0, got {task.range_m}")
    if not 0.0 <= task.occupied_threshold < task.free_threshold <= 1.0:
        raise FlatLandsDataError("--free-threshold", "need 0 <= --occupied-threshold < "
                                 f"--free-threshold <= 1, got {task.occupied_threshold} and "
                                 f"{task.free_threshold}")
    if task.depth is None and task.depth_model is None:
        raise FlatLandsDataError(task.image, "no --depth given: needs --depth-model DIR "
                                             "(Depth Pro) to estimate it")
    if task.depth is not None and task.intrinsics is None and task.depth_model is None:
        raise FlatLandsDataError(task.depth, "a given depth map needs --intrinsics FX FY CX CY "
                                             "(flatlands complete can also estimate them with "
                                             "--depth-model)")
    if floor == "segformer" and task.seg_model is None:
        raise FlatLandsDataError(task.image, "--floor segformer needs --seg-model DIR")
    if floor != "segformer" and task.seg_model is not None:
        raise FlatLandsDataError("--seg-model", f"is used only with --floor segformer (the "
                                 f"floor here is {floor})")
    from flatlands.frontend.image_ops import is_hub_id

    for option, folder in (("--depth-model", task.depth_model), ("--seg-model", task.seg_model)):
        if folder is not None and not Path(folder).is_dir() and not is_hub_id(folder):
            raise FlatLandsDataError(folder, f"{option} folder not found (give a model folder "
                                     "or a hub id such as owner/name)")
    from flatlands.zoo import folder_or_shipped

    if task.checkpoint is not None and not Path(folder_or_shipped(task.checkpoint)).exists():
        raise FlatLandsDataError(task.checkpoint, "--checkpoint not found (a model folder, a "
                                 "training run or a shipped id: flatlands models)")


def _build_method(task: CompleteTask) -> Any:
    from flatlands.evaluation.sources import check_sampler_options
    from flatlands.methods import create_method, method_classes

    options = {key: value for key, value in (("steps", task.steps),
                                             ("guidance", task.guidance),
                                             ("temperature", task.temperature),
                                             ("solver", task.solver))
               if value is not None}
    cls = method_classes().get(task.method)
    if cls is not None and cls.needs_checkpoint and task.device is not None:
        options["device"] = task.device
    if cls is not None and cls.needs_checkpoint and task.runtime is not None:
        options["runtime"] = task.runtime
    try:
        check_sampler_options(task.method, options)
        return create_method(task.method, task.checkpoint, conditioning="open", **options)
    except (KeyError, ValueError) as error:
        raise FlatLandsDataError("--method", str(error.args[0] if error.args else error)
                                 ) from error


def _device(task: CompleteTask) -> str:
    if task.device is not None:
        return task.device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def build_context(task: CompleteTask) -> tuple[Context, float]:
    from flatlands.frontend.bev import BEVConfig

    floor = floor_source(task)
    _check_arguments(task, floor)
    config = front_end_config(task.outlier_std_ratio, task.outlier_rule, seed=task.seed)
    if task.range_m is not None:
        config = replace(config, bev=BEVConfig(range_m=task.range_m))
    method = _build_method(task)
    start = time.perf_counter()
    context = Context(task=task, floor=floor, config=config, method=method)
    if task.depth_model is not None:
        from flatlands.frontend.depth_model import DepthProEstimator

        context.depth_model = DepthProEstimator.from_folder(task.depth_model,
                                                            device=_device(task))
    if floor == "segformer":
        from flatlands.frontend.segmentation import SegFormerFloorSegmenter

        context.segmenter = SegFormerFloorSegmenter.from_folder(task.seg_model,
                                                                device=_device(task))
    return context, time.perf_counter() - start


# ------------------------------------------------------------------ one frame
def load_frame(context: Context, image: Path, depth_path: Path | None):
    from flatlands.frontend.depth_io import load_depth, load_rgb

    rgb = load_rgb(image)
    height, width = rgb.shape[:2]
    intrinsics = _intrinsics(context.task, image, width, height)
    depth = None
    if depth_path is not None:
        depth = load_depth(depth_path, context.task.depth_scale, expected_shape=(height, width))
    return rgb, depth, intrinsics


def _summary(context: Context, image: Path, depth_path: Path | None, frame: Any,
             intrinsics_given: bool, frame_seed: int, timings: dict[str, float]
             ) -> dict[str, Any]:
    task = context.task
    facts = frame.to_summary()
    return {
        "image": str(image),
        "depth": str(depth_path) if depth_path is not None else None,
        "depth_source": "file" if depth_path is not None else "depth model",
        "depth_model": task.depth_model,
        "floor": context.floor,
        "seg_model": task.seg_model if context.floor == "segformer" else None,
        "intrinsics": facts.pop("intrinsics"),
        "intrinsics_source": "--intrinsics" if intrinsics_given else "depth model",
        **{key: value for key, value in facts.items() if key != "timings"},
        "method": task.method,
        "checkpoint": task.checkpoint,
        "method_settings": context.method.settings(),
        "samples": task.samples,
        "seed": task.seed,
        "frame_seed": frame_seed,
        "front_end_config": context.config.to_dict(),
        "timings": timings,
    }


def _process(context: Context, image: Path, depth_path: Path | None, out: Path,
             frame_seed: int) -> dict[str, Any]:
    """Observe, complete and write one frame; returns its summary. Raises
    :class:`FlatLandsDataError` (bad input) or :class:`FrontEndError` (rejected)."""
    from flatlands.frontend.outputs import complete_observation, write_outputs
    from flatlands.frontend.pipeline import observe_frame

    start = time.perf_counter()
    rgb, depth, intrinsics = load_frame(context, image, depth_path)
    loading = time.perf_counter() - start
    try:
        frame = observe_frame(rgb, depth, intrinsics, floor=context.floor,
                              depth_model=context.depth_model, segmenter=context.segmenter,
                              config=context.config)
    except ValueError as error:
        from flatlands.frontend.validity import FrontEndError

        if isinstance(error, FrontEndError | FlatLandsDataError):
            raise
        raise FlatLandsDataError(image, str(error)) from error
    start = time.perf_counter()
    completion = complete_observation(frame, context.method, context.task.samples, frame_seed)
    timings = {"loading": loading, **frame.timings, "completion": time.perf_counter() - start}
    summary = _summary(context, image, depth_path, frame, intrinsics is not None, frame_seed,
                       timings)
    return write_outputs(out, frame, completion, rgb, summary,
                         overwrite=context.task.overwrite,
                         free_threshold=context.task.free_threshold,
                         occupied_threshold=context.task.occupied_threshold)


PLAUSIBLE_HEIGHT_M: tuple[float, float] = (0.5 * CAMERA_HEIGHT_M, 2.0 * CAMERA_HEIGHT_M)
"""Camera heights (m) ``flatlands complete`` takes without a warning: within a factor 2 of
the SPEC camera's; outside, a wrong ``--depth-scale`` or focal length is the likely cause."""


def height_warning(camera_height_m: float) -> str | None:
    """A warning when the fitted camera height (m) is implausible for the SPEC camera, else
    None (the map is still written: a low robot camera is possible)."""
    low, high = PLAUSIBLE_HEIGHT_M
    if low <= camera_height_m <= high:
        return None
    return (f"the camera is {camera_height_m:.2f} m above the fitted floor, the SPEC camera "
            f"{CAMERA_HEIGHT_M:g} m; if that is wrong, check --depth-scale (depth units per "
            "metre) and --intrinsics")


# ------------------------------------------------------------------ modes
def _run_single(task: CompleteTask, image: Path) -> int:
    from flatlands.frontend.validity import FrontEndError

    depth_path = None
    if task.depth is not None:
        depth_path = Path(task.depth)
        if depth_path.is_dir():
            raise FlatLandsDataError(depth_path, "--depth must be a file when IMAGE is a file")
        if not depth_path.is_file():
            raise FlatLandsDataError(depth_path, "depth file not found")
    out = Path(task.out)
    check_replaceable(out, "summary.json", "flatlands complete", task.overwrite)
    context, model_loading = build_context(task)
    try:
        summary = _process(context, image, depth_path, out, task.seed)
    except FrontEndError as error:
        raise FlatLandsDataError(image, str(error)) from error
    warning = height_warning(summary["camera_height_m"])
    if warning is not None:
        print(f"flatlands complete: warning: {image.name}: {warning}", file=sys.stderr)
    cells = summary["map_cells"]
    print(f"wrote {out}: {summary['observed_floor_cells']} observed floor cells, "
          f"{summary['unobserved_cells']} unobserved, K = {task.samples}; map "
          f"{cells['free']} free, {cells['occupied']} occupied, {cells['unknown']} unknown "
          f"(camera {summary['camera_height_m']:.2f} m above the floor, models loaded in "
          f"{model_loading:.1f} s)")
    return 0


def _batch_frames(task: CompleteTask, folder: Path) -> list[tuple[Path, Path | None]]:
    images = list_images(folder)
    depth_dir = None
    if task.depth is not None:
        depth_dir = Path(task.depth)
        if not depth_dir.is_dir():
            raise FlatLandsDataError(depth_dir, "--depth must be a folder when IMAGE is a "
                                                "folder (batch mode)")
    depths = {image: match_depth(image, depth_dir) if depth_dir else None for image in images}
    depth_files = {path.resolve() for path in depths.values() if path is not None}
    frames = [(image, depths[image]) for image in images if image.resolve() not in depth_files]
    if not frames:
        raise FlatLandsDataError(folder, "no .jpg, .jpeg or .png image in the folder")
    stems: dict[str, Path] = {}
    for image, _ in frames:
        if image.stem in stems:
            raise FlatLandsDataError(folder, f"images {stems[image.stem].name} and {image.name} "
                                             f"share the stem {image.stem!r} (outputs go to "
                                             "OUT/<stem>/)")
        stems[image.stem] = image
    return frames


def floor_source(task: CompleteTask) -> str:
    """Where the floor pixels come from: ``--floor``, else geometric with a depth and
    SegFormer without."""
    return task.floor or ("geometric" if task.depth is not None else "segformer")


BATCH_UNSET: tuple[str, ...] = ("out", "overwrite", "quiet", "device")
"""Task fields that do not change a batch's outputs (not compared when it resumes)."""


def batch_settings(task: CompleteTask) -> dict[str, Any]:
    """What a batch's outputs depend on (``frames.json``'s ``settings``), as JSON values."""
    values = {name: getattr(task, name) for name in CompleteTask.__dataclass_fields__
              if name not in BATCH_UNSET}
    for name in ("image", "depth"):  # the same folders however they are typed
        if values[name] is not None:
            values[name] = str(Path(values[name]).resolve())
    values["floor"] = floor_source(task)  # the default, named or not, is the same run
    return json.loads(json.dumps(values))  # tuples -> lists, as read back


def _finished_frames(out: Path, settings: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The completed frames of an earlier batch into ``out`` with the same settings, by
    image file name (their ``OUT/<stem>/`` intact), so a rerun resumes; none when ``out`` is
    new.

    Raises:
        FlatLandsDataError: ``out`` holds something else, or a batch of other settings.
    """
    if not out.exists():
        return {}
    report_path = out / "frames.json"
    if not report_path.is_file():
        raise FlatLandsDataError(out, "output folder already exists and holds no frames.json "
                                 "(use --overwrite to write into it)")
    previous = read_json(report_path, "use --overwrite to redo every frame")
    recorded = previous.get("settings") if isinstance(previous, dict) else None
    if recorded != settings:
        changed = (["(written before batches resumed)"] if not isinstance(recorded, dict)
                   else sorted(key for key in settings.keys() | recorded.keys()
                               if settings.get(key) != recorded.get(key)))
        raise FlatLandsDataError(report_path, f"a batch of other settings ({', '.join(changed)}"
                                 "); use --overwrite to redo every frame, or another --out")
    return {Path(record["image"]).name: record for record in previous.get("frames", [])
            if record.get("status") == "completed"
            and (out / Path(record["image"]).stem / "summary.json").is_file()}


def _run_batch(task: CompleteTask, folder: Path) -> int:
    from tqdm import tqdm

    from flatlands.frontend.validity import FrontEndError
    from flatlands.methods import observation_seed

    frames = _batch_frames(task, folder)
    out = Path(task.out)
    if out.exists() and not out.is_dir():
        raise FlatLandsDataError(out, "exists and is not a folder")
    settings = batch_settings(task)
    done = {} if task.overwrite else _finished_frames(out, settings)
    context, model_loading = build_context(task)
    out.mkdir(parents=True, exist_ok=True)
    records: list[dict[str, Any]] = []
    report = {"images": str(folder), "depth": task.depth, "method": task.method,
              "checkpoint": task.checkpoint, "samples": task.samples, "seed": task.seed,
              "floor": context.floor, "model_loading_s": model_loading, "settings": settings,
              "frames": records}
    bar = tqdm(frames, desc="complete", unit="frame", disable=task.quiet)
    for image, depth_path in bar:
        if image.name in done:  # an earlier run of this command completed it
            records.append(done[image.name])
            continue
        record: dict[str, Any] = {"image": str(image),
                                  "depth": None if depth_path is None else str(depth_path),
                                  "output": None, "status": "completed", "reason": None,
                                  "timings": {}}
        start = time.perf_counter()
        try:
            if task.depth is not None and depth_path is None:
                looked = ", ".join(path.name for path in depth_candidates(image,
                                                                          Path(task.depth)))
                raise FlatLandsDataError(image, f"no depth file in {task.depth} (looked for "
                                                f"{looked})")
            summary = _process(context, image, depth_path, out / image.stem,
                               observation_seed(task.seed, image.stem))
            record["output"] = str(out / image.stem)
            record["timings"] = summary["timings"]
            warning = height_warning(summary["camera_height_m"])
            if warning is not None:
                record["warning"] = warning
                bar.write(f"flatlands complete: warning: {image.name}: {warning}",
                          file=sys.stderr)
        except FrontEndError as error:
            record.update(status="rejected", reason=error.reason)
        except FlatLandsDataError as error:
            record.update(status="error", reason=str(error))
        record["seconds"] = time.perf_counter() - start
        if record["status"] != "completed":
            bar.write(f"flatlands complete: {image.name}: {record['status']}: "
                      f"{record['reason']}", file=sys.stderr)
        records.append(record)
        atomic_write_json(out / "frames.json", report)
    atomic_write_json(out / "frames.json", report)  # also when every frame was done before
    counts = {status: sum(record["status"] == status for record in records)
              for status in ("completed", "rejected", "error")}
    resumed = sum(image.name in done for image, _ in frames)
    earlier = f" ({resumed} by an earlier run)" if resumed else ""
    print(f"{len(records)} frames: {counts['completed']} completed{earlier}, "
          f"{counts['rejected']} rejected, {counts['error']} with bad input; see "
          f"{out / 'frames.json'}")
    return 2 if counts["error"] else 0


DEFAULT_SAMPLES = 4
"""K of ``flatlands complete`` with no ``--method`` when the shipped model for frames is a
sampler (its posterior; a deterministic model gives one completion)."""


def resolve_method(task: CompleteTask) -> CompleteTask:
    """``task`` with a method, a checkpoint and K: with no method, the shipped model for
    frames; with no K, 4 for a stochastic method and 1 for a deterministic one; a learned
    method with no checkpoint loads its shipped open model when the method is built.

    Raises:
        FlatLandsDataError: no method given and none ships.
    """
    if task.method is not None:
        from flatlands.methods import method_classes
        from flatlands.methods.registry import shipped_checkpoint

        cls = method_classes().get(task.method)
        if task.samples is None:  # a sampler's posterior needs several samples
            stochastic = cls is not None and cls.stochastic
            task = replace(task, samples=DEFAULT_SAMPLES if stochastic else 1)
        if task.checkpoint is None and cls is not None and cls.needs_checkpoint:
            try:  # recorded in summary.json: which shipped model completed the frame
                task = replace(task, checkpoint=str(shipped_checkpoint(task.method, "open")))
            except ValueError as error:
                raise FlatLandsDataError("--method", str(error)) from error
        return task
    if task.checkpoint is not None:
        raise FlatLandsDataError("--checkpoint", "needs --method (which method it is)")
    from flatlands.zoo import frame_default

    model = frame_default()
    if model is None:
        raise FlatLandsDataError("--method", "no shipped model for camera frames: give "
                                 "--method (flatlands methods lists them)")
    from flatlands.methods import method_classes

    stochastic = method_classes()[model.method].stochastic  # a deterministic model: K = 1
    samples = (DEFAULT_SAMPLES if stochastic else 1) if task.samples is None else task.samples
    return replace(task, method=model.method, checkpoint=str(model.folder), samples=samples)


def complete(task: CompleteTask) -> int:
    """Run ``flatlands complete`` (module doc); the exit status: 0, or 2 when a batch frame
    had bad input."""
    task = resolve_method(task)
    image = Path(task.image)
    if image.is_dir():
        return _run_batch(task, image)
    if not image.is_file():
        raise FlatLandsDataError(image, "image file or folder not found")
    return _run_single(task, image)
