"""The packed FlatLands store: one random-access data file per split plus a JSON manifest.

A release of PNG folders costs four PNG decodes and five file opens per observation. The
store keeps the same observations in a few files that are memory-mapped, so reading one
observation touches one contiguous blob.

Layout of a store folder ``OUT/``::

    OUT/manifest.json       format name + version, store id, map size, per-split counts,
                            OOD sources used (``ood_sources``) and those the packed
                            release declared (``declared_ood_sources``, ``provenance.ood``)
    OUT/<split>.flst        one data file per split (``train``, ``val``, ``test``; observations
                            whose split is None go to ``unsplit.flst``)

Layout of a data file (little-endian)::

    header     64 bytes (see ``_HEADER``): magic, version, map count, map height/width,
               observation count, section offsets, CRC32 of the arrays and of the table
    records    one blob per observation: raw DEFLATE (zlib level 3, no zlib wrapper) of
               ``np.packbits`` of the stacked maps (C order, ``n * H * W / 8`` bytes)
               followed by the UTF-8 ``metadata.json`` dict. Layout 1 (whenever
               F_obs = F* & V & ~U, true for every observation made as SPEC §2 says)
               stores F*, V, U and rebuilds F_obs; layout 0 stores all four maps in
               ``MAP_NAMES`` order.
    arrays     at ``index_offset`` (8-byte aligned), each of length ``count`` unless noted:
               offsets int64 (count + 1; record i is bytes ``[offsets[i], offsets[i+1])``),
               position int64 (rank in the packed input, to restore the release order),
               r_cond float64, floor_prevalence float64, crc32 uint32 (of each record),
               source_code uint16 (index into the table's ``sources``), ood uint8,
               layout uint8
    table      zlib-compressed JSON: store id, split, obs ids, distinct source names

Why these choices (measured on room-like 256 x 256 maps, see ``benchmarks/bench_store.py``):
raw DEFLATE inflates a record about a third faster than a zlib-wrapped stream (no Adler-32
pass over the output; a CRC32 of the ~1 kB compressed record replaces it) and about 2.5x
faster than LZMA, whose records are only ~15 % smaller. Inflating is bound by the size of
its output, hence layout 1 (a quarter less; cropping the maps to their bounding box was
tried and cost more to scatter back than it saved inflating), and by the kind of matches:
level 3 (deflate_fast) inflates ~25 % faster than the lazy-matching levels 6 and 9 for
records ~1.7x larger, still well under the PNGs. The metadata dict travels inside the
record rather than in the table so that opening a 270k-observation store parses only ids,
sources and a few arrays, and a read still touches one blob.

Every read verifies the record's CRC32, that it decodes to the expected number of map
bytes, and the SPEC §2 invariants (bitwise on the packed maps; :func:`check_invariants`
words the error), so a damaged record raises :class:`FlatLandsDataError` whose ``where``
is ``<data file>!/<obs_id>`` and whose ``rule`` says what is wrong.
"""

from __future__ import annotations

import json
import mmap
import operator
import os
import re
import struct
import uuid
import zlib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from tqdm import tqdm

from flatlands import __version__
from flatlands.errors import FlatLandsDataError, InvariantError
from flatlands.files import atomic_write_text, json_default, temporary_file
from flatlands.io.release import (
    SPLITS,
    Release,
    canonical_source,
    declared_ood,
    resolve_ood_sources,
)
from flatlands.observation import MAP_NAMES, Observation, check_invariants
from flatlands.quantities import floor_prevalence, r_cond

STORE_FORMAT: str = "flatlands-store"
"""``format`` field of the manifest."""

STORE_VERSION: int = 1
"""``version`` field of the manifest and of every data file header."""

MANIFEST_NAME: str = "manifest.json"
DATA_SUFFIX: str = ".flst"

UNSPLIT: str = "unsplit"
"""Split name (and data file stem) of observations whose split is None."""

STANDARD_SPLITS: tuple[str, ...] = ("train", "val", "test", UNSPLIT)
"""Known split names, in the order the manifest lists them (any others sort in between)."""

_MAGIC = b"FLATSTOR"
_HEADER = struct.Struct("<8sHHIIIQQQQII")
# magic, version, map count, height, width, reserved, count, index_offset, table_offset,
# table_length, arrays_crc, table_crc: 64 bytes.
assert _HEADER.size == 64

_CODEC = "packbits+deflate"
_COMPRESSION_LEVEL = 3  # deflate_fast: inflates ~25 % faster than 6 or 9, records ~1.7x larger
_TEMP_SUFFIX = ".tmp"
_SPLIT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
_STALE_TEMP = re.compile(r"\.[A-Za-z0-9_.-]+\.[A-Za-z0-9_]{8}\.tmp")
"""Names of the temporary files of ``tempfile.mkstemp`` as the writer calls it."""


