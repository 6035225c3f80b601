"""``flatlands complete``: one camera frame (or a folder of them) to K floor-map completions.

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

import argparse
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from flatlands.commands._common import (
    add_method_arguments,
    add_outlier_argument,
    frontend_config,
)
from flatlands.errors import FlatLandsDataError
from flatlands.files import atomic_write_json

IMAGE_SUFFIXES: tuple[str, ...] = (".jpg", ".jpeg", ".png")
"""Images batch mode picks up (case-insensitive)."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "complete", help="complete the floor map of a real camera frame (or a folder of them)",
        description="Turn an RGB image (with a metric depth map, or depth estimated by "
        "Depth Pro) into the FlatLands evidence maps, draw K completions with a method, and "
        "write OUT/: observed_floor.png, unobserved.png, sample_<k>.png, "
        "floor_probability.png, variance.png, overlay.png, completion.yaml + .pgm (ROS "
        "map_server: camera at the origin, x forward, y left) and summary.json. IMAGE may be "
        "a folder: each image goes to OUT/<stem>/ and OUT/frames.json lists every frame.",
    )
    parser.add_argument("image", metavar="IMAGE", help="RGB image, or a folder of images")
    parser.add_argument("--depth", default=None, metavar="FILE",
                        help="metric z-depth: .npy in metres, or 16-bit .png with "
                        "--depth-scale (a folder in batch mode: the depth of rgb_X.jpg is "
                        "depth_X.png|.npy, else rgb_X.png|.npy, i.e. the same stem)")
    parser.add_argument("--depth-scale", type=float, default=None, metavar="S",
                        help="stored depth units per metre (e.g. 1000 for millimetres)")
    parser.add_argument("--intrinsics", type=float, nargs=4, default=None,
                        metavar=("FX", "FY", "CX", "CY"),
                        help="pinhole intrinsics in pixels (required with --depth unless "
                        "--depth-model estimates them)")
    parser.add_argument("--floor", choices=("segformer", "geometric"), default=None,
                        help="floor pixels from SegFormer (needs --seg-model) or from the "
                        "depth's dominant horizontal plane (default: geometric with --depth, "
                        "segformer otherwise)")
    parser.add_argument("--depth-model", default=None, metavar="DIR",
                        help="Depth Pro model folder (needed without --depth)")
    parser.add_argument("--seg-model", default=None, metavar="DIR",
                        help="SegFormer model folder (needed with --floor segformer)")
    add_method_arguments(parser, required=True)
    parser.add_argument("--out", required=True, metavar="OUT", help="output folder")
    parser.add_argument("--range", type=float, default=None, metavar="M", dest="range_m",
                        help="valid region V: the disc of this radius (metres) around the "
                        "camera (default: the whole 10 m map)")
    add_outlier_argument(parser)
    parser.add_argument("--device", default=None,
                        help="cpu, cuda, cuda:1 for the models (default: CUDA if available)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace existing output folders")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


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
    """What every frame of a run shares: settings, models and the method (built once)."""

    args: argparse.Namespace
    floor: str
    config: Any
    method: Any
    depth_model: Any = None
    segmenter: Any = None


def _intrinsics(args: argparse.Namespace, image: Path, width: int, height: int):
    from flatlands.frontend.intrinsics import Intrinsics

    if args.intrinsics is None:
        return None
    fx, fy, cx, cy = args.intrinsics
    where = f"{image} (--intrinsics)"
    try:
        intrinsics = Intrinsics(fx=fx, fy=fy, cx=cx, cy=cy, width=width, height=height)
    except ValueError as error:
        raise FlatLandsDataError(where, str(error)) from error
    if not (-0.5 <= cx <= width - 0.5 and -0.5 <= cy <= height - 0.5):
        raise FlatLandsDataError(where, f"principal point ({cx:g}, {cy:g}) lies outside the "
                                        f"{width} x {height} image")
    return intrinsics


