"""``flatlands evaluate``: score a method or a predictions folder; compare several runs."""

from __future__ import annotations

import argparse

from flatlands.commands._common import (
    COUNT,
    POSITIVE_REAL,
    add_conditioning_argument,
    add_data_arguments,
    add_method_arguments,
    split_value,
)
from flatlands.evaluation.runner import GALLERY_SIZE, compare, evaluate
from flatlands.evaluation.scoring import FREE_THRESHOLD
from flatlands.evaluation.sources import (
    PredictionSamples,
    check_sampler_options,
    method_source,
)
from flatlands.evaluation.sweep import SWEEP_PARAMETERS, render_sweep
from flatlands.workflows.sweep import sweep


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "evaluate", help="score a method (or a predictions folder) with the paper's protocol",
        description="Score a method or a predictions folder on a release folder, zip or packed "
        "store. Writes OUT/per_observation.csv, OUT/summary.json and OUT/tables.md; a rerun "
        "resumes. With --compare OUT1 OUT2 ..., combine finished runs into one table. With "
        "several --guidance (or --steps) values, evaluate a sampler once per value into "
        "OUT/guidance_<s> (OUT/steps_<n>) and write OUT/sweep.md.",
    )
    parser.add_argument("--compare", nargs="+", metavar="RUN", default=None,
                        help="combine finished evaluate outputs into one comparison table")
    parser.add_argument("--predictions", default=None,
                        help="score this predictions folder (flatlands predict format)")
    parser.add_argument("--out", default=None, help="output folder OUT")
    parser.add_argument("--overwrite", action="store_true",
                        help="discard an earlier run in OUT instead of resuming it")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--gallery", type=COUNT, default=GALLERY_SIZE, metavar="N",
                        help="keep the samples of the first N observations in OUT/gallery for "
                        f"`flatlands report` figures (default: {GALLERY_SIZE}; 0: none)")
    parser.add_argument("--paths", type=COUNT, default=0, metavar="N",
                        help="also score path feasibility: plan from the camera to N goals "
                        "on true floor in U & V, on the first sample and on the cells marked "
                        "free (P(floor) >= 0.8, the samples agreeing), and check the paths "
                        "against the truth (columns path_found, path_feasible, "
                        "path_length_ratio and the same with _free; default: 0, not scored)")
    parser.add_argument("--free-threshold", type=POSITIVE_REAL, default=FREE_THRESHOLD,
                        metavar="P", help="the free-space columns (free_precision, "
                        "free_recall, path_*_free) mark a cell free from this floor "
                        "probability on, with K > 1 only where every sample says floor, as "
                        f"complete's --free-threshold (default: {FREE_THRESHOLD:g})")
    data = parser.add_argument_group("data")
    add_data_arguments(data)
    for action in data._group_actions:
        if action.dest == "data":
            action.required = False
    add_method_arguments(parser, required=False, sweep=True)
    add_conditioning_argument(parser, default=None)  # --predictions: the recorded one
    parser.set_defaults(func=run, _parser=parser)


def run(args: argparse.Namespace) -> int:
    parser: argparse.ArgumentParser = args._parser
    if args.compare:
        ignored = [option for option, value in (("--data", args.data), ("--method", args.method),
                                                ("--predictions", args.predictions))
                   if value is not None]
        if ignored:
            parser.error(f"--compare combines finished runs; it takes no {ignored[0]}")
        print(compare(args.compare, args.out))
        return 0
    if args.data is None or args.out is None:
        parser.error("--data and --out are required (or use --compare)")
    if (args.method is None) == (args.predictions is None):
        parser.error("give exactly one of --method and --predictions")
    options = dict(split=split_value(args.split), batch_size=args.batch_size, limit=args.limit,
                   every=args.every, skip_invalid=args.skip_invalid,
                   ood_sources=tuple(args.ood_source) if args.ood_source else None,
                   overwrite=args.overwrite, progress=not args.quiet,
                   gallery=args.gallery, paths=args.paths,
                   free_threshold=args.free_threshold)
    swept = [name for name in SWEEP_PARAMETERS if len(getattr(args, name) or ()) > 1]
    if len(swept) > 1:
        parser.error("sweep one of --guidance and --steps at a time")
    if args.predictions is not None:
        if args.steps or args.guidance or args.temperature is not None or args.solver:
            parser.error("--steps, --guidance, --temperature and --solver apply to a --method, "
                         "not to --predictions")
        source = PredictionSamples(args.predictions, conditioning=args.conditioning)
    elif swept:
        parameter = swept[0]
        other = "steps" if parameter == "guidance" else "guidance"
        fixed = {other: getattr(args, other)[0]} if getattr(args, other) else {}
        if args.temperature is not None:
            fixed["temperature"] = args.temperature
        if args.runtime is not None:
            fixed["runtime"] = args.runtime
        if args.solver is not None:
            fixed["solver"] = args.solver
        try:
            check_sampler_options(args.method, {parameter: 1, **fixed})
        except ValueError as error:
            parser.error(str(error))
        rows = sweep(args.data, args.method, args.checkpoint, parameter,
                     getattr(args, parameter), args.out, samples=args.samples,
                     seed=args.seed, fixed=fixed, conditioning=args.conditioning or "paper",
                     **options)
        print(render_sweep(rows, parameter))
        print(f"sweep of {len(rows)} {parameter} values in {args.out}")
        return 0
    else:
        try:
            source = method_source(
                args.method, args.checkpoint, args.samples, args.seed,
                args.conditioning or "paper",
                steps=args.steps[0] if args.steps else None,
                guidance=args.guidance[0] if args.guidance else None,
                temperature=args.temperature, runtime=args.runtime, solver=args.solver)
        except ValueError as error:
            parser.error(str(error))
    summary = evaluate(args.data, source, args.out, **options)
    fidelity = summary["fidelity"]
    print(f"{summary['method']}: N = {summary['n']} "
          f"(ID {summary['n_id']}, OOD {summary['n_ood']}); "
          f"ID IoU {fidelity['ID']['iou'][0]:.3f}, OOD IoU {fidelity['OOD']['iou'][0]:.3f}; "
          f"results in {args.out}")
    if summary["skipped_invalid"]:
        print(f"{summary['skipped_invalid']} invalid observations skipped")
    return 0
