"""``flatlands validate``: read a FlatLands release (folder or zip) or a packed store and
check every observation."""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from tqdm import tqdm

from flatlands.errors import FlatLandsDataError
from flatlands.io.data import open_observations
from flatlands.io.release import (
    DEFAULT_OOD_SOURCES,
    Release,
    canonical_source,
    declared_ood,
    resolve_ood_sources,
)
from flatlands.io.store import MANIFEST_NAME
from flatlands.observation import Observation


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "validate", help="check a FlatLands release folder or zip archive, or a packed store",
        description=(
            "Read every observation of a FlatLands release (an unpacked folder in any "
            "nesting, or the released zip archive) and check its PNGs, metadata.json and "
            "map invariants (a packed store: every observation read back, checksums and "
            "invariants checked). Prints the observation counts per split and source. Exit "
            "status 0 when everything is valid, 2 otherwise."
        ),
    )
    parser.add_argument("release", help="release folder or .zip archive, or a packed store")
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


def _read_each(items: Iterable[Any], read: Callable[[Any], Observation],
               args: argparse.Namespace, errors: list[FlatLandsDataError]
               ) -> Iterator[Observation]:
    """``read(item)`` for each of ``items`` under a progress bar; a bad one stops the run,
    or with ``--skip-invalid`` is listed, kept in ``errors`` and skipped."""
    progress = tqdm(items, unit="obs", disable=args.quiet, file=sys.stderr)
    for item in progress:
        try:
            observation = read(item)
        except FlatLandsDataError as error:
            if not args.skip_invalid:
                raise
            errors.append(error)
            progress.write(f"invalid: {error}", file=sys.stderr)
            continue
        yield observation


def _print_counts(counts: Counter[tuple[str, str, bool]]) -> None:
    print(f"{'split':<8} {'source':<16} {'ood':<4} {'observations':>12}")
    for (split, source, ood), count in sorted(counts.items()):
        print(f"{split:<8} {source:<16} {int(ood):<4} {count:>12}")


def _validate_store(args: argparse.Namespace) -> int:
    """A packed store: every observation read back (its checksums and the map invariants
    checked), counted per split and source."""
    store = open_observations(args.release, ood_sources=args.ood_sources)
    errors: list[FlatLandsDataError] = []
    counts: Counter[tuple[str, str, bool]] = Counter(
        (observation.split or "none", observation.source, observation.ood)
        for observation in _read_each(range(len(store)), store.__getitem__, args, errors))
    _print_counts(counts)
    print(f"packed store of {len(store)} observations: {sum(counts.values())} valid, "
          f"{len(errors)} invalid")
    return 2 if errors else 0


def run(args: argparse.Namespace) -> int:
    path = Path(args.release)
    if path.is_dir() and (path / MANIFEST_NAME).is_file():
        return _validate_store(args)
    if path.is_dir() and any(path.glob("*.flst")):
        raise FlatLandsDataError(path, f"holds packed shards (.flst) but no {MANIFEST_NAME}: "
                                 "a damaged packed store (pack the release again)")
    errors: list[FlatLandsDataError] = []
    counts: Counter[tuple[str, str]] = Counter()
    declared: set[str] = set()
    stated: set[str] = set()
    with Release(args.release, split_from=args.split_from) as release:
        if not release.entries:
            raise FlatLandsDataError(release.path, "no observation folders found")
        for observation in _read_each(release.entries, release.read, args, errors):
            counts[(observation.split or "none", observation.source)] += 1
            statement = declared_ood(observation.metadata)
            if statement is not None:
                (declared if statement else stated).add(observation.source)
        found = len(release)
    ood = {canonical_source(s) for s in resolve_ood_sources(declared, args.ood_sources, stated)}
    _print_counts(Counter({(split, source, source in ood): count
                           for (split, source), count in counts.items()}))
    valid = sum(counts.values())
    print(f"{found} observation folders: {valid} valid, {len(errors)} invalid")
    return 2 if errors else 0
