"""The FlatLands release format on disk (SPEC §6): reader and writer.

One folder per observation, ``obs_<id>/``, holding four 8-bit grey PNGs (0 or 255)
and ``metadata.json``:

=================  ======================  ==========================
map                file                    :class:`Observation` field
=================  ======================  ==========================
F* (floor)         ``floor_map.png``       ``floor``
V (valid)          ``epistemic_mask.png``  ``valid``
F_obs              ``observed_floor.png``  ``observed_floor``
U (unobserved)     ``unobserved.png``      ``unobserved``
=================  ======================  ==========================

The reader (:class:`Release`) takes an unpacked folder or the released zip archive
itself (never extracted), finds observation folders at any depth, and reads them
lazily one at a time, so a 270k-observation release costs memory only for its index.

Choices this module makes where SPEC §6 is silent (also in the docstrings below):

- An observation folder is a folder named ``obs_*`` or one holding at least one of the
  four map PNGs. Its id is the folder name without ``obs_``; when two folders give the
  same id, both take their release-relative path with ``/`` written as ``__`` instead.
- Split: the split folder (``train``, ``val``/``validation``, ``test``, any case)
  nearest above the observation, else ``provenance.original_split``, else ``None``.
  ``split_from="provenance"`` reverses that order.
- Source: ``scene.dataset`` (the release's key), else ``scene.source_dataset`` or
  ``scene.source``, else a known source name among the components of
  ``provenance.original_path``, else among the folders above the observation, else
  ``"unknown"``. Known names are spelled canonically (``scannetpp`` -> ``ScanNet++``).
- OOD: a release records a source declared out-of-distribution at build time as
  ``provenance.ood: true`` in each of its observations (``false`` for the others);
  readers that list the whole release first (:mod:`flatlands.io.data`, the store) treat
  the declared sources plus the caller's as OOD, and without the caller's, ``ScanNet++``
  too unless the release says otherwise (:func:`resolve_ood_sources`). :class:`Release`
  itself flags exactly the ``ood_sources`` it is given.
- Bad input raises :class:`~flatlands.errors.FlatLandsDataError` whose ``where`` is the
  file (``archive.zip!/member`` inside a zip) and ``rule`` the reason. Missing optional
  metadata keys and sections are tolerated; a section that is present must be an object.

The writer lays observations out as ``OUT/<split folder>/obs_<id>/`` (``train``,
``validation``, ``test``, as in the release; no split folder when the split is
``None``), checks every invariant first, and leaves no partial output: each observation
and each whole release are written to a hidden temporary folder and renamed into place.
"""

from __future__ import annotations

import gc
import io
import json
import math
import os
import re
import zipfile
import zlib
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Literal

import numpy as np
from PIL import Image, UnidentifiedImageError

from flatlands.errors import FlatLandsDataError
from flatlands.files import folder_writer, json_default
from flatlands.grid import CAMERA_CELL, CELL_SIZE_M, GRID_SIZE, HFOV_DEG, IMAGE_SIZE
from flatlands.observation import MAP_NAMES, Observation, check_invariants
from flatlands.quantities import difficulty, r_cond, upstream_tier

MAP_FILES: dict[str, str] = {
    "floor": "floor_map.png",
    "valid": "epistemic_mask.png",
    "observed_floor": "observed_floor.png",
    "unobserved": "unobserved.png",
}
"""File name of each map (keys are :data:`flatlands.observation.MAP_NAMES`)."""

METADATA_FILE: str = "metadata.json"
OBSERVATION_FILES: frozenset[str] = frozenset((*MAP_FILES.values(), METADATA_FILE))
FOLDER_PREFIX: str = "obs_"

METADATA_SECTIONS: tuple[str, ...] = ("observation", "scene", "provenance", "crop")
"""The sections of ``metadata.json`` (each optional when reading)."""

SOURCES: tuple[str, ...] = ("3RScan", "ARKitScenes", "Matterport3D", "ScanNet", "ZInD",
                            "ScanNet++")
"""The six FlatLands source data sets, spelled as the release spells them."""

DEFAULT_OOD_SOURCES: tuple[str, ...] = ("ScanNet++",)
"""Sources declared test-only out-of-distribution in FlatLands (used for the sources about
which neither the data nor the caller says anything: see :func:`resolve_ood_sources`)."""

OOD_KEY: str = "ood"
"""``provenance.ood``: whether the build declared the observation's source
out-of-distribution (``flatlands build --ood-source``); absent in the FlatLands release."""

SPLITS: tuple[str, ...] = ("train", "val", "test")
"""Split values of :attr:`Observation.split`."""

SPLIT_FOLDERS: dict[str, str] = {"train": "train", "val": "validation", "test": "test"}
"""Folder the writer uses for each split (the release's names)."""

_SPLIT_NAMES: dict[str, str] = {"train": "train", "val": "val", "valid": "val",
                                "validation": "val", "test": "test"}

