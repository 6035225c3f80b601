"""What a build will do: the list of scenes, their split, and which shard makes each.

A build is planned before any scene is loaded: every scene source is enumerated cheaply
(file names, or indices for the procedural generator) into :class:`SceneSpec` items. Each
spec belongs to a *group* — the unit that is never split across train/val/test (a file;
for ZInD a house, whose floors are several scenes). Groups are assigned 80/10/10 per
source (stratified), by a seeded hash order, so the split does not depend on the order
in which files are listed, on ``--workers`` or on ``--shard``. OOD sources go wholly to
test.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from flatlands.errors import FlatLandsDataError

SOURCE_KINDS: tuple[str, ...] = ("procedural", "mesh", "pointcloud", "zind", "rosmap")
"""Values of ``flatlands build --from``."""

DEFAULT_SOURCE_NAMES: dict[str, str] = {
    "procedural": "Procedural", "mesh": "Mesh", "pointcloud": "PointCloud", "zind": "ZInD",
    "rosmap": "ROSMap",
}
"""Source data set name recorded per kind unless ``--source-name`` is given."""

_MESH_SUFFIXES = (".ply", ".obj")
_UNSAFE = re.compile(r"[^A-Za-z0-9_.+\-]+")


def safe_id(text: str) -> str:
    """A file-name-safe id: runs of other characters become ``-``."""
    return _UNSAFE.sub("-", text).strip("-") or "scene"


@dataclass(frozen=True)
class SceneSpec:
    """One scene to build (nothing loaded yet).

    Attributes:
        kind: the ``--from`` value.
        key: unique, file-name-safe name of this spec (a scene, or a ZInD house whose
            floors all come from one file).
        group: the split unit (``key`` except where several specs share a building).
        source: source data set name.
        path: input file (``None`` for procedural scenes).
        index: procedural scene index (``None`` for files).
    """

    kind: str
    key: str
    group: str
    source: str
    path: str | None = None
    index: int | None = None


def enumerate_scenes(kind: str, path: str | Path | None, *, scenes: int = 0, seed: int = 0,
                     source: str | None = None) -> list[SceneSpec]:
    """The scene specs of one source, sorted by key.

    Args:
        kind: one of :data:`SOURCE_KINDS`.
        path: input file or folder (searched recursively); unused for procedural.
        scenes: number of procedural scenes.
        seed: procedural generator seed (part of the scene keys).
        source: source data set name (default: :data:`DEFAULT_SOURCE_NAMES`).

    Raises:
        FlatLandsDataError: unknown kind, missing path, or no input file found.
    """
    if kind not in SOURCE_KINDS:
        raise FlatLandsDataError(kind, f"unknown source kind; choose one of {SOURCE_KINDS}")
    source = source or DEFAULT_SOURCE_NAMES[kind]
    if kind == "procedural":
        if scenes < 1:
            raise FlatLandsDataError("--scenes", "procedural builds need --scenes N >= 1")
        return [SceneSpec(kind, f"proc_{seed}_{i:06d}", f"proc_{seed}_{i:06d}", source, index=i)
                for i in range(scenes)]
    if path is None:
        raise FlatLandsDataError(f"--from {kind}", "needs an input PATH")
    root = Path(path)
    if not root.exists():
        raise FlatLandsDataError(root, "no such file or folder")
    files = _input_files(kind, root)
    if not files:
        raise FlatLandsDataError(root, f"no {kind} input files found")
    specs = []
    for file in files:
        relative = file.relative_to(root) if root.is_dir() else Path(file.name)
        stem = relative.parent / relative.stem if kind != "zind" else relative.parent
        key = safe_id(str(stem).replace("/", "__")) if str(stem) != "." else safe_id(file.stem)
        specs.append(SceneSpec(kind, key, key, source, path=str(file)))
    keys = [spec.key for spec in specs]
    if len(set(keys)) != len(keys):
        duplicated = sorted({k for k in keys if keys.count(k) > 1})
        raise FlatLandsDataError(root, f"two inputs map to the same scene id: {duplicated[:3]}")
    return sorted(specs, key=lambda spec: spec.key)


def _input_files(kind: str, root: Path) -> list[Path]:
    if root.is_file():
        return [root]
    if kind in ("mesh", "pointcloud"):
        return sorted(p for p in root.rglob("*") if p.suffix.lower() in _MESH_SUFFIXES
                      and not any(part.startswith(".") for part in p.parts))
    if kind == "zind":
        return sorted(root.rglob("zind_data.json"))
    return sorted(p for p in root.rglob("*.yaml") if not p.name.startswith("."))


def _order(seed: int, group: str) -> str:
    return hashlib.blake2b(f"{seed}:{group}".encode(), digest_size=8).hexdigest()


def assign_splits(specs: Sequence[SceneSpec], *, seed: int = 0,
                  ood_sources: Sequence[str] = (),
                  fixed: Mapping[str, str] | None = None) -> dict[str, str]:
    """Split of every scene group: ``{group: "train" | "val" | "test"}``.

    Per source, groups are ordered by a seeded hash and cut 80/10/10 (counts rounded so
    the three add up; with 3 or more groups each split gets at least one). Groups of an
    OOD source all go to test. Groups in ``fixed`` (group -> split, a split file) get
    their split from it; the others are cut as above.

    Raises:
        ValueError: ``fixed`` names a group that no spec has, or a split that is not
            train, val or test.
    """
    fixed = dict(fixed or {})
    known = {spec.group for spec in specs}
    unknown = sorted(set(fixed) - known)
    if unknown:
        raise ValueError(f"the split file names scenes the input does not have: "
                         f"{', '.join(unknown[:5])}" + (" ..." if len(unknown) > 5 else ""))
    bad = sorted({split for split in fixed.values() if split not in SPLIT_NAMES})
    if bad:
        raise ValueError(f"splits must be one of {', '.join(SPLIT_NAMES)}, got {bad}")
    specs = [spec for spec in specs if spec.group not in fixed]
    by_source: dict[str, list[str]] = {}
    for spec in specs:
        groups = by_source.setdefault(spec.source, [])
        if spec.group not in groups:
            groups.append(spec.group)
    splits: dict[str, str] = {}
    for source, groups in sorted(by_source.items()):
        if source in ood_sources:
            splits.update(dict.fromkeys(groups, "test"))
            continue
        ordered = sorted(groups, key=lambda group: _order(seed, group))
        for group, split in zip(ordered, split_sequence(len(ordered)), strict=True):
            splits[group] = split
    splits.update(fixed)
    return splits


SPLIT_NAMES: tuple[str, ...] = ("train", "val", "test")
"""The splits a build assigns."""


def read_split_file(path: str | Path) -> dict[str, str]:
    """A split file: one ``SCENE SPLIT`` pair per line (the scene's group, e.g. a map's
    file stem; ``#`` starts a comment).

    Raises:
        FlatLandsDataError: naming the file and line, for a missing file, a line that is
            not two words, a split that is not train, val or test, or a scene listed twice.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise FlatLandsDataError(path, f"cannot read the split file ({error})") from error
    splits: dict[str, str] = {}
    for number, line in enumerate(lines, start=1):
        words = line.split("#", 1)[0].split()
        if not words:
            continue
        if len(words) != 2 or words[1] not in SPLIT_NAMES:
            raise FlatLandsDataError(f"{path}:{number}", f"expected 'SCENE SPLIT' with SPLIT "
                                     f"one of {', '.join(SPLIT_NAMES)}, got {line.strip()!r}")
        if words[0] in splits:
            raise FlatLandsDataError(f"{path}:{number}", f"scene {words[0]!r} listed twice")
        splits[words[0]] = words[1]
    return splits


def split_sequence(count: int) -> list[str]:
    """``count`` split names in 80/10/10 proportion (train first, then val, then test).

    Cut points are the rounded cumulative fractions (0.8 and 0.9 of ``count``); with three
    or more groups every split gets at least one, with two the second goes to test.
    """
    train = round(count * 0.8)
    val = round(count * 0.9) - train
    if count >= 3:
        test = count - train - val
        val, test = max(val, 1), max(test, 1)
        train = count - val - test
    elif count == 2:
        train, val = 1, 0
    else:
        train, val = count, 0
    test = count - train - val
    return ["train"] * train + ["val"] * val + ["test"] * test


def parse_shard(text: str | None) -> tuple[int, int]:
    """``"i/N"`` -> ``(i, N)`` with ``0 <= i < N``; ``None`` -> ``(0, 1)``."""
    if text is None:
        return 0, 1
    match = re.fullmatch(r"(\d+)/(\d+)", text.strip())
    if not match or int(match[2]) < 1 or int(match[1]) >= int(match[2]):
        raise FlatLandsDataError("--shard", f"{text!r} is not i/N with 0 <= i < N")
    return int(match[1]), int(match[2])


def shard_of(specs: Sequence[SceneSpec], shard: tuple[int, int]) -> list[SceneSpec]:
    """The specs shard ``(i, N)`` makes: every N-th spec starting at i (by key order)."""
    index, count = shard
    return [spec for position, spec in enumerate(specs) if position % count == index]
