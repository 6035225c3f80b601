"""One way to open FlatLands data, whatever its format: :func:`open_observations`.

A packed store (``flatlands pack``) and a release (PNG folders, unpacked or the zip) come
back as sequences that behave the same: ``len``, ``obs[i]`` (an :class:`Observation`,
checked), iteration, ``.entries`` (one :class:`ObservationEntry` per observation, listed
before any map is read) and ``.errors`` (bad observations skipped; always empty for a
store, which holds only checked observations).
"""

from __future__ import annotations

import dataclasses
import os
import zipfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from tqdm import tqdm

from flatlands.errors import FlatLandsDataError
from flatlands.io.release import (
    MAP_FILES,
    METADATA_FILE,
    Release,
    ReleaseEntry,
    canonical_source,
    canonical_split,
    declared_ood,
    decode_metadata,
    metadata_source,
    resolve_ood_sources,
)
from flatlands.io.store import (
    MANIFEST_NAME,
    UNSPLIT,
    ObservationEntry,
    PackedStore,
    is_store,
)
from flatlands.observation import Observation

_REQUIRED_FILES: tuple[str, ...] = (METADATA_FILE, *MAP_FILES.values())


def _wanted_split(split: str | None, where: Path) -> str | None:
    """Canonical split of a ``split`` argument; ``unsplit`` stays ``unsplit``."""
    if split is None or split == UNSPLIT:
        return split
    wanted = canonical_split(split)
    if wanted is None:
        raise FlatLandsDataError(
            str(where), f"no split {split!r}: choose train, val, test or {UNSPLIT}"
        )
    return wanted