_SOURCE_ALIASES: dict[str, str] = {
    "3rscan": "3RScan", "rio": "3RScan",
    "arkitscenes": "ARKitScenes", "arkit": "ARKitScenes",
    "matterport3d": "Matterport3D", "matterport": "Matterport3D", "mp3d": "Matterport3D",
    "scannet": "ScanNet",
    "zind": "ZInD",
    "scannet++": "ScanNet++", "scannetpp": "ScanNet++", "scannetplusplus": "ScanNet++",
}

_SOURCE_KEYS: tuple[str, ...] = ("dataset", "source_dataset", "source")
"""Keys of the ``scene`` section that may name the source, first found wins."""

_SAFE_ID = re.compile(r"[A-Za-z0-9_.+\-]+")


# --------------------------------------------------------------------------- names


def canonical_split(name: object) -> str | None:
    """``train``/``val``/``test`` for a split name (``valid``/``validation`` -> ``val``, any case);
    ``None`` when ``name`` is not a split name."""
    if not isinstance(name, str):
        return None
    return _SPLIT_NAMES.get(name.strip().lower())


def canonical_source(name: object) -> str:
    """The canonical spelling of a source name (``scannetpp`` -> ``ScanNet++``).

    Case, spaces, ``-`` and ``_`` are ignored for the six FlatLands sources; any other
    name (a user's own source) is returned stripped but otherwise unchanged.
    """
    text = str(name).strip()
    return _SOURCE_ALIASES.get(re.sub(r"[\s_\-]", "", text.lower()), text)


def _known_source(name: str) -> str | None:
    source = canonical_source(name)
    return source if source in SOURCES else None


def folder_name(obs_id: str) -> str:
    """The release folder of an observation: ``obs_<id>``.

    Raises:
        FlatLandsDataError: ``obs_id`` is empty, or not made of letters, digits and
            ``_ . + -`` (so that it is a safe file name everywhere), or starts with ``.``.
    """
    if not isinstance(obs_id, str) or not _SAFE_ID.fullmatch(obs_id) or obs_id.startswith("."):
        raise FlatLandsDataError(
            repr(obs_id), "observation id must be non-empty letters, digits and _ . + - "
            "(not starting with '.') to be a folder name"
        )
    return FOLDER_PREFIX + obs_id


# --------------------------------------------------------------------------- maps


def encode_map(values: np.ndarray) -> bytes:
    """PNG bytes of a bool map ``(H, W)``: 8-bit grey, 255 = True, 0 = False.

    The encoding is deterministic (no time stamp), so equal maps give equal files.
    """
    grey = np.where(np.asarray(values, dtype=bool), np.uint8(255), np.uint8(0))
    buffer = io.BytesIO()
    Image.fromarray(grey).save(buffer, format="PNG")
    return buffer.getvalue()


def decode_map(data: bytes, where: str, grid_size: int = GRID_SIZE) -> np.ndarray:
    """Decode and check one map PNG; bool ``(grid_size, grid_size)``, True where value > 127.

    Args:
        data: the file's bytes.
        where: how the file is named in errors.
        grid_size: required side in cells (256 for the canonical release).

    Raises:
        FlatLandsDataError: not a readable PNG, not 8-bit grey (1-bit is accepted), the
            wrong size, or values other than 0 and 255.
    """
    if not data:
        raise FlatLandsDataError(where, "not a readable PNG (the file is empty)")
    try:
        image = Image.open(io.BytesIO(data))
        image.load()
    except UnidentifiedImageError as error:  # its text names the in-memory buffer
        raise FlatLandsDataError(where, "not a readable PNG (not an image file Pillow "
                                 "knows)") from error
    except (OSError, SyntaxError, ValueError, Image.DecompressionBombError) as error:
        raise FlatLandsDataError(where, f"not a readable PNG ({error})") from error
    if image.format != "PNG":
        raise FlatLandsDataError(where, f"not a PNG file (found {image.format})")
    if image.mode not in ("L", "1"):
        raise FlatLandsDataError(where, f"image mode {image.mode}, expected 8-bit greyscale (L)")
    if image.size != (grid_size, grid_size):
        width, height = image.size
        raise FlatLandsDataError(
            where, f"image is {width} x {height}, expected {grid_size} x {grid_size}"
        )
    grey = np.asarray(image if image.mode == "L" else image.convert("L"))
    non_binary = (grey != 0) & (grey != 255)
    if non_binary.any():
        row, col = np.argwhere(non_binary)[0]
        raise FlatLandsDataError(
            where, f"non-binary values: {int(non_binary.sum())} cells are neither 0 nor 255 "
            f"(first at row {row}, col {col}: {int(grey[row, col])})"
        )
    return grey > 127


# --------------------------------------------------------------------------- metadata