def _split_key(obs: Observation) -> str:
    """Store split key of an observation: its split, ``unsplit`` for None (``validation``
    is stored as ``val``).

    Raises:
        FlatLandsDataError: a split that cannot name a data file, or literally ``unsplit``.
    """
    if obs.split is None:
        return UNSPLIT
    key = "val" if obs.split.lower() == "validation" else obs.split
    if key == UNSPLIT or not _SPLIT_NAME.fullmatch(key) or key.endswith(_TEMP_SUFFIX):
        raise FlatLandsDataError(obs.obs_id, f"split {obs.split!r} cannot name a store split")
    return key


@dataclass(frozen=True)
class ObservationEntry:
    """One observation of a store or a release, as listed before its maps are read.

    Attributes:
        obs_id: the observation id (unique in the store; names ``PRED/<obs_id>.npz``).
        location: printable location: ``<data file>!/<obs_id>`` in a store, the observation
            folder (``archive.zip!/inner/folder`` in a zip) in a release.
        split: ``train``, ``val``, ``test``, or None when the observation has no split.
        source: source data set (canonical spelling), ``"unknown"`` when absent.
        ood: whether the source is declared out-of-distribution.
    """

    obs_id: str
    location: str
    split: str | None
    source: str
    ood: bool


class LazyMetadata(Mapping[str, Any]):
    """An observation's metadata, parsed from its record's JSON on first access.

    Parsing is a fifth of a store read and the evaluator never looks at metadata, so it
    is deferred; the record's CRC was already checked. Compares equal to the dict it holds.

    Raises (on first access):
        FlatLandsDataError: naming the record when the JSON is broken or not an object.
    """

    __slots__ = ("_data", "_value", "_where")

    def __init__(self, data: bytes, where: str) -> None:
        self._data, self._where = data, where
        self._value: dict[str, Any] | None = None

    def _parsed(self) -> dict[str, Any]:
        if self._value is None:
            try:
                value = json.loads(self._data.decode("utf-8"))
            except ValueError as error:  # UnicodeDecodeError is one
                raise FlatLandsDataError(self._where,
                                         f"record metadata is not JSON: {error}") from None
            if not isinstance(value, dict):
                raise FlatLandsDataError(self._where, "record metadata is not a JSON object")
            self._value = value
        return self._value

    def __getitem__(self, key: str) -> Any:
        return self._parsed()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._parsed())

    def __len__(self) -> int:
        return len(self._parsed())

    def __repr__(self) -> str:
        return repr(self._parsed())


# --------------------------------------------------------------------------- encoding


_LAYOUT_FULL = 0
"""Record maps: F*, V, F_obs, U (:data:`MAP_NAMES` order)."""

_LAYOUT_DERIVED = 1
"""Record maps: F*, V, U; F_obs = F* & V & ~U (= F* & O, SPEC §2) is rebuilt on read, so a
quarter less to inflate. Used whenever that identity holds (it does for every observation
made as SPEC §2 says)."""

_LAYOUT_ORDER: dict[int, tuple[int, int, int, int]] = {
    _LAYOUT_FULL: (0, 1, 2, 3), _LAYOUT_DERIVED: (0, 1, 3, 2),
}
"""Per layout, the slot of F*, V, F_obs, U among the decoded maps."""

_STORED_MAPS: dict[int, int] = {_LAYOUT_FULL: 4, _LAYOUT_DERIVED: 3}


def _map_words(packed: np.ndarray, cells: int) -> np.ndarray | None:
    """Packed maps ``(4 * cells / 8,)`` uint8 as ``(4, words)``: uint64 words when ``cells``
    is a multiple of 64, else bytes; None when maps do not start on byte boundaries."""
    if cells % 64 == 0:
        return packed.view(np.uint64).reshape(4, -1)
    if cells % 8 == 0:
        return packed.reshape(4, -1)
    return None


def _encode_record(obs: Observation) -> tuple[bytes, int]:
    """One record and its layout: raw DEFLATE of the packed maps + UTF-8 metadata JSON."""
    derived = obs.floor & obs.valid & ~obs.unobserved
    if obs.floor.size % 8 == 0 and np.array_equal(obs.observed_floor, derived):
        layout, maps = _LAYOUT_DERIVED, np.stack([obs.floor, obs.valid, obs.unobserved])
    else:
        layout, maps = _LAYOUT_FULL, obs.stacked()
    try:
        meta = json.dumps(obs.metadata, separators=(",", ":"), ensure_ascii=False,
                          default=json_default).encode("utf-8")
    except (TypeError, ValueError) as error:
        raise FlatLandsDataError(obs.obs_id,
                                 f"metadata is not JSON-serialisable: {error}") from None
    compressor = zlib.compressobj(_COMPRESSION_LEVEL, zlib.DEFLATED, -15, 9)
    record = compressor.compress(np.packbits(maps.reshape(-1)).tobytes())
    return record + compressor.compress(meta) + compressor.flush(), layout