def _check_arguments(args: argparse.Namespace, floor: str) -> None:
    """Rules between options that hold for every frame (bad ones: exit 2)."""
    if args.samples < 1:
        raise FlatLandsDataError("--samples", f"K must be >= 1, got {args.samples}")
    if args.depth_scale is not None and not (math.isfinite(args.depth_scale)
                                             and args.depth_scale > 0):
        raise FlatLandsDataError("--depth-scale", f"must be a number > 0, got "
                                                  f"{args.depth_scale}")
    if args.range_m is not None and not (math.isfinite(args.range_m) and args.range_m > 0):
        raise FlatLandsDataError("--range", f"must be a number > 0, got {args.range_m}")
    if args.depth is None and args.depth_model is None:
        raise FlatLandsDataError(args.image, "no --depth given: needs --depth-model DIR "
                                             "(Depth Pro) to estimate it")
    if args.depth is not None and args.intrinsics is None and args.depth_model is None:
        raise FlatLandsDataError(args.depth, "a given depth map needs --intrinsics FX FY CX CY "
                                             "(or --depth-model to estimate them)")
    if floor == "segformer" and args.seg_model is None:
        raise FlatLandsDataError(args.image, "--floor segformer needs --seg-model DIR")
    for option, folder in (("--depth-model", args.depth_model), ("--seg-model", args.seg_model)):
        if folder is not None and not Path(folder).is_dir():
            raise FlatLandsDataError(folder, f"{option} folder not found")
    if args.checkpoint is not None and not Path(args.checkpoint).exists():
        raise FlatLandsDataError(args.checkpoint, "--checkpoint not found")


def _build_method(args: argparse.Namespace) -> Any:
    from flatlands.evaluation.sources import check_sampler_options
    from flatlands.methods import create_method, method_classes

    options = {key: value for key, value in (("steps", args.steps),
                                             ("guidance", args.guidance)) if value is not None}
    cls = method_classes().get(args.method)
    if cls is not None and cls.needs_checkpoint and args.device is not None:
        options["device"] = args.device
    try:
        check_sampler_options(args.method, options)
        return create_method(args.method, args.checkpoint, **options)
    except (KeyError, ValueError) as error:
        raise FlatLandsDataError("--method", str(error.args[0] if error.args else error)
                                 ) from error


def _device(args: argparse.Namespace) -> str:
    if args.device is not None:
        return args.device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def _build_context(args: argparse.Namespace) -> tuple[Context, float]:
    from flatlands.frontend.bev import BEVConfig

    floor = args.floor or ("geometric" if args.depth is not None else "segformer")
    _check_arguments(args, floor)
    config = frontend_config(args, seed=args.seed)
    if args.range_m is not None:
        config = replace(config, bev=BEVConfig(range_m=args.range_m))
    method = _build_method(args)
    start = time.perf_counter()
    context = Context(args=args, floor=floor, config=config, method=method)
    if args.depth_model is not None:
        from flatlands.frontend.depth_model import DepthProEstimator

        context.depth_model = DepthProEstimator.from_folder(args.depth_model,
                                                            device=_device(args))
    if floor == "segformer":
        from flatlands.frontend.segmentation import SegFormerFloorSegmenter

        context.segmenter = SegFormerFloorSegmenter.from_folder(args.seg_model,
                                                                device=_device(args))
    return context, time.perf_counter() - start


# ------------------------------------------------------------------ one frame
def _load_frame(context: Context, image: Path, depth_path: Path | None):
    from flatlands.frontend.depth_io import load_depth, load_rgb

    rgb = load_rgb(image)
    height, width = rgb.shape[:2]
    intrinsics = _intrinsics(context.args, image, width, height)
    depth = None
    if depth_path is not None:
        depth = load_depth(depth_path, context.args.depth_scale, expected_shape=(height, width))
    return rgb, depth, intrinsics