def encode_metadata(metadata: Mapping[str, Any], where: str) -> bytes:
    """``metadata.json`` bytes: UTF-8, indented, key order kept; NumPy scalars and arrays
    become JSON numbers and lists.

    Raises:
        FlatLandsDataError: a value is NaN/infinite (not valid JSON) or not serialisable.
    """
    try:
        text = json.dumps(metadata, indent=2, ensure_ascii=False, allow_nan=False,
                          default=json_default)
    except (TypeError, ValueError) as error:  # NaN/infinity, cycles, unknown types
        raise FlatLandsDataError(where, f"metadata cannot be written as JSON: {error}") from error
    return (text + "\n").encode("utf-8")


def decode_metadata(data: bytes, where: str) -> dict[str, Any]:
    """Parse ``metadata.json``.

    Raises:
        FlatLandsDataError: not UTF-8, broken JSON (with line and column), not a JSON
            object, or a section of :data:`METADATA_SECTIONS` that is neither an object nor
            null. A null section is dropped (read as missing).
    """
    try:
        metadata = json.loads(data.decode("utf-8-sig"))
    except UnicodeDecodeError as error:
        raise FlatLandsDataError(where, f"not UTF-8 text ({error.reason} at byte "
                                        f"{error.start})") from error
    except json.JSONDecodeError as error:
        raise FlatLandsDataError(
            where, f"broken JSON: {error.msg} at line {error.lineno} column {error.colno}"
        ) from error
    if not isinstance(metadata, dict):
        raise FlatLandsDataError(where, f"top level must be a JSON object, got "
                                        f"{type(metadata).__name__}")
    for section in METADATA_SECTIONS:
        if section in metadata and metadata[section] is None:
            del metadata[section]
        elif section in metadata and not isinstance(metadata[section], dict):
            raise FlatLandsDataError(
                where, f"section {section!r} must be a JSON object, got "
                f"{type(metadata[section]).__name__}"
            )
    return metadata


def metadata_source(metadata: Mapping[str, Any]) -> str | None:
    """The source named by the metadata (canonical spelling), or ``None``.

    ``scene.dataset``, ``scene.source_dataset`` or ``scene.source``; else a known source
    name among the components of ``provenance.original_path``.
    """
    scene = metadata.get("scene") or {}
    for key in _SOURCE_KEYS:
        value = scene.get(key)
        if value is not None and str(value).strip():
            return canonical_source(value)
    original_path = (metadata.get("provenance") or {}).get("original_path")
    if isinstance(original_path, str):
        for part in PurePosixPath(original_path.replace("\\", "/")).parts:
            if (source := _known_source(part)) is not None:
                return source
    return None


def declared_ood(metadata: Mapping[str, Any]) -> bool | None:
    """What the metadata declares about its source (``provenance.ood``, see
    :data:`OOD_KEY`): True (OOD), False (not OOD), or None when it says nothing."""
    provenance = metadata.get("provenance") if isinstance(metadata, Mapping) else None
    value = provenance.get(OOD_KEY) if isinstance(provenance, Mapping) else None
    return value if isinstance(value, bool) else None


def resolve_ood_sources(declared: Iterable[str], given: Iterable[str] | None,
                        stated: Iterable[str] = ()) -> tuple[str, ...]:
    """The OOD sources of a read: those the data declares OOD plus those ``given``; with
    none given, plus the default (:data:`DEFAULT_OOD_SOURCES`, ScanNet++) for the sources
    the data says nothing about.

    So the FlatLands release (which says nothing) keeps ScanNet++ OOD, a build made with
    ``--ood-source KTH`` has KTH OOD without the flag, and a source a build kept in
    distribution (``provenance.ood: false``) is not made OOD by the default.

    Args:
        declared: sources the data declares OOD (``provenance.ood: true``, or a store's
            ``declared_ood_sources``).
        given: names the caller gives (``--ood-source``); None = none given. An empty
            sequence is "given, none": only the declared sources.
        stated: further sources the data makes a statement about (``provenance.ood:
            false``); the default does not apply to them.

    Returns:
        the given names in their order and spelling, then the others (declared, and with
        none given the default ones the data says nothing about) not among them, in
        canonical spelling, sorted (as a store's manifest lists them).
    """
    chosen = [] if given is None else list(given)
    declared_names = {canonical_source(name) for name in declared}
    others = set(declared_names)
    if given is None:
        stated_names = declared_names | {canonical_source(name) for name in stated}
        others |= {canonical_source(name) for name in DEFAULT_OOD_SOURCES} - stated_names
    return (*chosen, *sorted(others - {canonical_source(name) for name in chosen}))


