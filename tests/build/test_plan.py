"""Build planning: scene enumeration, the split by scene, shards."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from flatlands.build.plan import (
    SceneSpec,
    assign_splits,
    enumerate_scenes,
    parse_shard,
    read_split_file,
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


def test_a_split_file_fixes_the_splits_it_names_and_the_rule_splits_the_rest(tmp_path):
    specs = _specs("A", 10)
    path = tmp_path / "splits.txt"
    path.write_text("# halves\nA_0 test   # a comment\n\nA_1 train\nA_2 val\n")
    fixed = read_split_file(path)
    assert fixed == {"A_0": "test", "A_1": "train", "A_2": "val"}
    splits = assign_splits(specs, seed=3, fixed=fixed)
    assert {group: splits[group] for group in fixed} == fixed
    rest = Counter(split for group, split in splits.items() if group not in fixed)
    assert rest == Counter(split_sequence(7))  # the 7 others, cut 80/10/10 as usual
    assert splits == assign_splits(list(reversed(specs)), seed=3, fixed=fixed)
    with pytest.raises(ValueError, match="does not have: B_9"):
        assign_splits(specs, fixed={"B_9": "train"})


@pytest.mark.parametrize(("text", "rule"), [
    ("A_0 training\n", "SCENE SPLIT"), ("A_0\n", "SCENE SPLIT"),
    ("A_0 test extra\n", "SCENE SPLIT"), ("A_0 test\nA_0 train\n", "listed twice")])
def test_a_bad_split_file_names_the_line(tmp_path, text, rule):
    path = tmp_path / "splits.txt"
    path.write_text(text)
    with pytest.raises(FlatLandsDataError, match=rule) as error:
        read_split_file(path)
    assert error.value.where.startswith(f"{path}:")


def test_the_shipped_ipa_split_file_halves_the_ipa_maps():
    path = Path(__file__).resolve().parents[2] / "docs" / "splits" / "ipa_halves.txt"
    splits = read_split_file(path)
    assert len(splits) == 20 and Counter(splits.values()) == {"train": 10, "test": 10}
    for kind in ("Freiburg", "lab_", "office_"):  # each half holds every kind of building
        assert {split for name, split in splits.items() if name.startswith(kind)} == {
            "train", "test"}
