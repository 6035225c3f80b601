"""``flatlands demo``: render a frame in a procedural scene, complete it, write every output."""

from __future__ import annotations

import argparse

from flatlands.commands._common import POSITIVE_INT, SEED
from flatlands.workflows.demo import DEMO_FILE, DemoTask, run_demo


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo", help="the whole chain with no input: render, observe, complete",
        description="Generate a procedural scene, render one camera frame in it (depth and "
        "floor labels), turn it into the observed floor map with the front end and complete "
        "it (default: the shipped model for camera frames; K = 4 for a sampler). OUT gets the "
        "outputs of "
        f"flatlands complete plus OUT/{DEMO_FILE} (depth, evidence, samples, probability, "
        "variance, ground truth) and the samples' IoU against the ground truth in "
        "summary.json.",
    )
    parser.add_argument("--out", required=True, metavar="OUT", help="output folder")
    parser.add_argument("--seed", type=SEED, default=0,
                        help="scene, pose and sample seed (default: 0)")
    parser.add_argument("--method", default=None,
                        help="registered method (default: the shipped model for frames)")
    parser.add_argument("--checkpoint", default=None, help="its model folder or run")
    parser.add_argument("--samples", "-K", type=POSITIVE_INT, default=None,
                        help="samples K (default: 4 for a stochastic method, else 1)")
    parser.add_argument("--overwrite", action="store_true", help="replace OUT")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    summary = run_demo(DemoTask(out=args.out, seed=args.seed, method=args.method,
                                checkpoint=args.checkpoint, samples=args.samples,
                                overwrite=args.overwrite))
    demo = summary["demo"]
    ious = ", ".join(f"{value:.3f}" for value in demo["sample_iou"])
    print(f"wrote {args.out}/{DEMO_FILE}: {summary['method']}, K = {summary['samples']}; "
          f"IoU on the unseen cells: samples {ious}, all-floor {demo['all_floor_iou']:.3f}")
    return 0