def map_statistics(
    floor: np.ndarray, valid: np.ndarray, observed_floor: np.ndarray, unobserved: np.ndarray
) -> dict[str, Any]:
    """Cell counts, coverage and r_cond of one observation's bool ``(H, W)`` maps.

    Returns:
        ``{"pixel_counts": {"floor_map", "epistemic_mask", "observed_floor", "unobserved",
        "eval_region"}, "coverage": |V| / (H W), "conditional_signal_ratio": r_cond}``,
        plain Python ints and floats.
    """
    eval_region = np.logical_and(unobserved, valid)
    counts = {
        "floor_map": int(np.count_nonzero(floor)),
        "epistemic_mask": int(np.count_nonzero(valid)),
        "observed_floor": int(np.count_nonzero(observed_floor)),
        "unobserved": int(np.count_nonzero(unobserved)),
        "eval_region": int(np.count_nonzero(eval_region)),
    }
    return {
        "pixel_counts": counts,
        "coverage": counts["epistemic_mask"] / float(np.asarray(valid).size),
        "conditional_signal_ratio": float(r_cond(observed_floor, floor)),
    }


def build_metadata(
    floor: np.ndarray,
    valid: np.ndarray,
    observed_floor: np.ndarray,
    unobserved: np.ndarray,
    *,
    source: str,
    scene_id: str,
    global_id: str,
    heading_deg: float,
    camera_floor_position_m: Sequence[float],
    split: str | None = None,
    original_path: str | None = None,
    original_obs_id: str | None = None,
    scene_area_m2: float | None = None,
    floor_height_m: float | None = None,
    axis_transform: str | None = None,
    crop: Mapping[str, Any] | None = None,
    extra_scene: Mapping[str, Any] | None = None,
    source_path: str | None = None,
    camera_cell: Sequence[int] = CAMERA_CELL,
    hfov_deg: float = HFOV_DEG,
    image_size: Sequence[int] = IMAGE_SIZE,
    metres_per_cell: float = CELL_SIZE_M,
    extra_observation: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """A complete SPEC §6 ``metadata.json`` for maps made by this toolkit.

    Keys the release is known to use keep its names (``scene.dataset``,
    ``scene.scene_id``, ``scene.resolution``, ``observation.camera_px`` as ``[x, y]`` =
    ``[col, row]``, ``observation.rotation_deg``, the ``provenance`` keys); the others are
    this toolkit's. The camera pose is written twice: under the release's names and as
    ``observation.camera_position_m`` (``[x, y]`` metres, world frame) and
    ``observation.heading_deg`` (forward direction, degrees counter-clockwise from +x),
    the keys from which a synthesised observation is regenerated.

    Args:
        floor, valid, observed_floor, unobserved: bool ``(256, 256)`` maps.
        source: source data set (canonicalised, e.g. ``ScanNet``) or a user's own name.
        scene_id: scene identifier within the source.
        global_id: the observation's release-wide id (e.g. ``obs_000123``).
        heading_deg: camera yaw in the scene's world frame, degrees.
        camera_floor_position_m: camera floor position ``(x, y)`` in the world frame, metres.
        split: ``train``/``val``/``test`` recorded as ``provenance.original_split``.
        original_path, original_obs_id: upstream location, when there is one.
        scene_area_m2, floor_height_m, axis_transform: scene facts, when known.
        crop: the ``crop`` section (e.g. original and cropped size, bounds).
        extra_scene: further ``scene`` keys.
        source_path: the file the scene came from (``scene.source_path``).
        camera_cell: ``(row, col)`` of the camera cell on the map (``observation.camera_px``
            is ``[col, row]``, ``observation.camera_cell`` is ``[row, col]``).
        hfov_deg, image_size: the camera's horizontal FOV and ``(width, height)`` pixels,
            which fix ``vfov_deg``.
        metres_per_cell: map cell side (``scene.resolution``).
        extra_observation: further ``observation`` keys.

    Returns:
        dict with sections ``observation``, ``scene``, ``provenance``, ``crop``;
        ``difficulty_score`` is ``None`` when r_cond = 0 (JSON has no infinity).
    """
    stats = map_statistics(floor, valid, observed_floor, unobserved)
    ratio = stats["conditional_signal_ratio"]
    vfov_deg = math.degrees(2.0 * math.atan(math.tan(math.radians(hfov_deg / 2.0))
                                            * image_size[1] / image_size[0]))
    difficulty_score = float(difficulty(ratio)) if ratio > 0 else None
    position = [float(v) for v in camera_floor_position_m]
    row, col = (int(v) for v in camera_cell)
    return {
        "observation": {
            "rotation_deg": float(heading_deg),
            "heading_deg": float(heading_deg),
            "camera_floor_position_m": position,
            "camera_position_m": list(position),
            "camera_px": [col, row],
            "camera_cell": [row, col],
            "hfov_deg": float(hfov_deg),
            "vfov_deg": vfov_deg,
            **stats,
            **dict(extra_observation or {}),
        },
        "scene": {
            "dataset": canonical_source(source),
            "scene_id": str(scene_id),
            "source_path": None if source_path is None else str(source_path),
            "area_m2": None if scene_area_m2 is None else float(scene_area_m2),
            "grid_size": int(np.shape(floor)[0]),
            "resolution": float(metres_per_cell),
            "floor_height_m": None if floor_height_m is None else float(floor_height_m),
            "axis_transform": axis_transform,
            **dict(extra_scene or {}),
        },
        "provenance": {
            "global_id": str(global_id),
            "original_path": original_path,
            "original_obs_id": original_obs_id,
            "original_split": split,
            "quality_category": str(upstream_tier(ratio)).upper(),
            "difficulty_score": difficulty_score,
            "original_conditional_signal_ratio": ratio,
            "original_completion_ratio": 1.0 - ratio,
        },
        "crop": dict(crop or {}),
    }


# --------------------------------------------------------------------------- reader


@dataclass(frozen=True)
class ReleaseEntry:
    """One observation folder found in a release (nothing of it read yet).

    Attributes:
        obs_id: the observation id (see the module doc for how it is chosen).
        location: the folder's path inside the release, POSIX style (``""`` = the root).
        folder_split: split taken from the folders above it, ``None`` when there is none.
        folder_source: a known source name among the folders above it, or ``None``.
        files: which of :data:`OBSERVATION_FILES` the folder holds.
    """

    obs_id: str
    location: str
    folder_split: str | None
    folder_source: str | None
    files: frozenset[str]


def _is_observation_folder(name: str, files: Iterable[str]) -> bool:
    return name.startswith(FOLDER_PREFIX) or any(f in MAP_FILES.values() for f in files)


def _hidden(part: str) -> bool:
    return part.startswith(".") or part == "__MACOSX"


def _entries_from_folders(
    folders: Mapping[str, frozenset[str]], root_name: str
) -> tuple[ReleaseEntry, ...]:
    """Build entries from ``{relative folder: files}`` (relative folders POSIX, ``""`` root)."""
    found: list[tuple[str, str, list[str], frozenset[str]]] = []
    for location in sorted(folders):
        parts = location.split("/") if location else []
        name = parts[-1] if parts else root_name
        if not _is_observation_folder(name, folders[location]):
            continue
        base_id = name[len(FOLDER_PREFIX):] if name.startswith(FOLDER_PREFIX) else name
        above = [root_name, *parts[:-1]] if parts else []
        found.append((base_id or name, location, above, folders[location]))
    counts = Counter(base_id for base_id, _, _, _ in found)
    entries = []
    for base_id, location, above, files in found:
        split = next((s for p in reversed(above) if (s := canonical_split(p))), None)
        source = next((s for p in reversed(above) if (s := _known_source(p))), None)
        obs_id = base_id if counts[base_id] == 1 else location.replace("/", "__")
        entries.append(ReleaseEntry(obs_id, location, split, source, files))
    return tuple(entries)


@contextmanager
def _gc_paused() -> Iterator[None]:
    """Pause the cyclic garbage collector: indexing allocates millions of acyclic objects,
    and collections triggered by them make discovery grow faster than linearly."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


class Release:
    """A FlatLands release: an unpacked folder or the zip archive, read lazily.

    ``len(release)``, ``release[i]`` (an :class:`Observation`, checked) and iteration
    work as for a sequence; :meth:`iter_observations` adds ``skip_invalid`` and threads.
    The archive is opened once per process, so a release may be handed to DataLoader
    workers.

    Args:
        path: the release folder, a folder inside it, or the ``.zip`` archive.
        ood_sources: sources marked ``ood=True`` (canonical spelling is applied).
        grid_size: required map side in cells.
        split_from: ``"folder"`` (SPEC §6: split folder, else ``provenance.original_split``)
            or ``"provenance"`` (the reverse order).

    Raises:
        FlatLandsDataError: ``path`` does not exist, or is a file that is not a zip archive.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        ood_sources: Iterable[str] = DEFAULT_OOD_SOURCES,
        grid_size: int = GRID_SIZE,
        split_from: Literal["folder", "provenance"] = "folder",
    ) -> None:
        self.path = Path(path)
        self.ood_sources = frozenset(canonical_source(s) for s in ood_sources)
        self.grid_size = int(grid_size)
        if split_from not in ("folder", "provenance"):
            raise ValueError(f"split_from must be 'folder' or 'provenance', got {split_from!r}")
        self.split_from = split_from
        self._archive: zipfile.ZipFile | None = None
        self._archive_pid: int | None = None
        self._members: dict[str, str] = {}
        if self.path.is_dir():
            self.is_archive = False
            with _gc_paused():
                self.entries = _entries_from_folders(self._scan_folder(),
                                                     self.path.resolve().name)
        elif self.path.is_file():
            if not zipfile.is_zipfile(self.path):
                raise FlatLandsDataError(self.path, "not a folder or a zip archive")
            self.is_archive = True
            with _gc_paused():
                self.entries = _entries_from_folders(self._scan_archive(), self.path.stem)
        else:
            raise FlatLandsDataError(self.path, "no such folder or zip archive")

    # -- discovery

    def _scan_folder(self) -> dict[str, frozenset[str]]:
        folders: dict[str, frozenset[str]] = {}
        for current, subfolders, files in os.walk(self.path):
            subfolders[:] = sorted(d for d in subfolders if not _hidden(d))
            present = frozenset(f for f in files if f in OBSERVATION_FILES)
            if present:
                relative = Path(current).relative_to(self.path).as_posix()
                folders["" if relative == "." else relative] = present
        return folders

    def _scan_archive(self) -> dict[str, frozenset[str]]:
        # Plain string work: the real archive has 1.35 million members.
        grouped: dict[str, set[str]] = {}
        for member in self._zip().namelist():
            parent, _, file_name = member.rpartition("/")
            if file_name not in OBSERVATION_FILES or member.startswith("/"):
                continue
            parts = [p for p in parent.split("/") if p not in ("", ".")]
            if ".." in parts or any(_hidden(p) for p in parts):
                continue
            location = "/".join(parts)
            grouped.setdefault(location, set()).add(file_name)
            relative = f"{location}/{file_name}" if location else file_name
            if relative != member:  # only odd spellings ("./a", "a//b") need remembering
                self._members[relative] = member
        shared: dict[frozenset[str], frozenset[str]] = {}  # one set object per distinct set
        return {location: shared.setdefault(frozenset(files), frozenset(files))
                for location, files in grouped.items()}

    def _zip(self) -> zipfile.ZipFile:
        # A zip handle shared across fork()ed workers would interleave seeks: reopen per process.
        if self._archive is None or self._archive_pid != os.getpid():
            self._archive = zipfile.ZipFile(self.path)
            self._archive_pid = os.getpid()
        return self._archive

    def close(self) -> None:
        """Close the archive handle (a later read reopens it)."""
        if self._archive is not None and self._archive_pid == os.getpid():
            self._archive.close()
        self._archive = None
        self._archive_pid = None

    def __enter__(self) -> Release:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_archive"], state["_archive_pid"] = None, None
        return state

    # -- locations

    def where(self, entry: ReleaseEntry, file_name: str | None = None) -> str:
        """Printable location of an observation folder or one of its files."""
        relative = "/".join(p for p in (entry.location, file_name) if p)
        if self.is_archive:
            return f"{self.path}!/{relative}"
        return str(self.path / relative) if relative else str(self.path)

    def _read_bytes(self, entry: ReleaseEntry, file_name: str) -> bytes:
        where = self.where(entry, file_name)
        if file_name not in entry.files:
            raise FlatLandsDataError(where, f"missing {file_name}")
        try:
            if self.is_archive:
                relative = f"{entry.location}/{file_name}" if entry.location else file_name
                return self._zip().read(self._members.get(relative, relative))
            return (self.path / entry.location / file_name).read_bytes()
        except (OSError, zipfile.BadZipFile, zlib.error, EOFError, KeyError) as error:
            # zlib.error: a damaged deflated member of an archive whose directory is intact
            raise FlatLandsDataError(where, f"cannot read the file ({error})") from error

    # -- reading

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, index: int) -> Observation:
        return self.read(self.entries[index])

    def __iter__(self) -> Iterator[Observation]:
        return self.iter_observations()

    def read(self, entry: ReleaseEntry | int) -> Observation:
        """Read and check one observation.

        Raises:
            FlatLandsDataError: a missing, unreadable, wrong-size or non-binary PNG, missing
                or broken ``metadata.json``, an unknown ``provenance.original_split``
                (``where`` is the file); :class:`InvariantError` when the maps break an
                SPEC §2 invariant (``where`` is the folder).
        """
        if isinstance(entry, int):
            entry = self.entries[entry]
        metadata = decode_metadata(self._read_bytes(entry, METADATA_FILE),
                                   self.where(entry, METADATA_FILE))
        maps = {name: decode_map(self._read_bytes(entry, MAP_FILES[name]),
                                 self.where(entry, MAP_FILES[name]), self.grid_size)
                for name in MAP_NAMES}
        check_invariants(**maps, name=self.where(entry))
        source = metadata_source(metadata) or entry.folder_source or "unknown"
        return Observation(
            obs_id=entry.obs_id, metadata=metadata, split=self.split_of(entry, metadata),
            source=source, ood=source in self.ood_sources, **maps,
        )

    def split_of(self, entry: ReleaseEntry, metadata: Mapping[str, Any]) -> str | None:
        """The split of ``entry`` given its metadata (folder or provenance, per ``split_from``)."""
        if self.split_from == "folder" and entry.folder_split is not None:
            return entry.folder_split
        original = (metadata.get("provenance") or {}).get("original_split")
        if original is None:
            return entry.folder_split
        split = canonical_split(original)
        if split is None:  # only an error where this value decides the split
            raise FlatLandsDataError(
                self.where(entry, METADATA_FILE),
                f"provenance.original_split {original!r} is not train, val, validation or test",
            )
        return split

    def iter_observations(
        self,
        *,
        skip_invalid: bool = False,
        errors: list[FlatLandsDataError] | None = None,
        entries: Sequence[ReleaseEntry] | None = None,
        workers: int = 1,
    ) -> Iterator[Observation]:
        """Yield the observations in :attr:`entries` order.

        Args:
            skip_invalid: keep going past a bad observation; its error is appended to
                ``errors`` (when given) instead of raised.
            errors: list that collects the skipped errors.
            entries: a subset of :attr:`entries` to read (default: all).
            workers: threads reading ahead (at most ``4 * workers`` observations in flight).
                Only worth it for large maps: PNG decoding releases the GIL, the rest of a
                read does not. Measured on 2 cores: 1024 x 1024 maps decode 1.9x faster
                with 2 threads, while whole 256 x 256 reads got slower (0.9 -> 1.4 ms).

        Raises:
            FlatLandsDataError: the first bad observation, unless ``skip_invalid``.
        """
        chosen = self.entries if entries is None else tuple(entries)

        def attempt(entry: ReleaseEntry) -> Observation | FlatLandsDataError:
            try:
                return self.read(entry)
            except FlatLandsDataError as error:
                return error

        for result in _ordered_map(attempt, chosen, workers):
            if isinstance(result, FlatLandsDataError):
                if not skip_invalid:
                    raise result
                if errors is not None:
                    errors.append(result)
                continue
            yield result