def _decode_maps(payload: bytes, layout: int, cells: int) -> tuple[np.ndarray, bool | None, int]:
    """The 4 packed maps ``(ceil(4 * cells / 8),)`` uint8 (slots as :data:`_LAYOUT_ORDER`)
    from a record's payload, whether the SPEC §2 invariants hold (None: not checkable on
    the packed maps, check the unpacked ones), and the payload bytes they used.

    The check is :func:`check_invariants` done bitwise on 64-bit words (~5x faster than on
    bool maps): F_obs <= F* & V, U <= V, F_obs & U = 0, and U & V (= U once U <= V) not
    empty. With the derived layout the first and third hold by construction.

    Raises:
        ValueError: the payload is too short for the maps.
    """
    used = (_STORED_MAPS[layout] * cells + 7) // 8
    if len(payload) < used:
        raise ValueError(f"{len(payload)} bytes, the maps need {used}")
    # np.count_nonzero rather than .any(): half the call overhead on these short arrays
    if layout == _LAYOUT_DERIVED:
        packed = np.empty(cells // 2, np.uint8)
        packed[:used] = np.frombuffer(payload, np.uint8, used)
        floor, valid, unobserved, observed_floor = _map_words(packed, cells)
        np.bitwise_and(floor, valid, out=observed_floor)
        observed_floor &= ~unobserved
        holds = not np.count_nonzero(unobserved & ~valid) and np.count_nonzero(unobserved) > 0
        return packed, holds, used
    packed = np.frombuffer(payload, np.uint8, used)
    words = _map_words(packed, cells)
    if words is None:
        return packed, None, used
    floor, valid, observed_floor, unobserved = words
    bad = observed_floor & ~(floor & valid)
    bad |= unobserved & (observed_floor | ~valid)
    return packed, not np.count_nonzero(bad) and np.count_nonzero(unobserved) > 0, used


# --------------------------------------------------------------------------- writing


@dataclass
class _SplitWriter:
    """Streams one split's records to a temporary file in the store folder."""

    folder: Path
    key: str
    height: int
    width: int
    temp_path: Path = field(init=False)
    offsets: list[int] = field(default_factory=list)
    positions: list[int] = field(default_factory=list)
    r_cond: list[float] = field(default_factory=list)
    prevalence: list[float] = field(default_factory=list)
    crc: list[int] = field(default_factory=list)
    source_codes: list[int] = field(default_factory=list)
    ood: list[bool] = field(default_factory=list)
    layouts: list[int] = field(default_factory=list)
    obs_ids: list[str] = field(default_factory=list)
    sources: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        handle, self.temp_path = temporary_file(self.folder, prefix=f".{self.key}.",
                                                suffix=_TEMP_SUFFIX)
        self.file = os.fdopen(handle, "wb")
        self.file.write(bytes(_HEADER.size))
        self.offsets.append(_HEADER.size)

    def add(self, obs: Observation, position: int, ood: bool) -> None:
        record, layout = _encode_record(obs)
        self.file.write(record)
        self.layouts.append(layout)
        self.offsets.append(self.offsets[-1] + len(record))
        self.crc.append(zlib.crc32(record))
        self.positions.append(position)
        self.r_cond.append(float(r_cond(obs.observed_floor, obs.floor)))
        self.prevalence.append(float(floor_prevalence(obs.floor, obs.eval_mask)))
        self.source_codes.append(self.sources.setdefault(obs.source, len(self.sources)))
        self.ood.append(ood)
        self.obs_ids.append(obs.obs_id)

    def finish(self, store_id: str, split: str | None) -> int:
        """Write arrays, table and header; flush to disk. Returns the file size in bytes."""
        if len(self.sources) > np.iinfo(np.uint16).max:
            raise FlatLandsDataError(str(self.temp_path), "more than 65535 distinct sources")
        end = self.offsets[-1]
        index_offset = -(-end // 8) * 8
        arrays = b"".join([
            bytes(index_offset - end),
            np.asarray(self.offsets, "<i8").tobytes(),
            np.asarray(self.positions, "<i8").tobytes(),
            np.asarray(self.r_cond, "<f8").tobytes(),
            np.asarray(self.prevalence, "<f8").tobytes(),
            np.asarray(self.crc, "<u4").tobytes(),
            np.asarray(self.source_codes, "<u2").tobytes(),
            np.asarray(self.ood, "u1").tobytes(),
            np.asarray(self.layouts, "u1").tobytes(),
        ])
        table_offset = end + len(arrays)
        table = zlib.compress(json.dumps({
            "store_id": store_id, "split": split, "obs_ids": self.obs_ids,
            "sources": list(self.sources),
        }, ensure_ascii=False).encode("utf-8"), 6)
        self.file.write(arrays)
        self.file.write(table)
        header = _HEADER.pack(
            _MAGIC, STORE_VERSION, len(MAP_NAMES), self.height, self.width, 0, len(self.obs_ids),
            index_offset, table_offset, len(table), zlib.crc32(arrays[index_offset - end:]),
            zlib.crc32(table),
        )
        self.file.seek(0)
        self.file.write(header)
        self.file.flush()
        os.fsync(self.file.fileno())
        self.file.close()
        return table_offset + len(table)

    def abort(self) -> None:
        self.file.close()
        self.temp_path.unlink(missing_ok=True)


def _split_order(keys: Iterable[str]) -> list[str]:
    standard = [key for key in STANDARD_SPLITS if key in keys and key != UNSPLIT]
    others = sorted(key for key in keys if key not in STANDARD_SPLITS)
    return standard + others + ([UNSPLIT] if UNSPLIT in keys else [])


def _prepare_output(out: Path) -> list[str]:
    """Check that ``out`` may receive a store; return the data files of a store it holds.

    Temporary files a killed earlier pack left behind (``.<name>.<8 chars>.tmp``) are
    removed, once ``out`` is known to be a store folder or otherwise empty.
    """
    if out.exists() and not out.is_dir():
        raise FlatLandsDataError(str(out), "store output must be a folder")
    if not out.exists():
        return []
    contents = list(out.iterdir())
    stale = [path for path in contents if _STALE_TEMP.fullmatch(path.name)]
    old_files = []
    if is_store(out):
        old_files = [split["file"] for split in _read_manifest(out)["splits"].values()]
    elif len(stale) < len(contents):
        raise FlatLandsDataError(
            str(out), "output folder is not empty and holds no FlatLands store; not overwriting"
        )
    for path in stale:
        path.unlink()
    return old_files


def _write_json_atomic(path: Path, content: dict[str, Any]) -> None:
    """Write ``content`` as JSON atomically; the temporary sibling ends in ``_TEMP_SUFFIX``
    (the suffix :mod:`flatlands.atomic` uses), so a later pack can clear leftovers."""
    atomic_write_text(path, json.dumps(content, indent=2, ensure_ascii=False) + "\n")


def write_store(
    observations: Iterable[Observation],
    out: str | os.PathLike[str],
    *,
    ood_sources: Iterable[str] | None = None,
    ood_from_metadata: bool = False,
    progress: bool = False,
) -> dict[str, int]:
    """Pack observations into a store folder ``out`` (created if missing).

    Every observation is checked (SPEC §2 invariants, one map shape for the whole store,
    unique ids) before it is written. Each data file is written to a temporary file in
    ``out`` and moved into place with ``os.replace`` only once all observations have been
    written; the manifest is replaced last. On any failure (including KeyboardInterrupt)
    the temporary files are removed, ``out`` is left as it was (removed again if this call
    created it) and the error propagates. An existing store in ``out`` is replaced; any other
    non-empty folder is refused.

    Args:
        observations: the observations, in the order a reader of the whole store returns them.
        out: the store folder.
        ood_sources: source names declared OOD (canonical spelling applied); each
            observation's ``ood`` flag is recomputed from its source. None keeps each
            observation's own ``ood`` flag and records the flagged sources in the manifest.
        ood_from_metadata: flag instead the sources the observations' metadata declares OOD
            (``provenance.ood``) plus ``ood_sources`` (None = none given: then also the
            default ``ScanNet++`` unless the metadata says otherwise; see
            :func:`~flatlands.io.release.resolve_ood_sources`). Either way the declared
            sources are recorded in the manifest as ``declared_ood_sources``, so that a
            store read with other ``ood_sources`` adds them as a release folder would.
        progress: show a tqdm progress bar.

    Returns:
        observation count per split key (``train``, ``val``, ``test``, ``unsplit``, ...),
        in manifest order.

    Raises:
        FlatLandsDataError: a bad observation (InvariantError naming its id), duplicate ids,
            mixed map shapes, or an output folder that is not a store.
    """
    out = Path(out)
    old_files = _prepare_output(out)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    store_id = uuid.uuid4().hex
    writers: dict[str, _SplitWriter] = {}
    moved: list[Path] = []
    shape: tuple[int, int] | None = None
    seen_ids: set[str] = set()
    flagged: set[str] = set()
    declared: set[str] = set()
    stated: set[str] = set()
    ood_sources = None if ood_sources is None else tuple(ood_sources)
    ood_names = None if ood_sources is None else {canonical_source(s) for s in ood_sources}
    total = len(observations) if hasattr(observations, "__len__") else None
    try:
        for position, obs in enumerate(tqdm(observations, total=total, desc="packing",
                                            unit="obs", disable=not progress)):
            obs.check()
            if shape is None:
                shape = obs.floor.shape
            elif obs.floor.shape != shape:
                raise FlatLandsDataError(
                    obs.obs_id, f"map shape {obs.floor.shape} differs from the store's {shape}"
                )
            if obs.obs_id in seen_ids:
                raise FlatLandsDataError(obs.obs_id, "duplicate observation id in the store")
            seen_ids.add(obs.obs_id)
            statement = declared_ood(obs.metadata)
            if statement is not None:
                (declared if statement else stated).add(canonical_source(obs.source))
            ood = obs.ood if ood_names is None else canonical_source(obs.source) in ood_names
            if ood:
                flagged.add(obs.source)
            key = _split_key(obs)
            if key not in writers:
                writers[key] = _SplitWriter(out, key, *shape)
            writers[key].add(obs, position, ood)
        if ood_from_metadata:  # the declared sources are known only now: set every flag again
            ood_names = {canonical_source(s)
                         for s in resolve_ood_sources(declared, ood_sources, stated)}
            for writer in writers.values():
                names = list(writer.sources)
                writer.ood = [canonical_source(names[code]) in ood_names
                              for code in writer.source_codes]
        splits: dict[str, dict[str, Any]] = {}
        for key in _split_order(writers):
            size = writers[key].finish(store_id, None if key == UNSPLIT else key)
            splits[key] = {"file": key + DATA_SUFFIX, "count": len(writers[key].obs_ids),
                           "bytes": size}
        height, width = shape if shape is not None else (0, 0)
        manifest = {
            "format": STORE_FORMAT, "version": STORE_VERSION, "store_id": store_id,
            "created_by": f"flatlands {__version__}", "codec": _CODEC,
            "map_names": list(MAP_NAMES), "map_size": [height, width],
            "ood_sources": sorted(flagged if ood_names is None else ood_names),
            "declared_ood_sources": sorted(declared),
            "total": sum(split["count"] for split in splits.values()), "splits": splits,
        }
        for key in splits:
            os.replace(writers[key].temp_path, out / splits[key]["file"])
            moved.append(out / splits[key]["file"])
        _write_json_atomic(out / MANIFEST_NAME, manifest)
    except BaseException:
        for writer in writers.values():
            writer.abort()
        if not old_files:
            for path in moved:
                path.unlink(missing_ok=True)
        # else: an old manifest now lists a file of this store; readers refuse it by store id
        if created and not any(out.iterdir()):
            out.rmdir()
        raise
    for name in set(old_files) - {split["file"] for split in splits.values()}:
        (out / name).unlink(missing_ok=True)
    return {key: split["count"] for key, split in splits.items()}


# --------------------------------------------------------------------------- reading


def _read_manifest(folder: Path) -> dict[str, Any]:
    path = folder / MANIFEST_NAME
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise FlatLandsDataError(str(path), f"unreadable store manifest: {error}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != STORE_FORMAT:
        raise FlatLandsDataError(str(path), f"not a {STORE_FORMAT} manifest")
    if manifest.get("version") != STORE_VERSION:
        raise FlatLandsDataError(
            str(path), f"store version {manifest.get('version')} is not supported "
                       f"(this flatlands reads version {STORE_VERSION})"
        )
    return manifest


def is_store(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a store folder (or its manifest file) of a supported version."""
    path = Path(path)
    if path.is_file() and path.name == MANIFEST_NAME:
        path = path.parent
    if not (path / MANIFEST_NAME).is_file():
        return False
    try:
        _read_manifest(path)
    except FlatLandsDataError:
        return False
    return True


class _SplitFile:
    """One data file: its arrays and table in memory, its records memory-mapped on demand.

    Picklable: the mmap is dropped on pickling and re-opened lazily in the new process,
    after checking that the file still has the header read at open.
    """

    def __init__(self, path: Path, store_id: str, count: int,
                 shape: tuple[int, int]) -> None:
        self.path = path
        try:
            file = open(path, "rb")
        except OSError as error:
            self._fail(f"cannot open store data file: {error.strerror}")
        with file:
            size = os.fstat(file.fileno()).st_size
            self.header = file.read(_HEADER.size)
            (magic, version, map_count, height, width, _, self.count, index_offset,
             table_offset, table_length, arrays_crc, table_crc) = self._unpack_header()
            if magic != _MAGIC or version != STORE_VERSION or map_count != len(MAP_NAMES):
                self._fail("not a FlatLands store data file of a supported version")
            if not _HEADER.size <= index_offset <= table_offset == size - table_length:
                self._fail("section offsets do not fit the file (truncated or damaged)")
            if self.count != count or (height, width) != shape:
                self._fail(f"holds {self.count} observations of {height} x {width}, the manifest "
                           f"says {count} of {shape[0]} x {shape[1]}")
            file.seek(index_offset)
            arrays = file.read(table_offset - index_offset)
            table = file.read(table_length)
        if zlib.crc32(arrays) != arrays_crc or zlib.crc32(table) != table_crc:
            self._fail("index or table checksum mismatch (file damaged)")
        try:
            content = json.loads(zlib.decompress(table))
        except (zlib.error, ValueError) as error:
            self._fail(f"unreadable table: {error}")
        if content["store_id"] != store_id:
            self._fail("belongs to another store than its manifest (interrupted re-pack?)")
        n = self.count
        sizes = [("<i8", n + 1), ("<i8", n), ("<f8", n), ("<f8", n), ("<u4", n), ("<u2", n),
                 ("u1", n), ("u1", n)]
        if len(arrays) != sum(np.dtype(dtype).itemsize * length for dtype, length in sizes):
            self._fail(f"index section of {len(arrays)} bytes does not hold {n} observations")
        columns, start = [], 0
        for dtype, length in sizes:
            column = np.frombuffer(arrays, dtype, count=length, offset=start)
            columns.append(column.astype(np.dtype(dtype).newbyteorder("="), copy=True))
            start += column.nbytes
        (offsets, self.positions, self.r_cond, self.floor_prevalence, crc,
         self.source_codes, ood, layouts) = columns
        # Python lists: indexing them costs a third of indexing NumPy arrays, once per read
        self.offsets, self.crc, self.layouts = offsets.tolist(), crc.tolist(), layouts.tolist()
        self.ood = ood.astype(bool)
        self.split: str | None = content["split"]
        self.obs_ids: list[str] = content["obs_ids"]
        self.sources: list[str] = content["sources"]
        self.height, self.width = shape
        self.bufsize = (4 * self.height * self.width + 7) // 8 + 4096  # maps + metadata
        self._map: mmap.mmap | None = None

    def _unpack_header(self) -> tuple[Any, ...]:
        if len(self.header) != _HEADER.size:
            self._fail("truncated header")
        return _HEADER.unpack(self.header)

    def _fail(self, rule: str) -> NoReturn:
        raise FlatLandsDataError(str(self.path), rule)

    def _records(self) -> mmap.mmap:
        if self._map is None:
            with open(self.path, "rb") as file:
                if file.read(_HEADER.size) != self.header:
                    self._fail("changed since the store was opened")
                self._map = mmap.mmap(file.fileno(), 0, access=mmap.ACCESS_READ)
        return self._map

    def location(self, local: int) -> str:
        return f"{self.path}!/{self.obs_ids[local]}"

    def read(self, local: int, source: str, ood: bool) -> Observation:
        """Decode, check and return observation ``local`` of this file.

        Raises:
            FlatLandsDataError: naming ``<data file>!/<obs_id>`` and the rule (checksum,
                decoding, metadata) or, as :class:`InvariantError`, the SPEC §2 rule broken.
        """
        records = self._map if self._map is not None else self._records()
        record = records[self.offsets[local]:self.offsets[local + 1]]
        if zlib.crc32(record) != self.crc[local]:
            raise FlatLandsDataError(self.location(local),
                                     "record checksum mismatch (corrupt blob)")
        layout = self.layouts[local]
        try:
            payload = zlib.decompress(record, -15, self.bufsize)
            packed, valid, used = _decode_maps(payload, layout, self.height * self.width)
        except (zlib.error, ValueError, KeyError) as error:
            raise FlatLandsDataError(self.location(local),
                                     f"record of layout {layout} does not decode: {error}"
                                     ) from None
        unpacked = np.unpackbits(packed, count=4 * self.height * self.width).view(bool)
        unpacked = unpacked.reshape(4, self.height, self.width)
        maps = [unpacked[slot] for slot in _LAYOUT_ORDER[layout]]
        if not valid:
            check_invariants(*maps, name=self.location(local))  # raises, naming the rule
            if valid is not None:
                raise InvariantError(self.location(local), "packed-map invariant check failed")
        metadata = LazyMetadata(payload[used:], self.location(local))
        return Observation(
            obs_id=self.obs_ids[local], floor=maps[0], valid=maps[1], observed_floor=maps[2],
            unobserved=maps[3], metadata=metadata, split=self.split, source=source, ood=ood,
        )

    def close(self) -> None:
        if self._map is not None:
            self._map.close()
            self._map = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_map"] = None
        return state


class PackedStore(Sequence[Observation]):
    """A store folder (written by :func:`write_store`) as a ``Sequence[Observation]``.

    Opening reads the manifest and the index/table of the selected data files (no maps);
    ``store[i]`` decodes one record (one contiguous blob of the memory-mapped file), checks
    it and returns an :class:`Observation` with ``split``, ``source``, ``ood`` and
    ``metadata`` set. The order is the order the observations were packed in (so a packed
    release reads back in the release's order, also for a single split).

    Picklable (data files are re-mapped lazily in each process), so it can be handed to
    DataLoader workers.

    Args:
        path: the store folder (or its ``manifest.json``).
        split: ``train``, ``val`` (or ``validation``), ``test``, ``unsplit`` (observations
            without split) or another split key of the manifest; None for all. A standard
            split the store lacks gives an empty store.
        ood_sources: source names declared OOD (canonical spelling applied), added to
            those the packed release declared (the manifest's ``declared_ood_sources``, as
            a release folder read with them would); None keeps the flags decided when the
            store was packed.

    Attributes:
        path: the store folder.
        manifest: the manifest dict.
        r_cond: float64 ``(N,)``, |F_obs| / |F*| per observation (no map decoded).
        floor_prevalence: float64 ``(N,)``, |F* & M_eval| / |M_eval| per observation.
        ood: bool ``(N,)``, the OOD flag per observation.
        ood_sources: the OOD sources used (the manifest's when ``ood_sources`` is None).
        errors: always empty (a store holds only checked observations); kept so that a
            store and a release read through :func:`flatlands.io.data.open_observations`
            can be used interchangeably.

    Raises:
        FlatLandsDataError: not a store, an unknown split, or a damaged data file.
    """

    def __init__(self, path: str | os.PathLike[str], *, split: str | None = None,
                 ood_sources: Iterable[str] | None = None) -> None:
        path = Path(path)
        if path.name == MANIFEST_NAME and path.is_file():
            path = path.parent
        if not (path / MANIFEST_NAME).is_file():
            raise FlatLandsDataError(str(path), f"not a FlatLands store (no {MANIFEST_NAME})")
        self.path = path
        self.split = split
        self.manifest = _read_manifest(path)
        self.errors: list[FlatLandsDataError] = []
        splits: dict[str, dict[str, Any]] = self.manifest["splits"]
        keys = list(splits) if split is None else self._select(split, splits)
        shape = tuple(self.manifest["map_size"])
        self._files = [_SplitFile(path / splits[key]["file"], self.manifest["store_id"],
                                  splits[key]["count"], shape) for key in keys]

        def column(values: list[np.ndarray], dtype: Any) -> np.ndarray:
            return np.concatenate(values) if values else np.zeros(0, dtype)

        files = self._files
        order = np.argsort(column([f.positions for f in files], np.int64), kind="stable")
        self.r_cond: np.ndarray = column([f.r_cond for f in files], np.float64)[order]
        self.floor_prevalence: np.ndarray = column([f.floor_prevalence for f in files],
                                                   np.float64)[order]
        # Per-observation lookups used on every read are Python lists (cheaper to index).
        self._file_of: list[int] = column([np.full(f.count, i) for i, f in enumerate(files)],
                                          np.int64)[order].tolist()
        self._local: list[int] = column([np.arange(f.count) for f in files],
                                        np.int64)[order].tolist()
        self._sources: list[str] = column(
            [np.array(f.sources, dtype=object)[f.source_codes] for f in files], object
        )[order].tolist()
        if ood_sources is None:
            self.ood_sources: tuple[str, ...] = tuple(self.manifest.get("ood_sources", ()))
            self.ood: np.ndarray = column([f.ood for f in files], np.bool_)[order]
        else:
            self.ood_sources = resolve_ood_sources(
                self.manifest.get("declared_ood_sources", ()), tuple(ood_sources))
            names = {canonical_source(name) for name in self.ood_sources}
            flags = {source: canonical_source(source) in names for source in set(self._sources)}
            self.ood = np.array([flags[source] for source in self._sources], dtype=bool)
        self._ood: list[bool] = self.ood.tolist()
        self._entries: list[ObservationEntry] | None = None

    def _select(self, split: str, splits: dict[str, Any]) -> list[str]:
        key = "val" if split.lower() == "validation" else split
        if key in splits:
            return [key]
        if key in STANDARD_SPLITS:
            return []
        raise FlatLandsDataError(
            str(self.path), f"no split {split!r}: choose one of {sorted({*splits, *SPLITS})}"
        )

    @property
    def entries(self) -> list[ObservationEntry]:
        """One :class:`ObservationEntry` per observation, in store order."""
        if self._entries is None:
            prefixes = [f"{split_file.path}!/" for split_file in self._files]
            ids = [split_file.obs_ids for split_file in self._files]
            splits = [split_file.split for split_file in self._files]
            self._entries = [
                ObservationEntry(ids[i][j], prefixes[i] + ids[i][j], splits[i], source, ood)
                for i, j, source, ood in zip(self._file_of, self._local, self._sources,
                                             self._ood, strict=True)
            ]
        return self._entries

    def counts(self) -> dict[str, int]:
        """Observation count per split key (``unsplit`` for no split) of the selection."""
        return {(f.split or UNSPLIT): f.count for f in self._files}

    def __len__(self) -> int:
        return len(self._local)

    def __getitem__(self, index: int | slice) -> Observation | list[Observation]:
        """Observation ``index`` (negative counts from the end); a slice gives a list.

        Raises:
            IndexError: out of range.
            FlatLandsDataError: a damaged record (``where`` = ``<data file>!/<obs_id>``).
        """
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        index = operator.index(index)
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(f"observation index {index} out of range for {len(self)}")
        return self._files[self._file_of[index]].read(self._local[index], self._sources[index],
                                                      self._ood[index])

    def __iter__(self) -> Iterator[Observation]:
        for index in range(len(self)):
            yield self[index]

    def close(self) -> None:
        """Unmap the data files (they are mapped again if the store is read again)."""
        for split_file in self._files:
            split_file.close()

    def __enter__(self) -> PackedStore:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_entries"] = None  # cheap to rebuild, large to ship to workers
        return state

    def __repr__(self) -> str:
        return f"PackedStore({str(self.path)!r}, split={self.split!r}, n={len(self)})"


def pack_release(
    release_path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    ood_sources: Iterable[str] | None = None,
    skip_invalid: bool = False,
    progress: bool = True,
    workers: int = 4,
) -> dict[str, Any]:
    """Convert a release (folder or zip) into a store folder ``out``.

    Args:
        release_path: the release folder or ``.zip`` archive.
        out: the store folder (see :func:`write_store` for what it may already hold).
        ood_sources: source names declared OOD, added to those the release declares
            (``provenance.ood``, written by ``flatlands build --ood-source``); None = none
            given: the declared ones, and ``ScanNet++`` unless the release says otherwise.
        skip_invalid: skip bad observations (returned in ``errors``) instead of stopping at
            the first one (then nothing is written).
        progress: show a tqdm progress bar (on stderr).
        workers: PNG-decoding threads of the release reader.

    Returns:
        ``{"counts": {split key: n}, "total": n, "skipped": n_bad, "errors":
        [FlatLandsDataError, ...], "store_bytes": bytes of the data files,
        "bytes_per_observation": float}``.

    Raises:
        FlatLandsDataError: a bad observation (unless ``skip_invalid``), no observation
            folder in the release, or an ``out`` that may not receive a store.
    """
    release_path, out = Path(release_path), Path(out)
    if out.resolve() == release_path.resolve():
        raise FlatLandsDataError(str(out), "the store folder cannot be the release itself")
    if release_path.is_dir() and (release_path / MANIFEST_NAME).is_file():
        raise FlatLandsDataError(str(release_path), "is already a packed store (every command "
                                 "reads it as it is; pack takes a release folder or zip)")
    ood_sources = None if ood_sources is None else tuple(ood_sources)
    errors: list[FlatLandsDataError] = []
    with Release(release_path, ood_sources=ood_sources or ()) as release:
        if not release.entries:
            raise FlatLandsDataError(str(release_path), "no observation folders found")
        observations = tqdm(
            release.iter_observations(skip_invalid=skip_invalid, errors=errors,
                                      workers=workers),
            total=len(release), desc="packing", unit="obs", disable=not progress,
        )
        counts = write_store(observations, out, ood_sources=ood_sources, ood_from_metadata=True)
    manifest = _read_manifest(out)
    total = int(manifest["total"])
    store_bytes = sum(int(split["bytes"]) for split in manifest["splits"].values())
    return {
        "counts": counts, "total": total, "skipped": len(errors), "errors": errors,
        "store_bytes": store_bytes,
        "bytes_per_observation": store_bytes / total if total else 0.0,
    }
