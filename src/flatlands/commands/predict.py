"""``flatlands predict``: write a method's K completions per observation to a folder."""

from __future__ import annotations

import argparse

from flatlands.commands._common import (
    add_conditioning_argument,
    add_data_arguments,
    add_method_arguments,
    split_value,
)
from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.predict import predict
from flatlands.evaluation.sources import method_source


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "predict", help="write K clamped completions per observation as PRED/<obs_id>.npz",
        description="Run a method over a data set and write each observation's K clamped "
        "completions as PRED/<obs_id>.npz (bool array 'samples', shape (K, 256, 256)). "
        "Resumable: existing files are kept.",
    )
    add_data_arguments(parser)
    add_method_arguments(parser, required=True)
    add_conditioning_argument(parser)
    parser.add_argument("--out", required=True, help="predictions folder PRED")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        source = method_source(args.method, args.checkpoint, args.samples, args.seed,
                               args.conditioning, steps=args.steps, guidance=args.guidance,
                               temperature=args.temperature, runtime=args.runtime,
                               solver=args.solver)
    except FlatLandsDataError:
        raise
    except ValueError as error:  # options the method does not take
        raise FlatLandsDataError(f"--method {args.method}", str(error)) from error
    counts = predict(
        args.data, source, args.out, split=split_value(args.split), batch_size=args.batch_size,
        limit=args.limit, every=args.every,
        ood_sources=tuple(args.ood_source) if args.ood_source else None,
        skip_invalid=args.skip_invalid,
        progress=not args.quiet,
    )
    print(f"wrote {counts['written']} predictions to {args.out} "
          f"({counts['existing']} already there, {counts['skipped_invalid']} invalid skipped)")
    return 0
