"""``flatlands benchmark``: evaluate every method, then report; resumable."""

from __future__ import annotations

import argparse

from flatlands.commands._common import (
    AT_LEAST_TWO,
    COUNT,
    NON_NEGATIVE_REAL,
    POSITIVE_INT,
    SEED,
    add_conditioning_argument,
    report_module,
    split_value,
)
from flatlands.report.config import MARKDOWN_FILE, ReportConfig


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "benchmark", help="evaluate several methods and build the report (resumable)",
        description="Run `flatlands evaluate` for every listed method into OUT/evaluate/<name> "
        "(stochastic methods with K samples, deterministic ones with K = 1), optionally a "
        "guidance sweep of every sampler (OUT/sweeps) and the multi-solution study "
        "(OUT/multi_solution), then `flatlands report` into OUT/report. Rerun the same command "
        "to resume.",
    )
    parser.add_argument("--data", required=True, help="release folder, zip or packed store")
    parser.add_argument("--methods", nargs="+", required=True, metavar="NAME[=CHECKPOINT]",
                        help="methods to benchmark (flatlands methods)")
    parser.add_argument("--checkpoints", default=None, metavar="RUNS",
                        help="folder of training runs: a learned method without =CHECKPOINT "
                        "uses RUNS/<name>")
    parser.add_argument("--out", required=True, help="output folder OUT")
    parser.add_argument("--samples", "-K", type=POSITIVE_INT, default=4,
                        help="samples K of the stochastic methods (default: 4)")
    parser.add_argument("--seed", type=SEED, default=0, help="run seed (default: 0)")
    parser.add_argument("--split", default="test", help="split to score, or 'all' (default: test)")
    parser.add_argument("--every", type=POSITIVE_INT, default=1, metavar="K",
                        help="score every K-th observation (default: 1)")
    parser.add_argument("--limit", type=COUNT, default=None, help="only the first N observations")
    parser.add_argument("--batch-size", type=POSITIVE_INT, default=16,
                        help="observations per batch (default: 16)")
    parser.add_argument("--ood-source", action="append", default=None, metavar="NAME",
                        help="source marked OOD (repeatable; added to those the data "
                        "declares, see flatlands evaluate)")
    parser.add_argument("--guidance", type=NON_NEGATIVE_REAL, nargs="+", default=(), metavar="S",
                        help="sweep these guidance scales for every sampler (e.g. 0.5 1 2 3 5)")
    parser.add_argument("--steps", type=POSITIVE_INT, default=None, metavar="N",
                        help="sampler steps of diffusion / flow_matching / fm_xattn / fm_residual "
                        "/ fm_residual_distilled (default: each method's own: 50, 50, 25, 5, "
                        "2)")
    parser.add_argument("--multi-solution", type=COUNT, default=0, metavar="N",
                        help="build N multi-solution cases and score every method (default: 0)")
    parser.add_argument("--multi-solution-size", type=AT_LEAST_TWO, default=5, metavar="J",
                        help="observations per multi-solution case (default: 5)")
    parser.add_argument("--across-scenes", action="store_true",
                        help="multi-solution cases from similar views of different scenes "
                        "(as flatlands multisolution --across-scenes)")
    parser.add_argument("--title", default=ReportConfig.title, help="report title")
    add_conditioning_argument(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    benchmark = report_module("flatlands.workflows.benchmark")

    split = split_value(args.split)
    config = benchmark.BenchmarkConfig(
        data=args.data, methods=tuple(args.methods), checkpoints=args.checkpoints,
        samples=args.samples, seed=args.seed, split=split, every=args.every,
        limit=args.limit, batch_size=args.batch_size,
        ood_sources=tuple(args.ood_source) if args.ood_source else None,
        guidance=tuple(args.guidance), steps=args.steps, conditioning=args.conditioning,
        multi_solution_groups=args.multi_solution,
        multi_solution_size=args.multi_solution_size, multi_solution_split=split,
        multi_solution_across_scenes=args.across_scenes,
        report=ReportConfig(title=args.title))
    manifest = benchmark.run_benchmark(config, args.out, progress=not args.quiet)
    print(f"benchmark of {len(manifest['methods'])} methods: {args.out}/report/{MARKDOWN_FILE}")
    return 0