def _ordered_map(function: Callable[[Any], Any], items: Sequence[Any],
                 workers: int) -> Iterator[Any]:
    """``map(function, items)`` in order, with up to ``4 * workers`` calls running ahead."""
    if workers <= 1:
        yield from map(function, items)
        return
    window = 4 * workers
    with ThreadPoolExecutor(max_workers=workers) as pool:
        pending: deque[Future[Any]] = deque(pool.submit(function, i) for i in items[:window])
        for position in range(window, len(items) + window):
            result = pending.popleft().result()
            if position < len(items):
                pending.append(pool.submit(function, items[position]))
            yield result


@dataclass
class ReleaseContents:
    """What :func:`read_release` found: the valid observations and the skipped errors."""

    observations: list[Observation] = field(default_factory=list)
    errors: list[FlatLandsDataError] = field(default_factory=list)


def read_release(
    path: str | os.PathLike[str],
    *,
    skip_invalid: bool = False,
    ood_sources: Iterable[str] = DEFAULT_OOD_SOURCES,
    splits: Iterable[str] | None = None,
    grid_size: int = GRID_SIZE,
    split_from: Literal["folder", "provenance"] = "folder",
    workers: int = 1,
) -> ReleaseContents:
    """Read a whole (small) release into memory; see :class:`Release` for large ones.

    Args:
        path: release folder or zip archive.
        skip_invalid: collect bad observations in ``errors`` instead of raising.
        ood_sources, grid_size, split_from: as for :class:`Release`.
        splits: keep only these splits (names as :func:`canonical_split` accepts).
        workers: reading threads (see :meth:`Release.iter_observations`).
    """
    wanted = None if splits is None else {canonical_split(s) or s for s in splits}
    contents = ReleaseContents()
    with Release(path, ood_sources=ood_sources, grid_size=grid_size,
                 split_from=split_from) as release:
        for observation in release.iter_observations(
            skip_invalid=skip_invalid, errors=contents.errors, workers=workers
        ):
            if wanted is None or observation.split in wanted:
                contents.observations.append(observation)
    return contents