class ReleaseObservations:
    """The observations of a release (folder or zip), optionally one split, as a sequence.

    Opening lists every observation folder and reads its ``metadata.json`` (not its PNGs)
    to learn its split, source and OOD flag, so :attr:`entries` is complete before any map
    is decoded. Observations outside the wanted split whose split folder already decides
    are not read at all. ``obs[i]`` reads and checks one observation (map-level errors such
    as wrong sizes, non-binary values or broken invariants are raised there).

    Picklable, so it can be handed to DataLoader workers (the release reopens a zip per
    process).

    Args:
        path: release folder or ``.zip`` archive.
        split: ``train``, ``val``/``validation``, ``test``, ``unsplit`` (observations
            without a split), or None for all.
        ood_sources: source names declared out-of-distribution, added to those the release
            declares (``provenance.ood``); None = none given: the declared ones, and
            :data:`~flatlands.io.release.DEFAULT_OOD_SOURCES` for the sources the release
            says nothing about (:func:`~flatlands.io.release.resolve_ood_sources`). What
            the release declares is read from the listed observations (the wanted split's,
            and any whose split only their metadata gives).
        skip_invalid: an observation whose folder lacks a file or whose metadata is bad is
            left out and its error kept in :attr:`errors` (instead of raised); iteration
            also skips and records observations whose maps are bad.
        progress: show a tqdm progress bar while listing.

    Attributes:
        release: the underlying :class:`~flatlands.io.release.Release`.
        entries: the listed observations, in release order.
        errors: the errors of skipped observations.
        ood_sources: the OOD sources used (as
            :func:`~flatlands.io.release.resolve_ood_sources` lists them).

    Raises:
        FlatLandsDataError: no such folder/archive, no observation folder, an unknown
            split name, or (without ``skip_invalid``) the first bad folder or metadata.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        split: str | None = None,
        ood_sources: Iterable[str] | None = None,
        skip_invalid: bool = False,
        progress: bool = False,
    ) -> None:
        given = None if ood_sources is None else tuple(ood_sources)
        self.release = Release(path, ood_sources=given or ())
        self.path = self.release.path
        self.split = split
        self.skip_invalid = skip_invalid
        self.errors: list[FlatLandsDataError] = []
        self.entries: list[ObservationEntry] = []
        self._chosen: list[ReleaseEntry] = []
        if not self.release.entries:
            raise FlatLandsDataError(str(self.path), "no observation folders found")
        wanted = _wanted_split(split, self.path)
        folder_decides = self.release.split_from == "folder"
        declared: set[str] = set()
        stated: set[str] = set()
        archive = zipfile.ZipFile(self.path) if self.release.is_archive else None
        try:
            for entry in tqdm(self.release.entries, desc="listing", unit="obs",
                              disable=not progress):
                if (wanted is not None and folder_decides and entry.folder_split is not None
                        and entry.folder_split != wanted):
                    continue  # its split folder already says it is not wanted
                try:
                    listed, statement = self._list(entry, archive)
                except FlatLandsDataError as error:
                    if not skip_invalid:
                        raise
                    self.errors.append(error)
                    continue
                if statement is not None:
                    (declared if statement else stated).add(listed.source)
                if wanted is None or (listed.split or UNSPLIT) == wanted:
                    self.entries.append(listed)
                    self._chosen.append(entry)
        finally:
            if archive is not None:
                archive.close()
        self.ood_sources: tuple[str, ...] = resolve_ood_sources(declared, given, stated)
        self.release.ood_sources = frozenset(canonical_source(s) for s in self.ood_sources)
        self.entries = [dataclasses.replace(e, ood=e.source in self.release.ood_sources)
                        for e in self.entries]

    def _list(self, entry: ReleaseEntry, archive: zipfile.ZipFile | None
              ) -> tuple[ObservationEntry, bool | None]:
        """Split and source of one observation folder (OOD flag not yet set), and what it
        declares about its source (:func:`~flatlands.io.release.declared_ood`), from its
        metadata.json."""
        for name in _REQUIRED_FILES:
            if name not in entry.files:
                raise FlatLandsDataError(self.release.where(entry, name), f"missing {name}")
        metadata = self._metadata(entry, archive)
        source = metadata_source(metadata) or entry.folder_source or "unknown"
        return ObservationEntry(
            obs_id=entry.obs_id, location=self.release.where(entry),
            split=self.release.split_of(entry, metadata), source=source, ood=False,
        ), declared_ood(metadata)

    def _metadata(self, entry: ReleaseEntry, archive: zipfile.ZipFile | None) -> dict[str, Any]:
        where = self.release.where(entry, METADATA_FILE)
        member = f"{entry.location}/{METADATA_FILE}" if entry.location else METADATA_FILE
        try:
            if archive is None:
                data = (self.path / member).read_bytes()
            else:
                data = archive.read(member)
        except KeyError:
            # Member stored under a non-normalised name: let the release read it.
            return self.release.read(entry).metadata
        except (OSError, zipfile.BadZipFile, EOFError) as error:
            raise FlatLandsDataError(where, f"cannot read the file ({error})") from error
        return decode_metadata(data, where)

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, index: int | slice) -> Observation | list[Observation]:
        """Read and check observation ``index`` (negative counts from the end); a slice
        gives a list.

        Raises:
            IndexError: out of range.
            FlatLandsDataError: a bad file or broken invariant (``where`` names it).
        """
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        return self.release.read(self._chosen[index])

    def __iter__(self) -> Iterator[Observation]:
        """The observations in order; with ``skip_invalid`` bad ones are skipped and their
        errors appended to :attr:`errors`."""
        return self.release.iter_observations(skip_invalid=self.skip_invalid,
                                              errors=self.errors, entries=self._chosen)

    def close(self) -> None:
        """Close the archive handle, if any."""
        self.release.close()

    def __enter__(self) -> ReleaseObservations:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ReleaseObservations({str(self.path)!r}, split={self.split!r}, n={len(self)})"


Observations = PackedStore | ReleaseObservations
"""What :func:`open_observations` returns."""


def open_observations(
    path: str | os.PathLike[str],
    *,
    split: str | None = None,
    ood_sources: Iterable[str] | None = None,
    skip_invalid: bool = False,
    progress: bool = False,
) -> Observations:
    """Open a packed store or a release as a sequence of observations.

    A folder holding ``manifest.json`` is a store; any other folder, or a zip archive, is
    a release. Both results give ``len``, ``obs[i]`` (checked :class:`Observation` with
    ``split``, ``source``, ``ood`` and ``metadata``), iteration, ``.entries`` and
    ``.errors``.

    Args:
        path: store folder, release folder or release ``.zip``.
        split: ``train``, ``val``/``validation``, ``test``, ``unsplit`` (no split) or None
            for all.
        ood_sources: source names declared out-of-distribution, added to those the data
            declares (``flatlands build --ood-source``). None means: for a release, the
            declared ones, and :data:`~flatlands.io.release.DEFAULT_OOD_SOURCES` for the
            sources it says nothing about; for a store, the sources chosen at pack time.
            The result's ``ood_sources`` says which were used.
        skip_invalid: releases only (see :class:`ReleaseObservations`); a store has no
            invalid observations.
        progress: releases only: a progress bar while listing.

    Raises:
        FlatLandsDataError: naming ``path`` when it is missing or neither a store nor a
            release, or as :class:`PackedStore` / :class:`ReleaseObservations` raise.
    """
    path = Path(path)
    if not path.exists():
        raise FlatLandsDataError(str(path), "no such store, release folder or zip archive")
    if is_store(path) or (path / MANIFEST_NAME).is_file():
        return PackedStore(path, split=split, ood_sources=ood_sources)  # explains a bad store
    if path.is_dir() or zipfile.is_zipfile(path):
        return ReleaseObservations(
            path, split=split, skip_invalid=skip_invalid, progress=progress,
            ood_sources=ood_sources,
        )
    raise FlatLandsDataError(
        str(path), "neither a FlatLands store (no manifest.json) nor a release folder or "
                   "zip archive"
    )


class CombinedObservations:
    """Several data sets read as one sequence (e.g. procedural scenes and the training
    half of a real building set), each repeated ``weight`` times so a small one is not
    drowned: part ``i`` contributes its observations ``weight_i`` times in a row.

    Gives ``len``, ``obs[i]``, iteration, ``.entries``, ``.errors`` and ``.ood_sources``
    like :func:`open_observations` (each part keeps its own OOD rule).

    Args:
        parts: ``(observations, weight)`` pairs, ``weight >= 1``.
    """

    def __init__(self, parts: Iterable[tuple[Observations, int]]) -> None:
        self.parts = [(observations, int(weight)) for observations, weight in parts]
        if not self.parts or any(weight < 1 for _, weight in self.parts):
            raise ValueError("need at least one part, each with a weight >= 1")
        self._index: list[tuple[int, int]] = [
            (part, position)
            for part, (observations, weight) in enumerate(self.parts)
            for _ in range(weight) for position in range(len(observations))]
        self.entries = [self.parts[part][0].entries[position] for part, position in self._index]
        self.errors = [error for observations, _ in self.parts
                       for error in getattr(observations, "errors", [])]
        self.ood_sources = tuple(dict.fromkeys(
            name for observations, _ in self.parts for name in observations.ood_sources))

    def __len__(self) -> int:
        return len(self._index)

    def __getitem__(self, index: int) -> Observation:
        if not -len(self) <= index < len(self):
            raise IndexError(f"observation {index} out of range for {len(self)}")
        part, position = self._index[index]
        return self.parts[part][0][position]

    def __iter__(self) -> Iterator[Observation]:
        return (self[index] for index in range(len(self)))


def parse_weighted(text: str) -> tuple[str, int]:
    """``PATH`` or ``PATH*N`` (repeat the data set N times) -> ``(PATH, N)``.

    Raises:
        FlatLandsDataError: ``N`` is not a positive integer.
    """
    path, star, count = text.rpartition("*")
    if not star:
        return text, 1
    if not count.isdigit() or int(count) < 1:
        raise FlatLandsDataError(text, "a weighted data set is PATH*N with N a positive "
                                 "integer")
    return path, int(count)


def open_combined(items: Iterable[str], *, skip_invalid: bool = False
                  ) -> Observations | CombinedObservations:
    """One data set for ``PATH[*N]`` items: the one data set itself, or their
    :class:`CombinedObservations` (each opened whole; splits are chosen later)."""
    parsed = [parse_weighted(item) for item in items]
    if len(parsed) == 1 and parsed[0][1] == 1:
        return open_observations(parsed[0][0], skip_invalid=skip_invalid)
    return CombinedObservations((open_observations(path, skip_invalid=skip_invalid), weight)
                                for path, weight in parsed)
