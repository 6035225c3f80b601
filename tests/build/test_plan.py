"""Build planning: scene enumeration, the split by scene, shards."""

from __future__ import annotations

from collections import Counter

import pytest

from flatlands.build.plan import (
    SceneSpec,
    assign_splits,
    enumerate_scenes,
    parse_shard,
    shard_of,
    split_sequence,
)
from flatlands.errors import FlatLandsDataError


def _specs(source: str, count: int) -> list[SceneSpec]:
    return [SceneSpec("mesh", f"{source}_{i}", f"{source}_{i}", source) for i in range(count)]


@pytest.mark.parametrize(("count", "expected"), [
    (1, (1, 0, 0)), (2, (1, 0, 1)), (3, (1, 1, 1)), (10, (8, 1, 1)), (25, (20, 2, 3)),
    (200, (160, 20, 20)),
])
def test_split_sequence_counts(count, expected):
    counts = Counter(split_sequence(count))
    assert (counts["train"], counts["val"], counts["test"]) == expected


def test_splits_are_by_group_stratified_by_source_and_seeded():
    specs = _specs("A", 50) + _specs("B", 20)
    # Two floors of one building share a group: they must land in one split.
    specs += [SceneSpec("zind", "house_f0", "house", "C"),
              SceneSpec("zind", "house_f1", "house", "C")]
    splits = assign_splits(specs, seed=3)
    assert set(splits) == {spec.group for spec in specs}
    for source, total in (("A", 50), ("B", 20)):
        counts = Counter(split for group, split in splits.items() if group.startswith(source))
        assert counts == Counter(split_sequence(total))
    assert assign_splits(list(reversed(specs)), seed=3) == splits  # order does not matter
    assert assign_splits(specs, seed=4) != splits


def test_ood_sources_go_wholly_to_test():
    splits = assign_splits(_specs("A", 10) + _specs("ScanNet++", 7), ood_sources=("ScanNet++",))
    assert {s for g, s in splits.items() if g.startswith("ScanNet++")} == {"test"}
    assert Counter(s for g, s in splits.items() if g.startswith("A_")) == Counter(
        split_sequence(10))


def test_shards_partition_the_plan():
    specs = _specs("A", 11)
    parts = [shard_of(specs, (i, 3)) for i in range(3)]
    keys = [spec.key for part in parts for spec in part]
    assert sorted(keys) == sorted(spec.key for spec in specs) and len(keys) == 11
    assert parse_shard("2/3") == (2, 3) and parse_shard(None) == (0, 1)
    for bad in ("3/3", "a/b", "1/0", "-1/2"):
        with pytest.raises(FlatLandsDataError, match="--shard"):
            parse_shard(bad)


def test_enumerate_files_and_procedural(tmp_path):
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "room.ply").write_text("x")
    (tmp_path / "a.obj").write_text("x")
    (tmp_path / "notes.txt").write_text("x")
    specs = enumerate_scenes("mesh", tmp_path)
    assert [spec.key for spec in specs] == ["a", "b__room"]
    assert all(spec.source == "Mesh" for spec in specs)
    procedural = enumerate_scenes("procedural", None, scenes=3, seed=9, source="Proc")
    assert [spec.index for spec in procedural] == [0, 1, 2]
    assert procedural[2].key == "proc_9_000002"
    with pytest.raises(FlatLandsDataError, match="no such file"):
        enumerate_scenes("rosmap", tmp_path / "missing")
    with pytest.raises(FlatLandsDataError, match="no rosmap input"):
        enumerate_scenes("rosmap", tmp_path / "b")
    with pytest.raises(FlatLandsDataError, match="--scenes"):
        enumerate_scenes("procedural", None)
