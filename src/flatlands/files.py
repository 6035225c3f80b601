"""Writing result files, one implementation each: atomic files and folders, NaN-safe JSON,
CSV text and the ``mean ± std`` table cell.

Atomic files are written to a hidden temporary sibling, flushed and fsynced, then moved into
place with ``os.replace``: a crash or kill mid-write leaves the old file or none, never a
partial one.

Atomic folders (:func:`folder_writer`, :func:`write_folder_atomic`) are written under a
hidden sibling ``.NAME.partial-<hex>``; every file in it is fsynced before the rename that
makes it visible. An existing ``NAME`` is first renamed aside to ``.NAME.retired-<hex>``, the
new folder renamed into place and the retired one removed; if that second rename fails, the
retired copy is put back. A kill between the two renames leaves only the retired copy, which
:func:`recover_folder` restores (and it removes stale ``.partial-`` folders).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import tempfile
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path, PurePath
from typing import IO, Any

import numpy as np

from flatlands.errors import FlatLandsDataError

PARTIAL_TAG = "partial"
"""Staging folders are ``.NAME.partial-<hex>`` beside their target."""

RETIRED_TAG = "retired"
"""A replaced folder waits as ``.NAME.retired-<hex>`` until the new one is in place."""

MISSING_CELL = "–"
"""A table cell whose value is not finite."""


# --------------------------------------------------------------------------- files


def _current_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


FILE_MODE = 0o666 & ~_current_umask()
"""Permissions of a written file: what ``open()`` gives under the process's umask (read at
import), not ``tempfile.mkstemp``'s private 0600."""


def temporary_file(folder: str | Path, prefix: str, suffix: str = ".tmp") -> tuple[int, Path]:
    """A new temporary file in ``folder`` for an atomic write: ``(descriptor, path)``, with
    the permissions of an ordinary file (:data:`FILE_MODE`), so that what is moved into place
    is as readable as a file written directly."""
    handle, name = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=folder)
    os.fchmod(handle, FILE_MODE)
    return handle, Path(name)


