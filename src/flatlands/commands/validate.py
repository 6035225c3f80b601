"""``flatlands validate``: read a FlatLands release (folder or zip) and check every file."""

from __future__ import annotations

import argparse
import sys
from collections import Counter

from tqdm import tqdm

from flatlands.errors import FlatLandsDataError
from flatlands.io.release import (
    DEFAULT_OOD_SOURCES,
    Release,
    canonical_source,
    declared_ood,
    resolve_ood_sources,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "validate", help="check a FlatLands release folder or zip archive",
        description=(
            "Read every observation of a FlatLands release (an unpacked folder in any "
            "nesting, or the released zip archive) and check its PNGs, metadata.json and "
            "map invariants. Prints the observation counts per split and source. Exit "
            "status 0 when everything is valid, 2 otherwise."
        ),
    )
    parser.add_argument("release", help="release folder or .zip archive")
    parser.add_argument(
        "--skip-invalid", action="store_true",
        help="keep going past bad observations, list each one and count them "
             "(default: stop at the first)",
    )
    parser.add_argument(
        "--ood-source", action="append", metavar="NAME", dest="ood_sources",
        help=f"source to mark out-of-distribution; repeatable; added to the sources the "
             f"release declares OOD (flatlands build --ood-source) (default: those, and "
             f"{', '.join(DEFAULT_OOD_SOURCES)} unless the release says otherwise)",
    )
    parser.add_argument(
        "--split-from", choices=("folder", "provenance"), default="folder",
        help="which wins when a split folder and provenance.original_split disagree "
             "(default: folder, as SPEC §6)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    errors: list[FlatLandsDataError] = []
    counts: Counter[tuple[str, str]] = Counter()
    declared: set[str] = set()
    stated: set[str] = set()
    with Release(args.release, split_from=args.split_from) as release:
        if not release.entries:
            raise FlatLandsDataError(release.path, "no observation folders found")
        progress = tqdm(release.entries, unit="obs", disable=args.quiet, file=sys.stderr)
        for entry in progress:
            try:
                observation = release.read(entry)
            except FlatLandsDataError as error:
                if not args.skip_invalid:
                    raise
                errors.append(error)
                progress.write(f"invalid: {error}", file=sys.stderr)
                continue
            counts[(observation.split or "none", observation.source)] += 1
            statement = declared_ood(observation.metadata)
            if statement is not None:
                (declared if statement else stated).add(observation.source)
        found = len(release)
    ood = {canonical_source(s) for s in resolve_ood_sources(declared, args.ood_sources, stated)}

    print(f"{'split':<8} {'source':<16} {'ood':<4} {'observations':>12}")
    for (split, source), count in sorted(counts.items()):
        print(f"{split:<8} {source:<16} {int(source in ood):<4} {count:>12}")
    valid = sum(counts.values())
    print(f"{found} observation folders: {valid} valid, {len(errors)} invalid")
    return 2 if errors else 0
