"""``flatlands e2e``: the front end's end-to-end evaluation on rendered scenes (Table S1)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from flatlands.build.plan import SOURCE_KINDS
from flatlands.build.runner import BuildConfig
from flatlands.commands._common import (
    AT_LEAST_TWO,
    COUNT,
    NON_NEGATIVE_REAL,
    POSITIVE_INT,
    POSITIVE_REAL,
    SEED,
    add_outlier_argument,
    frontend_config,
)
from flatlands.files import check_replaceable
from flatlands.observation import CONDITIONINGS
from flatlands.report.results import TRAJECTORY_STUDY_FILE
from flatlands.synthesis.config import SynthesisConfig
from flatlands.workflows.end_to_end import (
    DEFAULT_PER_SCENE,
    FLOOR_SOURCES,
    JSON_FILE,
    MARKDOWN_FILE,
    EndToEndConfig,
    MethodSpec,
    format_stat,
    run_end_to_end,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "e2e", help="end-to-end evaluation of the front end on rendered scenes",
        description="Make the scenes and observations `flatlands build` would make, render "
        "each observation's view (metric depth and floor labels), run the RGB-D front end on "
        "the rendering, and compare its evidence (F_obs, U) with the pipeline's. Each method "
        "then completes the front end's evidence (scored against F* on U_frontend & V) and "
        "the pipeline's (the normal protocol). Writes OUT/end_to_end.md, "
        "OUT/end_to_end.json and OUT/per_observation.csv.",
    )
    parser.add_argument("--from", dest="kind", required=True, choices=SOURCE_KINDS,
                        help="scene source (as flatlands build)")
    parser.add_argument("path", nargs="?", default=None,
                        help="input file or folder; not for procedural")
    parser.add_argument("--scenes", type=COUNT, default=0, help="procedural: number of scenes")
    parser.add_argument("--seed", type=SEED, default=0,
                        help="build seed, also the methods' run seed (default: 0)")
    parser.add_argument("--per-scene", type=POSITIVE_INT, default=DEFAULT_PER_SCENE,
                        help="accepted camera poses per scene; the kept observations are "
                        f"at most this many (default: {DEFAULT_PER_SCENE})")
    parser.add_argument("--max-attempts", type=POSITIVE_INT, default=None,
                        help="camera poses tried per scene at most (default: 500)")
    parser.add_argument("--axis-transform", choices=("identity", "swap_yz", "flip_z"),
                        default=None, help="mesh / point cloud axis transform")
    parser.add_argument("--resolution", type=POSITIVE_REAL, default=None,
                        help="scene raster resolution in metres per cell")
    parser.add_argument("--methods", nargs="+", default=None, metavar="NAME[=CHECKPOINT]",
                        help="methods to score (a learned one with its model folder, else its "
                        "shipped model; default: all_floor and every shipped default model "
                        "of the conditioning)")
    parser.add_argument("--samples", "-K", type=POSITIVE_INT, default=1,
                        help="samples K per observation (default: 1)")
    parser.add_argument("--conditioning", choices=CONDITIONINGS, default="open",
                        help="what the models are told is unobserved, on both sides: 'open' "
                        "~O as the front end gives (default), 'paper' U = V & ~O")
    parser.add_argument("--floor", choices=FLOOR_SOURCES, default="labels",
                        help="floor pixels from the rendered labels (a perfect segmenter, "
                        "default) or the front end's geometric segmenter")
    add_outlier_argument(parser)
    parser.add_argument("--batch-size", type=POSITIVE_INT, default=16,
                        help="observations per method call (default: 16)")
    study = parser.add_argument_group(
        "trajectories (--trajectory: the fusion study, procedural scenes; OUT/"
        "trajectory_study.md)")
    study.add_argument("--trajectory", action="store_true",
                       help="drive a robot along a path through each scene, fuse its frames "
                       "and score the map as frames accumulate, with and without completion, "
                       "by path feasibility and by the final map's free precision / recall on "
                       "the cells never observed (flatlands.workflows.trajectory_study)")
    study.add_argument("--frames", type=AT_LEAST_TWO, default=None,
                       help="frames per trajectory (default: 20)")
    study.add_argument("--odometry-noise", type=NON_NEGATIVE_REAL, nargs=2, default=None,
                       metavar=("M", "DEG"), help="random-walk drift of the believed pose "
                       "per step, metres and degrees (default: 0 0)")
    study.add_argument("--profile", choices=("default", "real"), default=None,
                       help="procedural layout profile (default: default)")
    study.add_argument("--goals", type=POSITIVE_INT, default=None,
                       help="path-feasibility goals per scene (default: 50)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run, _parser=parser)


def default_methods(conditioning: str) -> list[str]:
    """All-Floor and each method with a shipped default model for ``conditioning``."""
    from flatlands.zoo import shipped_models

    shipped = [m.method for m in shipped_models() if m.default and m.conditioning == conditioning]
    return ["all_floor", *dict.fromkeys(shipped)]


def run_trajectories(args: argparse.Namespace) -> int:
    """``e2e --trajectory``: the fusion study (:mod:`flatlands.workflows.trajectory_study`)."""
    from flatlands.methods import create_method, method_classes
    from flatlands.workflows.fuse import fusion_checkpoint
    from flatlands.workflows.trajectory_study import (
        TrajectoryStudyConfig,
        run_trajectory_study,
    )

    parser: argparse.ArgumentParser = args._parser
    if args.kind != "procedural" or args.scenes < 1:
        parser.error("--trajectory drives through procedural scenes: --from procedural "
                     "--scenes N (N >= 1)")
    methods = []
    for text in args.methods or default_methods("open"):
        try:
            spec = MethodSpec.parse(text)
            cls = method_classes().get(spec.name)
            options = {"conditioning": "open"}
            if cls is not None and cls.needs_checkpoint:
                options["device"] = "cpu"
            checkpoint = spec.checkpoint or fusion_checkpoint(spec.name)
            method = create_method(spec.name, checkpoint, **options)
        except (KeyError, ValueError) as error:
            parser.error(str(error.args[0] if error.args else error))
        samples = args.samples if method.stochastic else 1
        shown = spec.checkpoint or (checkpoint and Path(checkpoint).name)  # a shipped id
        label = f"{spec.name} ({shown})" if shown else spec.name
        methods.append((label, method, samples))
    noise = args.odometry_noise or (0.0, 0.0)
    config = TrajectoryStudyConfig(scenes=args.scenes, frames=args.frames or 20, seed=args.seed,
                                   profile=args.profile or "default",
                                   odometry_noise_m=noise[0], odometry_noise_deg=noise[1],
                                   goals=args.goals or 50)
    summary = run_trajectory_study(config, methods, args.out, progress=not args.quiet)
    for entry in summary["methods"]:
        means = entry["means"]
        print(f"{entry['method']}: final IoU {means['final_iou']:.3f} observed, "
              f"{means['final_iou_completed']:.3f} completed; frames saved "
              f"{means['frames_saved']:.0%}; feasible paths {means['feasible_observed']:.0%} "
              f"observed, {means['feasible_completed']:.0%} completed; free precision "
              f"{means['free_precision']:.3f} at recall {means['free_recall']:.3f} on the "
              "never observed cells")
    print(f"tables in {args.out}/trajectory_study.md")
    return 0


def run(args: argparse.Namespace) -> int:
    parser: argparse.ArgumentParser = args._parser
    # before any work: an earlier output of this study is replaced, nothing else
    marker = TRAJECTORY_STUDY_FILE if args.trajectory else JSON_FILE
    check_replaceable(args.out, marker, "flatlands e2e" + (" --trajectory" if args.trajectory
                                                           else ""))
    if args.trajectory:
        return run_trajectories(args)
    for option in ("frames", "odometry_noise", "profile", "goals"):
        if getattr(args, option) is not None:
            parser.error(f"--{option.replace('_', '-')} is for --trajectory")
    if args.per_scene < 1 or args.samples < 1 or args.batch_size < 1:
        parser.error("--per-scene, --samples and --batch-size must be >= 1")
    options = {}
    if args.axis_transform is not None:
        options["axis_transform"] = args.axis_transform
    if args.resolution is not None:
        options["resolution_m"] = args.resolution
    synthesis = {"per_scene": args.per_scene}
    if args.max_attempts is not None:
        synthesis["max_attempts"] = args.max_attempts
    try:
        methods = tuple(MethodSpec.parse(text)
                        for text in args.methods or default_methods(args.conditioning))
    except ValueError as error:
        parser.error(str(error))
    build = BuildConfig(kind=args.kind, path=args.path, scenes=args.scenes, seed=args.seed,
                        source_options=options,
                        synthesis=dataclasses.replace(SynthesisConfig(), **synthesis))
    config = EndToEndConfig(build=build, methods=methods, samples=args.samples,
                            floor=args.floor, batch_size=args.batch_size,
                            frontend=frontend_config(args), conditioning=args.conditioning)
    summary = run_end_to_end(config, args.out, progress=not args.quiet)
    counts, agreement = summary["counts"], summary["agreement"]
    print(f"{counts['accepted']} of {counts['observations']} observations accepted by the "
          f"front end ({counts['rejected']} rejected) from {counts['scenes']} scenes; "
          f"IoU of F_obs {format_stat(agreement['iou_observed_floor'])}, of the footprint "
          f"{format_stat(agreement['iou_footprint'])}; tables in {args.out}/{MARKDOWN_FILE}")
    return 0