def _summary(context: Context, image: Path, depth_path: Path | None, frame: Any,
             intrinsics_given: bool, frame_seed: int, timings: dict[str, float]
             ) -> dict[str, Any]:
    args = context.args
    facts = frame.to_summary()
    return {
        "image": str(image),
        "depth": str(depth_path) if depth_path is not None else None,
        "depth_source": "file" if depth_path is not None else "depth model",
        "depth_model": args.depth_model,
        "floor": context.floor,
        "seg_model": args.seg_model if context.floor == "segformer" else None,
        "intrinsics": facts.pop("intrinsics"),
        "intrinsics_source": "--intrinsics" if intrinsics_given else "depth model",
        **{key: value for key, value in facts.items() if key != "timings"},
        "method": args.method,
        "checkpoint": args.checkpoint,
        "method_settings": context.method.settings(),
        "samples": args.samples,
        "seed": args.seed,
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
    rgb, depth, intrinsics = _load_frame(context, image, depth_path)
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
    completion = complete_observation(frame, context.method, context.args.samples, frame_seed)
    timings = {"loading": loading, **frame.timings, "completion": time.perf_counter() - start}
    summary = _summary(context, image, depth_path, frame, intrinsics is not None, frame_seed,
                       timings)
    return write_outputs(out, frame, completion, rgb, summary,
                         overwrite=context.args.overwrite)


# ------------------------------------------------------------------ modes
def _run_single(args: argparse.Namespace, image: Path) -> int:
    from flatlands.frontend.validity import FrontEndError

    depth_path = None
    if args.depth is not None:
        depth_path = Path(args.depth)
        if depth_path.is_dir():
            raise FlatLandsDataError(depth_path, "--depth must be a file when IMAGE is a file")
        if not depth_path.is_file():
            raise FlatLandsDataError(depth_path, "depth file not found")
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise FlatLandsDataError(out, "output folder already exists (use --overwrite to "
                                      "replace it)")
    context, model_loading = _build_context(args)
    try:
        summary = _process(context, image, depth_path, out, args.seed)
    except FrontEndError as error:
        raise FlatLandsDataError(image, str(error)) from error
    print(f"wrote {out}: {summary['observed_floor_cells']} observed floor cells, "
          f"{summary['unobserved_cells']} unobserved, K = {args.samples} "
          f"(camera {summary['camera_height_m']:.2f} m above the floor, models loaded in "
          f"{model_loading:.1f} s)")
    return 0


def _batch_frames(args: argparse.Namespace, folder: Path) -> list[tuple[Path, Path | None]]:
    images = list_images(folder)
    depth_dir = None
    if args.depth is not None:
        depth_dir = Path(args.depth)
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


def _run_batch(args: argparse.Namespace, folder: Path) -> int:
    from tqdm import tqdm

    from flatlands.frontend.validity import FrontEndError
    from flatlands.methods import observation_seed

    frames = _batch_frames(args, folder)
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise FlatLandsDataError(out, "output folder already exists (use --overwrite to "
                                      "write into it)")
    if out.exists() and not out.is_dir():
        raise FlatLandsDataError(out, "output path exists and is not a folder")
    context, model_loading = _build_context(args)
    out.mkdir(parents=True, exist_ok=True)
    records: list[dict[str, Any]] = []
    report = {"images": str(folder), "depth": args.depth, "method": args.method,
              "checkpoint": args.checkpoint, "samples": args.samples, "seed": args.seed,
              "floor": context.floor, "model_loading_s": model_loading, "frames": records}
    bar = tqdm(frames, desc="complete", unit="frame", disable=args.quiet)
    for image, depth_path in bar:
        record: dict[str, Any] = {"image": str(image),
                                  "depth": None if depth_path is None else str(depth_path),
                                  "output": None, "status": "completed", "reason": None,
                                  "timings": {}}
        start = time.perf_counter()
        try:
            if args.depth is not None and depth_path is None:
                looked = ", ".join(path.name for path in depth_candidates(image,
                                                                          Path(args.depth)))
                raise FlatLandsDataError(image, f"no depth file in {args.depth} (looked for "
                                                f"{looked})")
            summary = _process(context, image, depth_path, out / image.stem,
                               observation_seed(args.seed, image.stem))
            record["output"] = str(out / image.stem)
            record["timings"] = summary["timings"]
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
    counts = {status: sum(record["status"] == status for record in records)
              for status in ("completed", "rejected", "error")}
    print(f"{len(records)} frames: {counts['completed']} completed, {counts['rejected']} "
          f"rejected, {counts['error']} with bad input; see {out / 'frames.json'}")
    return 2 if counts["error"] else 0


def run(args: argparse.Namespace) -> int:
    image = Path(args.image)
    if image.is_dir():
        return _run_batch(args, image)
    if not image.is_file():
        raise FlatLandsDataError(image, "image file or folder not found")
    return _run_single(args, image)