# --------------------------------------------------------------------------- writer


def _metadata_to_write(observation: Observation, split_folder: bool) -> dict[str, Any]:
    """The metadata written for ``observation``, made to agree with its fields.

    A source the metadata does not name is added as ``scene.dataset``; a source or a
    split that the metadata contradicts (or, without split folders, cannot carry) is an
    error, so that reading back gives the same ``source`` and ``split``.
    """
    where = observation.obs_id
    metadata = dict(observation.metadata)
    for section in METADATA_SECTIONS:
        if section in metadata and not isinstance(metadata[section], dict | type(None)):
            raise FlatLandsDataError(where, f"metadata section {section!r} must be a dict")
    named = metadata_source(metadata)
    source = canonical_source(observation.source)
    if named is None and source != "unknown":
        metadata["scene"] = {**(metadata.get("scene") or {}), "dataset": source}
    elif named is not None and named != source:
        raise FlatLandsDataError(
            where, f"source {observation.source!r} disagrees with the metadata's {named!r}"
        )
    if observation.split is not None and observation.split not in SPLITS:
        raise FlatLandsDataError(where, f"split {observation.split!r} is not one of {SPLITS}")
    original = (metadata.get("provenance") or {}).get("original_split")
    if not split_folder and observation.split is not None:
        if canonical_split(original) != observation.split:
            raise FlatLandsDataError(
                where, f"split {observation.split!r} cannot be stored without split folders: "
                f"provenance.original_split is {original!r}"
            )
    return metadata


