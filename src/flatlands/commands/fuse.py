"""``flatlands fuse``: a moving camera's RGB-D frames with poses fused into one floor map and
completed (:mod:`flatlands.workflows.fuse` does the work; its doc gives the rules)."""

from __future__ import annotations

import argparse
import dataclasses

from flatlands.commands._common import (
    NON_NEGATIVE_REAL,
    POSITIVE_INT,
    POSITIVE_REAL,
    REAL,
    add_method_arguments,
    add_outlier_argument,
    device,
)
from flatlands.fusion.bag import DEFAULT_TOPICS
from flatlands.workflows.fuse import DEFAULT_EVERY, FuseTask, fuse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "fuse", help="fuse a sequence of RGB-D frames with poses into one completed map",
        description="Fuse the evidence of a sequence of RGB-D frames into one floor map at "
        "25.6 cells/m (log-odds, levelled to the first frame's floor), complete the window "
        "at the camera every N frames and after the last (U = the cells never observed), "
        "and write OUT/: map.pgm + map.yaml (ROS map_server, trinary), map_scale.png + "
        "map_scale.yaml (mode scale: the floor probability), occupancy_grid.npz "
        "(nav_msgs/OccupancyGrid values), floor_probability.png, variance.png, "
        "trajectory.png, frames.jsonl, summary.json. "
        "Frames without a pose, a depth or an accepted floor are skipped and counted.",
    )
    parser.add_argument("frames", metavar="FRAMES", help="folder of RGB images (sorted by "
                        "name; a TUM RGB-D rgb/ folder: named by timestamp), or a ROS 1 .bag "
                        "file or ROS 2 bag folder")
    parser.add_argument("--depth", default=None, metavar="DIR",
                        help="images: folder of depth images, the same stem as each image, or "
                        "for a TUM folder the nearest timestamp within 20 ms")
    parser.add_argument("--trajectory", default=None, metavar="FILE",
                        help="images: camera-to-world poses, TUM RGB-D 'timestamp tx ty tz qx "
                        "qy qz qw' lines (associated by nearest timestamp within 20 ms) or a "
                        "Redwood / Open3D .log (one pose per frame, in order)")
    parser.add_argument("--depth-scale", type=POSITIVE_REAL, default=None, metavar="S",
                        help="stored depth units per metre (TUM: 5000, NYU and 16UC1 bag "
                        "depth: 1000)")
    parser.add_argument("--intrinsics", type=REAL, nargs=4, default=None,
                        metavar=("FX", "FY", "CX", "CY"),
                        help="pinhole intrinsics in pixels (images: required; a bag: its "
                        "CameraInfo unless given)")
    bag = parser.add_argument_group("ROS bags (topics default to a RealSense driver and /odom)")
    for role, default in DEFAULT_TOPICS.items():
        flag = {"camera_info": "info"}.get(role, role)
        bag.add_argument(f"--{flag}-topic", default=None, metavar="TOPIC",
                         help=f"{role.replace('_', ' ')} topic (default {default}; the pose "
                         "topic holds nav_msgs/Odometry or tf2_msgs/TFMessage)"
                         if role == "pose" else f"{role.replace('_', ' ')} topic (default "
                         f"{default})")
    bag.add_argument("--pose-convention", choices=("optical", "body"), default="optical",
                     help="the poses are of the camera's optical frame (x right, y down, z "
                     "forward) or of a REP 103 body frame at the camera (x forward, y left, "
                     "z up)")
    bag.add_argument("--camera-frame", default=None, metavar="FRAME",
                     help="with a tf topic: the child frame whose transforms are the poses")
    parser.add_argument("--map-bag", action="store_true",
                        help="also write OUT/map.bag: a ROS 1 bag of nav_msgs/OccupancyGrid on "
                        "/map, one per completion")
    parser.add_argument("--floor", choices=("segformer", "geometric"), default=None,
                        help="floor pixels from SegFormer (needs --seg-model) or from the "
                        "depth's floor plane (default: geometric)")
    parser.add_argument("--seg-model", default=None, metavar="DIR|ID",
                        help="SegFormer model folder or hub id (with --floor segformer)")
    add_method_arguments(parser, required=False, samples_default=None,
                         method_help="registered method (default: the shipped "
                         "open-conditioning sampler, flatlands models)",
                         samples_help="samples K per completion (default: 4 for a "
                         "stochastic method, else 1)")
    parser.add_argument("--every", type=POSITIVE_INT, default=DEFAULT_EVERY, metavar="N",
                        help=f"complete every N fused frames and after the last (default: "
                        f"{DEFAULT_EVERY})")
    parser.add_argument("--free-threshold", type=NON_NEGATIVE_REAL, default=0.8, metavar="P",
                        help="map.pgm: a completed cell is free from this floor probability "
                        "on, and with K > 1 only where every sample says floor (default: 0.8)")
    parser.add_argument("--occupied-threshold", type=NON_NEGATIVE_REAL, default=0.2,
                        metavar="P", help="map.pgm: a completed cell is occupied up to this "
                        "floor probability, unknown between (default: 0.2)")
    parser.add_argument("--out", required=True, metavar="OUT", help="output folder")
    add_outlier_argument(parser)
    parser.add_argument("--device", type=device, default=None,
                        help="cpu, cuda, cuda:1 for the models (default: CUDA if available)")
    parser.add_argument("--overwrite", action="store_true", help="replace OUT")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    fields = {field.name for field in dataclasses.fields(FuseTask)}
    task = FuseTask(**{name: value for name, value in vars(args).items() if name in fields})
    return fuse(task)
