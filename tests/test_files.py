"""The shared writers: atomic files and folders, NaN-safe JSON, CSV text, table cells."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from flatlands import files
from flatlands.files import (
    atomic_write_json,
    csv_text,
    folder_writer,
    format_stat,
    nan_to_none,
    none_to_nan,
    recover_folder,
    remove_temporary_files,
    write_folder_atomic,
)


def test_atomic_json_converts_numpy_and_paths(tmp_path: Path) -> None:
    path = atomic_write_json(tmp_path / "a.json",
                             {"n": np.int64(3), "x": np.float32(0.5), "b": np.bool_(True),
                              "m": np.arange(3), "p": Path("x/y")})
    assert json.loads(path.read_text()) == {"n": 3, "x": 0.5, "b": True, "m": [0, 1, 2],
                                            "p": "x/y"}
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left


def test_atomic_files_are_as_readable_as_plain_ones(tmp_path: Path) -> None:
    """An atomic write ends with a plain ``open()``'s permissions, not mkstemp's 0600."""
    (tmp_path / "plain.txt").write_text("x")
    expected = (tmp_path / "plain.txt").stat().st_mode & 0o777
    written = files.atomic_write_text(tmp_path / "atomic.txt", "x")
    assert written.stat().st_mode & 0o777 == expected == files.FILE_MODE


def test_an_atomic_folders_files_are_as_readable_as_plain_ones(tmp_path: Path) -> None:
    """A writer that leaves a private file (as safetensors' save_file does) is evened out."""
    def private(path: Path) -> None:
        path.write_text("x")
        path.chmod(0o600)

    folder = write_folder_atomic(tmp_path / "folder", {"a.bin": private})
    assert (folder / "a.bin").stat().st_mode & 0o777 == files.FILE_MODE


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "a.txt"
    path.write_text("old")

    def broken(stream) -> None:
        stream.write(b"new, half")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        files.atomic_write(path, broken)
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_stale_temporary_files_are_removed(tmp_path: Path) -> None:
    (tmp_path / ".part_0.json.abc123.tmp").write_text("half")
    (tmp_path / "part_1.json").write_text("{}")
    assert remove_temporary_files(tmp_path) == 1
    assert [p.name for p in tmp_path.iterdir()] == ["part_1.json"]


def test_folder_writer_replaces_a_folder_whole(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with folder_writer(target) as staging:
        assert staging.parent == tmp_path and staging.name.startswith(".out.partial-")
        (staging / "new.txt").write_text("new")
        assert (target / "old.txt").exists()  # nothing visible before the end
    assert sorted(p.name for p in target.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_failed_folder_write_keeps_the_old_folder(tmp_path: Path) -> None:
    target = tmp_path / "out"
    write_folder_atomic(target, {"a.txt": lambda path: path.write_text("1")})

    def broken(path: Path) -> None:
        path.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError):
        write_folder_atomic(target, {"a.txt": lambda path: path.write_text("2"), "b": broken})
    assert (target / "a.txt").read_text() == "1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_failed_rename_puts_the_retired_folder_back(tmp_path: Path, monkeypatch) -> None:
    target = tmp_path / "out"
    write_folder_atomic(target, {"a.txt": lambda path: path.write_text("1")})
    real_replace = files.os.replace
    calls = []

    def replace(source, destination) -> None:
        calls.append((Path(source).name, Path(destination).name))
        if len(calls) == 2:  # the staging -> target rename
            raise OSError("interrupted")
        real_replace(source, destination)

    monkeypatch.setattr(files.os, "replace", replace)
    with pytest.raises(OSError):
        write_folder_atomic(target, {"a.txt": lambda path: path.write_text("2")})
    assert (target / "a.txt").read_text() == "1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_recover_folder_restores_a_retired_copy_and_drops_stale_staging(tmp_path: Path) -> None:
    (tmp_path / ".out.retired-0123456789ab").mkdir()
    (tmp_path / ".out.retired-0123456789ab" / "a.txt").write_text("1")
    (tmp_path / ".out.partial-ba9876543210").mkdir()
    recover_folder(tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert (tmp_path / "out" / "a.txt").read_text() == "1"


def test_nan_round_trip_through_strict_json() -> None:
    value = {"a": [1.0, float("nan")], "b": {"c": float("nan")}, "d": (2, float("nan"))}
    strict = json.dumps(nan_to_none(value), allow_nan=False)
    back = none_to_nan(json.loads(strict))
    assert back["a"][0] == 1.0 and math.isnan(back["a"][1]) and math.isnan(back["b"]["c"])
    assert back["d"][0] == 2 and math.isnan(back["d"][1])


def test_csv_text_round_trips_floats_exactly_and_nan_as_empty() -> None:
    rows = [{"id": "a", "x": 0.1 + 0.2, "n": 3}, {"id": "b,c", "x": float("nan"), "n": 4}]
    read = list(csv.DictReader(io.StringIO(csv_text(["id", "x", "n"], rows))))
    assert float(read[0]["x"]) == 0.1 + 0.2  # repr: every digit kept
    assert read[1] == {"id": "b,c", "x": "", "n": "4"}  # quoted comma, NaN empty


@pytest.mark.parametrize(("stat", "options", "cell"), [
    ([0.81234, 0.0344], {}, "0.812 ± 0.034"),
    ([0.81234, 0.0344], {"spread": False}, "0.812"),
    ([0.81234, float("nan")], {}, "0.812"),
    ([float("nan"), 0.1], {}, "–"),
    (0.5, {"digits": 2}, "0.50"),
    ([1.0, 0.25], {"digits": 1}, "1.0 ± 0.2"),
])
def test_format_stat(stat, options, cell) -> None:
    assert format_stat(stat, **options) == cell