def _observation_files(observation: Observation, grid_size: int,
                       split_folder: bool) -> dict[str, bytes]:
    for name in MAP_NAMES:
        values = getattr(observation, name)
        if np.shape(values) != (grid_size, grid_size):
            raise FlatLandsDataError(
                observation.obs_id,
                f"map {name} has shape {np.shape(values)}, expected ({grid_size}, {grid_size})",
            )
    observation.check()
    files = {MAP_FILES[name]: encode_map(getattr(observation, name)) for name in MAP_NAMES}
    files[METADATA_FILE] = encode_metadata(_metadata_to_write(observation, split_folder),
                                           observation.obs_id)
    return files


def write_observation(
    observation: Observation,
    root: str | os.PathLike[str],
    *,
    split_folder: bool = True,
    overwrite: bool = False,
    grid_size: int = GRID_SIZE,
) -> Path:
    """Write one observation as ``root/<split folder>/obs_<id>/`` and return that folder.

    Invariants are checked and everything is encoded before anything touches the disk;
    the files go to a hidden temporary folder that is renamed into place, so a failure
    leaves no partial folder.

    Args:
        observation: a valid observation with bool ``(grid_size, grid_size)`` maps.
        root: release folder (created when missing).
        split_folder: put the observation under its split folder (:data:`SPLIT_FOLDERS`);
            without one its split must be recorded as ``provenance.original_split``.
        overwrite: replace an existing folder of the same observation.
        grid_size: required map side.

    Raises:
        FlatLandsDataError: invalid maps or metadata, an unsafe id, or the folder exists
            and ``overwrite`` is false.
    """
    files = _observation_files(observation, grid_size, split_folder)
    parent = Path(root)
    if split_folder and observation.split is not None:
        parent = parent / SPLIT_FOLDERS[observation.split]
    target = parent / folder_name(observation.obs_id)
    if target.exists() and not overwrite:
        raise FlatLandsDataError(target, "already exists (pass overwrite=True to replace it)")
    with folder_writer(target) as staging:
        for file_name, data in files.items():
            (staging / file_name).write_bytes(data)
    return target


