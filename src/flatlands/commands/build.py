"""``flatlands build``: turn indoor scenes into a FlatLands-format data set."""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
from pathlib import Path

from flatlands.build.plan import SOURCE_KINDS, parse_shard, read_split_file
from flatlands.build.runner import BuildConfig, build
from flatlands.commands._common import COUNT, POSITIVE_INT, POSITIVE_REAL, SEED
from flatlands.errors import FlatLandsDataError
from flatlands.scenes.procedural import PROFILES
from flatlands.synthesis.config import SynthesisConfig


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "build", help="build a FlatLands data set from scenes (procedural, meshes, plans, maps)",
        description="Place virtual cameras in indoor scenes, compute what they see and write "
        "FlatLands-format observations (release folders split by scene 80/10/10, stratified "
        "by source), with OUT/stats.json and OUT/stats.md. Resumable: a rerun skips finished "
        "scenes. --shard i/N makes every N-th scene, so shards can run on a cluster; the "
        "statistics are written by whichever run finds every scene finished.",
    )
    parser.add_argument("--from", dest="kind", required=True, choices=SOURCE_KINDS,
                        help="scene source")
    parser.add_argument("path", nargs="?", default=None,
                        help="input file or folder (searched recursively); not for procedural")
    parser.add_argument("--out", required=True, help="output release folder")
    parser.add_argument("--scenes", type=COUNT, default=0, help="procedural: number of scenes")
    parser.add_argument("--seed", type=SEED, default=0, help="build seed (default: 0)")
    parser.add_argument("--workers", type=POSITIVE_INT, default=1, help="parallel processes")
    parser.add_argument("--shard", default=None, metavar="i/N",
                        help="make only shard i of N (0-based)")
    parser.add_argument("--source-name", default=None,
                        help="source data set name written to the metadata (default per kind)")
    parser.add_argument("--ood-source", action="append", default=[], metavar="NAME",
                        help="source sent wholly to the test split (repeatable)")
    parser.add_argument("--axis-transform", choices=("identity", "swap_yz", "flip_z"),
                        default=None, help="mesh / point cloud axis transform")
    parser.add_argument("--resolution", type=POSITIVE_REAL, default=None,
                        help="scene raster resolution in metres per cell (mesh, point cloud, "
                        "procedural)")
    parser.add_argument("--profile", choices=tuple(PROFILES), default=None,
                        help="procedural generator settings: default (the embedded data set) "
                        "or real (layout statistics closer to real buildings: more offices, "
                        "larger rooms, less furniture; see docs/procedural_scenes.md)")
    parser.add_argument("--per-scene", type=POSITIVE_INT, default=None,
                        help="accepted observations per scene (default: 24)")
    parser.add_argument("--max-attempts", type=POSITIVE_INT, default=None,
                        help="camera poses tried per scene at most (default: 500)")
    parser.add_argument("--extra-views", type=COUNT, default=None, metavar="N",
                        help="multi-view evidence: unite each observation's view with those "
                        "from N earlier poses behind the camera (0.5-2 m back, turned up to "
                        "30 deg), as a moving robot's fused map has them (default: 0)")
    parser.add_argument("--supersampling", type=POSITIVE_INT, default=None,
                        help="synthesis supersampling factor s (default: 4)")
    parser.add_argument("--split-file", default=None, metavar="FILE",
                        help="fixed splits: one 'SCENE SPLIT' line per scene (a map's or "
                        "mesh's file stem; train, val or test); other scenes are split "
                        "80/10/10 as usual")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run, _parser=parser)


def run(args: argparse.Namespace) -> int:
    if args.kind == "procedural" and args.path is not None:
        args._parser.error(f"--from procedural generates its scenes and reads no PATH (got "
                           f"{args.path!r})")
    options = {}
    if args.axis_transform is not None:
        options["axis_transform"] = args.axis_transform
    if args.resolution is not None:
        options["resolution_m"] = args.resolution
    if args.profile is not None:
        if args.kind != "procedural":
            args._parser.error("--profile is for --from procedural")
        options.update({name: list(value) if isinstance(value, tuple) else value
                        for name, value in PROFILES[args.profile].items()})
    synthesis = {name: value for name, value in (
        ("per_scene", args.per_scene), ("max_attempts", args.max_attempts),
        ("supersampling", args.supersampling), ("extra_views", args.extra_views))
        if value is not None}
    config = BuildConfig(
        kind=args.kind, path=args.path, scenes=args.scenes, seed=args.seed,
        source=args.source_name, ood_sources=tuple(args.ood_source), source_options=options,
        synthesis=dataclasses.replace(SynthesisConfig(), **synthesis),
        fixed_splits=read_split_file(args.split_file) if args.split_file else {},
    )

    def report(marker: dict) -> None:
        if marker["error"]:
            print(f"skipped scene {marker['key']}: {marker['error']}", file=sys.stderr)

    shard = parse_shard(args.shard)
    created = not Path(args.out).exists()
    result = build(config, args.out, workers=args.workers, shard=shard,
                   progress=not args.quiet, on_marker=report)
    if result["complete"] and result["stats"]["failed"] and \
            len(result["stats"]["failed"]) == result["planned"]:
        # nothing could be read: an error, and no build folder that refuses the retry
        if created and args.shard is None:
            shutil.rmtree(args.out, ignore_errors=True)
        first = result["stats"]["failed"][0]["error"]
        more = result["planned"] - 1
        raise FlatLandsDataError(args.path or args.out, "no scene could be made; "
                                 f"{first}" + (f" (and {more} more failed)" if more else ""))
    print(f"{result['made']} scenes made, {result['failed']} failed; "
          f"{result['finished']} of {result['planned']} finished in {args.out}")
    if result["complete"]:
        stats = result["stats"]
        print(f"{stats['total_observations']} observations; statistics in "
              f"{args.out}/stats.md")
    return 0
