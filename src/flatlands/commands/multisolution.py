"""``flatlands multisolution``: the synthetic multi-solution study (paper supplementary)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from flatlands.commands._common import (
    AT_LEAST_TWO,
    POSITIVE_INT,
    POSITIVE_REAL,
    SEED,
    split_value,
)
from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.multi_solution import (
    ACROSS_MAX_UNOBSERVED,
    CSV_FILE,
    DEFAULT_POOL,
    DEFAULT_SIZE,
    JSON_FILE,
    MARKDOWN_FILE,
    MultiSolutionCase,
    build_case,
    render_study,
    select_groups,
)
from flatlands.evaluation.sources import method_source
from flatlands.io.data import Observations, open_observations
from flatlands.methods import CompletionMethod
from flatlands.workflows.end_to_end import MethodSpec
from flatlands.workflows.multi_solution import run_study


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "multisolution", help="multi-solution study: one conditioning, several true floors",
        description="Merge several observations of one space into one conditioning input "
        "(F_obs = AND F_obs^(i), V = AND V^(i), U = (OR U^(i) | disagreeing observed cells) & "
        "V) whose solutions are the inputs' floor maps, complete it with each method and "
        "score the samples against all solutions (d_p->g, d_g->p, d_sym, coverage, "
        "diversity). Groups are given with --group or chosen automatically: per scene, or "
        "with --across-scenes from structurally similar rooms of distinct scenes. "
        f"Writes OUT/{MARKDOWN_FILE}, OUT/{JSON_FILE}, OUT/{CSV_FILE}, OUT/cases/ and "
        "OUT/samples/; a rerun reuses the samples already written.",
    )
    parser.add_argument("--data", required=True,
                        help="release folder, release .zip, or packed store (flatlands pack)")
    parser.add_argument("--split", default="test",
                        help="split to use: train, val, test, or 'all' (default: test)")
    parser.add_argument("--group", action="append", nargs="+", default=None, metavar="ID",
                        help="observation ids of one case (repeatable: one case each); "
                        "default: choose groups automatically")
    parser.add_argument("--groups", type=POSITIVE_INT, default=1,
                        help="automatic choice: number of cases (default: 1)")
    parser.add_argument("--size", type=AT_LEAST_TWO, default=DEFAULT_SIZE,
                        help=f"automatic choice: observations per case (default: {DEFAULT_SIZE})")
    parser.add_argument("--across-scenes", action="store_true",
                        help="automatic choice: group structurally similar rooms of distinct "
                        "scenes (most similar observed floor), not views of one scene")
    parser.add_argument("--max-unobserved", type=POSITIVE_REAL, default=None, metavar="F",
                        help="automatic choice: largest |U|/|V| of a case, in (0, 1] "
                        f"(default: {ACROSS_MAX_UNOBSERVED} with --across-scenes, else no "
                        "limit)")
    parser.add_argument("--pool", type=AT_LEAST_TWO, default=DEFAULT_POOL, metavar="N",
                        help="--across-scenes: candidates, the first N observations "
                        f"(default: {DEFAULT_POOL})")
    parser.add_argument("--methods", nargs="+", required=True, metavar="NAME[=CHECKPOINT]",
                        help="methods to score (a learned one with its model folder)")
    parser.add_argument("--samples", "-K", type=POSITIVE_INT, default=4,
                        help="samples K of stochastic methods (deterministic ones: 1; "
                        "default: 4)")
    parser.add_argument("--seed", type=SEED, default=0, help="run seed (default: 0)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run, _parser=parser)


def build_methods(texts: Sequence[str], samples: int,
                  seed: int) -> list[tuple[str, CompletionMethod]]:
    """``(label, method)`` per ``NAME[=CHECKPOINT]`` (labels as ``flatlands evaluate``).

    Raises:
        FlatLandsDataError: an unknown method, a missing or unexpected checkpoint.
    """
    methods = []
    for text in texts:
        try:
            spec = MethodSpec.parse(text)
            source = method_source(spec.name, spec.checkpoint, samples, seed)
        except (KeyError, ValueError) as error:
            raise FlatLandsDataError(f"--methods {text}", str(error).strip("'\"")) from None
        methods.append((source.label, source.method))
    return methods


def explicit_cases(data: Observations, where: str,
                   groups: Sequence[Sequence[str]]) -> list[MultiSolutionCase]:
    """One case per ``--group``, named ``case_000``, ``case_001``, ...

    Raises:
        FlatLandsDataError: naming ``where`` and an id not in the data, or as
            :func:`build_case`.
    """
    index = {entry.obs_id: i for i, entry in enumerate(data.entries)}
    cases = []
    for number, ids in enumerate(groups):
        missing = [obs_id for obs_id in ids if obs_id not in index]
        if missing:
            folders = [obs_id for obs_id in missing  # a release folder's name, obs_<id>
                       if obs_id.startswith("obs_") and obs_id[4:] in index]
            hint = (f"; ids are folder names without 'obs_', e.g. {folders[0][4:]}"
                    if folders else "")
            raise FlatLandsDataError(f"--group {' '.join(ids)}", f"no observation "
                                     f"{', '.join(missing)} in {where} (in the chosen "
                                     f"--split){hint}")
        cases.append(build_case([data[index[obs_id]] for obs_id in ids], f"case_{number:03d}"))
    return cases


def automatic_groups(data: Observations, args: argparse.Namespace) -> list[tuple[str, ...]]:
    """:func:`select_groups` with the command's options: ``scope="all"`` and
    ``max_unobserved`` :data:`ACROSS_MAX_UNOBSERVED` by default with ``--across-scenes``."""
    if args.across_scenes:
        limit = ACROSS_MAX_UNOBSERVED if args.max_unobserved is None else args.max_unobserved
        return select_groups(data, size=args.size, groups=args.groups, scope="all",
                             max_unobserved=limit, pool=args.pool)
    return select_groups(data, size=args.size, groups=args.groups,
                         max_unobserved=args.max_unobserved)


def run(args: argparse.Namespace) -> int:
    parser: argparse.ArgumentParser = args._parser
    if args.max_unobserved is not None and not 0.0 < args.max_unobserved <= 1.0:
        parser.error("--max-unobserved must be in (0, 1]")
    methods = build_methods(args.methods, args.samples, args.seed)
    data = open_observations(args.data, split=split_value(args.split))
    if args.group:
        cases = explicit_cases(data, args.data, args.group)
    else:
        groups = automatic_groups(data, args)
        if not groups:
            where = (f"no {args.size} observations of distinct scenes among the first "
                     f"{args.pool}" if args.across_scenes else
                     f"no scene has {args.size} observations that")
            raise FlatLandsDataError(args.data, f"{where} make a usable multi-solution case "
                                     "(give --group, or a smaller --size)")
        if len(groups) < args.groups:
            print(f"only {len(groups)} of {args.groups} groups found")
        by_id = {entry.obs_id: i for i, entry in enumerate(data.entries)}
        cases = [build_case([data[by_id[obs_id]] for obs_id in ids], f"case_{number:03d}")
                 for number, ids in enumerate(groups)]
    summary = run_study(cases, methods, args.out, samples=args.samples, seed=args.seed,
                        progress=not args.quiet)
    print(render_study(summary), end="")
    print(f"wrote {args.out}/{MARKDOWN_FILE}, {JSON_FILE}, {CSV_FILE}, cases/ and samples/")
    return 0