def write_release(
    observations: Iterable[Observation],
    out: str | os.PathLike[str],
    *,
    split_folders: bool = True,
    overwrite: bool = False,
    grid_size: int = GRID_SIZE,
) -> dict[str | None, int]:
    """Write a whole release to the folder ``out``, all or nothing.

    Everything is written into a hidden temporary folder beside ``out`` and renamed to
    ``out`` at the end; on any error the temporary folder is removed and ``out`` is left
    as it was.

    Args:
        observations: valid observations with unique ids.
        out: the release folder; it must not exist (or be empty) unless ``overwrite``.
        split_folders, grid_size: as for :func:`write_observation`.
        overwrite: replace an existing ``out``.

    Returns:
        number of observations written per split (``None`` = no split).

    Raises:
        FlatLandsDataError: as :func:`write_observation`, a repeated id, or ``out`` exists.
    """
    target = Path(out)
    if target.exists() and not overwrite and (not target.is_dir() or any(target.iterdir())):
        raise FlatLandsDataError(target, "already exists and is not empty "
                                         "(pass overwrite=True to replace it)")
    counts: dict[str | None, int] = {}
    seen: set[str] = set()
    with folder_writer(target) as staging:
        for observation in observations:
            if observation.obs_id in seen:
                raise FlatLandsDataError(observation.obs_id, "observation id written twice")
            seen.add(observation.obs_id)
            write_observation(observation, staging, split_folder=split_folders,
                              grid_size=grid_size)
            counts[observation.split] = counts.get(observation.split, 0) + 1
    return counts


__all__ = [
    "DEFAULT_OOD_SOURCES",
    "MAP_FILES",
    "METADATA_FILE",
    "OOD_KEY",
    "SOURCES",
    "SPLITS",
    "SPLIT_FOLDERS",
    "Release",
    "ReleaseContents",
    "ReleaseEntry",
    "build_metadata",
    "canonical_source",
    "canonical_split",
    "declared_ood",
    "decode_map",
    "decode_metadata",
    "encode_map",
    "encode_metadata",
    "folder_name",
    "map_statistics",
    "metadata_source",
    "read_release",
    "resolve_ood_sources",
    "write_observation",
    "write_release",
]
