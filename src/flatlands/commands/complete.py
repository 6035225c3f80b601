"""``flatlands complete``: one camera frame (or a folder of them) to K floor-map completions
(:mod:`flatlands.workflows.complete` does the work; its doc gives the batch rules)."""

from __future__ import annotations

import argparse
import dataclasses

from flatlands.commands._common import (
    NON_NEGATIVE_REAL,
    POSITIVE_REAL,
    REAL,
    add_method_arguments,
    add_outlier_argument,
    device,
)
from flatlands.frontend.image_ops import DEFAULT_DEPTH_MODEL, DEFAULT_SEG_MODEL
from flatlands.workflows.complete import CompleteTask, complete


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "complete", help="complete the floor map of a real camera frame (or a folder of them)",
        description="Turn an RGB image (with a metric depth map, or depth estimated by "
        "Depth Pro) into the FlatLands evidence maps, draw K completions with a method, and "
        "write OUT/: observed_floor.png, unobserved.png, sample_<k>.png, "
        "floor_probability.png, variance.png, overlay.png, completion.yaml + .pgm (ROS "
        "map_server, trinary: camera at the origin, x forward, y left), completion_scale.png "
        "+ .yaml (mode scale: the floor probability), occupancy_grid.npz and summary.json. "
        "IMAGE may be a folder: each image goes to OUT/<stem>/ and OUT/frames.json lists "
        "every frame.",
    )
    parser.add_argument("image", metavar="IMAGE", help="RGB image, or a folder of images")
    parser.add_argument("--depth", default=None, metavar="FILE",
                        help="metric z-depth: .npy in metres, or 16-bit .png with "
                        "--depth-scale (a folder in batch mode: the depth of rgb_X.jpg is "
                        "depth_X.png|.npy, else rgb_X.png|.npy, i.e. the same stem)")
    parser.add_argument("--depth-scale", type=POSITIVE_REAL, default=None, metavar="S",
                        help="stored depth units per metre (e.g. 1000 for millimetres)")
    parser.add_argument("--intrinsics", type=REAL, nargs=4, default=None,
                        metavar=("FX", "FY", "CX", "CY"),
                        help="pinhole intrinsics in pixels (required with --depth unless "
                        "--depth-model estimates them)")
    parser.add_argument("--floor", choices=("segformer", "geometric"), default=None,
                        help="floor pixels from SegFormer (needs --seg-model) or from the "
                        "depth's dominant horizontal plane (default: geometric with --depth, "
                        "segformer otherwise)")
    parser.add_argument("--depth-model", default=None, metavar="DIR|ID",
                        help="Depth Pro: a model folder or a hub id, fetched when online "
                        f"(e.g. {DEFAULT_DEPTH_MODEL}; needed without --depth)")
    parser.add_argument("--seg-model", default=None, metavar="DIR|ID",
                        help="SegFormer: a model folder or a hub id, fetched when online "
                        f"(e.g. {DEFAULT_SEG_MODEL}; needed with --floor segformer)")
    add_method_arguments(parser, required=False, samples_default=None,
                         method_help="registered method (default: the shipped model for "
                         "camera frames, flatlands models)",
                         samples_help="samples K per frame (default: 4 for a stochastic "
                         "method, else 1)")
    parser.add_argument("--out", required=True, metavar="OUT", help="output folder")
    parser.add_argument("--range", type=POSITIVE_REAL, default=None, metavar="M", dest="range_m",
                        help="valid region V: the disc of this radius (metres) around the "
                        "camera (default: the whole 10 m map)")
    parser.add_argument("--free-threshold", type=NON_NEGATIVE_REAL, default=0.8, metavar="P",
                        help="completion.pgm: a completed cell is free from this floor "
                        "probability on, and with K > 1 only where every sample says floor "
                        "(default: 0.8)")
    parser.add_argument("--occupied-threshold", type=NON_NEGATIVE_REAL, default=0.2,
                        metavar="P", help="completion.pgm: a completed cell is occupied up to "
                        "this floor probability; between the two it is unknown (default: 0.2)")
    add_outlier_argument(parser)
    parser.add_argument("--device", type=device, default=None,
                        help="cpu, cuda, cuda:1 for the models (default: CUDA if available)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace existing output folders")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    fields = {field.name for field in dataclasses.fields(CompleteTask)}
    task = CompleteTask(**{name: value for name, value in vars(args).items()
                           if name in fields})
    return complete(task)
