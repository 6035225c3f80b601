"""``flatlands pack``: convert a release (folder or zip) into a packed store."""

from __future__ import annotations

import argparse
import sys

from flatlands.commands._common import POSITIVE_INT
from flatlands.io.release import DEFAULT_OOD_SOURCES
from flatlands.io.store import pack_release


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "pack", help="convert a release folder or zip into a packed store",
        description=(
            "Read every observation of a FlatLands release (folder in any nesting, or the "
            "zip archive), check it, and write a packed store to OUT: one random-access data "
            "file per split plus manifest.json. Nothing is left in OUT when packing fails. "
            "Exit status 0 on success, 2 on bad input."
        ),
    )
    parser.add_argument("release", help="release folder or .zip archive")
    parser.add_argument("out", help="store folder to write (an existing store is replaced)")
    parser.add_argument(
        "--skip-invalid", action="store_true",
        help="leave out bad observations, list and count them (default: stop at the first)",
    )
    parser.add_argument(
        "--ood-source", action="append", metavar="NAME", dest="ood_sources",
        help=f"source to mark out-of-distribution; repeatable; added to the sources the "
             f"release declares OOD (flatlands build --ood-source) (default: those, and "
             f"{', '.join(DEFAULT_OOD_SOURCES)} unless the release says otherwise)",
    )
    parser.add_argument("--workers", type=POSITIVE_INT, default=4,
                        help="PNG-decoding threads (default 4)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    summary = pack_release(
        args.release, args.out, ood_sources=args.ood_sources,
        skip_invalid=args.skip_invalid, progress=not args.quiet, workers=args.workers,
    )
    for error in summary["errors"]:
        print(f"invalid: {error}", file=sys.stderr)
    print(f"packed {summary['total']} observations into {args.out}")
    for split, count in summary["counts"].items():
        print(f"  {split:<8} {count:>9}")
    print(f"store: {summary['store_bytes']} bytes, "
          f"{summary['bytes_per_observation']:.0f} bytes per observation")
    print(f"{summary['skipped']} invalid observations skipped")
    return 0