def atomic_write(path: str | Path, write: Callable[[IO[bytes]], None]) -> Path:
    """Call ``write(handle)`` on a temporary file beside ``path``, then move it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = temporary_file(path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(handle, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda stream: stream.write(data))


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, value: Any) -> Path:
    """Write ``value`` as indented JSON (:func:`json_text`) to ``path`` atomically."""
    return atomic_write_text(path, json_text(value))



def read_json(path: str | Path, fix: str = "") -> Any:
    """The JSON value of ``path`` (UTF-8).

    Args:
        path: the file.
        fix: what the user can do about a damaged file, appended to the message (e.g.
            "remove it or use another --out").

    Raises:
        FlatLandsDataError: naming ``path`` when it is missing, not UTF-8 or not JSON.
    """
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as error:
        raise FlatLandsDataError(path, "missing") from error
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        rule = f"not readable JSON ({error})" + (f": {fix}" if fix else "")
        raise FlatLandsDataError(path, rule) from error

def temporary_files(folder: str | Path) -> list[Path]:
    """The temporary files :func:`atomic_write` leaves in ``folder`` when it is killed."""
    folder = Path(folder)
    return sorted(folder.glob(".*.tmp")) if folder.is_dir() else []


def remove_temporary_files(folder: str | Path) -> int:
    """Delete the stale temporary files of killed atomic writes in ``folder``; their count."""
    stale = temporary_files(folder)
    for path in stale:
        path.unlink(missing_ok=True)
    return len(stale)


# --------------------------------------------------------------------------- folders


def _sibling(target: Path, tag: str) -> Path:
    return target.parent / f".{target.name}.{tag}-{uuid.uuid4().hex[:12]}"


def partial_folders(target: str | Path) -> list[Path]:
    """Staging folders of ``target`` left by killed writers."""
    target = Path(target)
    return sorted(target.parent.glob(f".{target.name}.{PARTIAL_TAG}-*"))


def _settle_tree(folder: Path) -> None:
    """fsync every file under ``folder`` and give it :data:`FILE_MODE` (a writer such as
    safetensors' ``save_file`` may leave a private 0600 file)."""
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            with open(path, "rb") as stream:
                os.fchmod(stream.fileno(), FILE_MODE)
                os.fsync(stream.fileno())


def commit_folder(staging: Path, target: Path) -> Path:
    """Make the finished folder ``staging`` visible as ``target`` (module doc): its files
    are fsynced and readable as plain files, an existing ``target`` is retired, and put
    back if the rename fails."""
    _settle_tree(staging)
    if not target.exists():
        os.replace(staging, target)
        return target
    retired = _sibling(target, RETIRED_TAG)
    os.replace(target, retired)
    try:
        os.replace(staging, target)
    except BaseException:
        os.replace(retired, target)
        raise
    shutil.rmtree(retired, ignore_errors=True)
    return target


def check_replaceable(target: str | Path, marker: str, what: str,
                      overwrite: bool = True) -> None:
    """Refuse to (re)place the output folder ``target`` where that would lose a user's
    files: the current folder or one holding it, a path that is a file, an existing folder
    without ``overwrite``, or a non-empty folder that holds no ``marker`` (the file every
    ``what`` output has, e.g. ``summary.json``).

    Raises:
        FlatLandsDataError: naming ``target`` and the rule.
    """
    target = Path(target)
    here = Path.cwd().resolve()
    if str(target) in ("", ".") or target.resolve() in (here, *here.parents):
        raise FlatLandsDataError(target, "is the current folder or holds it; give a new "
                                 "output folder")
    above = next((parent for parent in target.parents if parent.is_file()), None)
    if above is not None:
        raise FlatLandsDataError(target, f"{above} is a file, not a folder")
    if not target.exists():
        return
    if not target.is_dir():
        raise FlatLandsDataError(target, "exists and is not a folder")
    if any(target.iterdir()) and not (target / marker).is_file():
        raise FlatLandsDataError(target, f"holds files that are not a {what} output (no "
                                 f"{marker}); not replacing it")
    if not overwrite:
        raise FlatLandsDataError(target, "output folder already exists (use --overwrite to "
                                 "replace it)")


@contextmanager
def folder_writer(target: str | Path) -> Iterator[Path]:
    """Context manager: yields an empty staging folder beside ``target``; on a normal exit
    it becomes ``target`` (:func:`commit_folder`), on an exception it is removed.

    Example::

        with folder_writer(out) as staging:
            (staging / "a.txt").write_text("...")
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = _sibling(target, PARTIAL_TAG)
    staging.mkdir()
    try:
        yield staging
        commit_folder(staging, target)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)


def write_folder_atomic(target: str | Path, files: Mapping[str, Callable[[Path], Any]]) -> Path:
    """Write a folder of files atomically.

    Args:
        target: the folder to (re)place.
        files: file name -> writer, a callable taking the file's path (it writes the file).

    Returns:
        ``target``.
    """
    target = Path(target)
    with folder_writer(target) as staging:
        for name, write in files.items():
            write(staging / name)
    return target


def recover_folder(target: str | Path) -> None:
    """If ``target`` is missing but a retired complete copy is beside it (a kill between the
    two renames of :func:`commit_folder`), rename it back. Remove stale staging copies."""
    target = Path(target)
    if not target.parent.is_dir():
        return
    retired = sorted(target.parent.glob(f".{target.name}.{RETIRED_TAG}-*"))
    if not target.exists() and retired:
        retired[-1].rename(target)
        retired = retired[:-1]
    for stale in [*retired, *partial_folders(target)]:
        shutil.rmtree(stale, ignore_errors=True)


# --------------------------------------------------------------------------- JSON


def json_default(value: Any) -> Any:
    """``json.dumps`` fallback: NumPy scalars and arrays, paths and mappings."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, os.PathLike | PurePath):
        return os.fspath(value)
    if isinstance(value, Mapping):
        return dict(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def json_text(value: Any, *, allow_nan: bool = True) -> str:
    """Indented JSON of ``value`` ending in a newline (NumPy values and paths converted)."""
    return json.dumps(value, indent=2, allow_nan=allow_nan, default=json_default) + "\n"


def nan_to_none(value: Any) -> Any:
    """``value`` with every NaN float (in dicts, lists and tuples) replaced by ``None``, so
    it is strict JSON; tuples become lists."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {key: nan_to_none(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [nan_to_none(item) for item in value]
    return value


def none_to_nan(value: Any) -> Any:
    """Inverse of :func:`nan_to_none`: every ``None`` becomes NaN."""
    if value is None:
        return float("nan")
    if isinstance(value, dict):
        return {key: none_to_nan(item) for key, item in value.items()}
    if isinstance(value, list):
        return [none_to_nan(item) for item in value]
    return value


# --------------------------------------------------------------------------- CSV


def csv_value(value: Any) -> str:
    """One CSV cell: floats in full precision (``repr``), NaN as empty, others ``str``."""
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


def csv_text(columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> str:
    """CSV text with a header of ``columns`` and one line per row (``\\n`` line ends)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([csv_value(row[column]) for column in columns])
    return buffer.getvalue()


# --------------------------------------------------------------------------- table cells


def format_stat(stat: Sequence[float] | float, digits: int = 3, spread: bool = True) -> str:
    """A ``[mean, std]`` pair (or a bare mean) as a Markdown cell.

    ``"0.812 ± 0.034"``; only the mean when ``spread`` is False or the std is not finite;
    :data:`MISSING_CELL` when the mean is not finite.
    """
    if isinstance(stat, Sequence) and not isinstance(stat, str):
        mean = float(stat[0])
        deviation = float(stat[1]) if len(stat) > 1 else float("nan")
    else:
        mean, deviation = float(stat), float("nan")
    if not math.isfinite(mean):
        return MISSING_CELL
    if spread and math.isfinite(deviation):
        return f"{mean:.{digits}f} ± {deviation:.{digits}f}"
    return f"{mean:.{digits}f}"
