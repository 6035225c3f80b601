"""Release format (SPEC §6): round trips, folder and zip discovery, split/source/OOD rules,
bad-file reports and the writer's all-or-nothing behaviour."""

from __future__ import annotations

import argparse
import io
import json
import math
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flatlands.commands import validate
from flatlands.errors import FlatLandsDataError, InvariantError
from flatlands.io.release import (
    MAP_FILES,
    METADATA_FILE,
    Release,
    build_metadata,
    canonical_source,
    canonical_split,
    declared_ood,
    map_statistics,
    read_release,
    resolve_ood_sources,
    write_observation,
    write_release,
)
from flatlands.observation import MAP_NAMES, Observation

SIZE = 256


def make_observation(obs_id: str, seed: int = 0, split: str | None = "train",
                     source: str = "ScanNet", metadata: dict | None = None) -> Observation:
    """A valid hand-built observation: valid band, striped floor, observed lower part."""
    rows, cols = np.mgrid[0:SIZE, 0:SIZE]
    valid = (rows >= 10 + seed) & (rows < 246) & (cols >= 5)
    floor = valid & (((rows // 16) + (cols // 16) + seed) % 3 != 0)
    observed = valid & (rows >= 150 + seed)
    if metadata is None:
        metadata = {
            "observation": {"rotation_deg": 10.0 * seed, "camera_px": [128, 192]},
            "scene": {"dataset": source, "scene_id": f"scene{seed:03d}", "resolution": 0.0390625},
            "provenance": {"global_id": f"obs_{obs_id}", "original_split": split,
                           "difficulty_score": 1.0 / 3.0, "note": "Köln \u2192 ok"},
            "crop": {"bounds": [192, 448, 128, 384]},
        }
    return Observation(obs_id=obs_id, floor=floor, valid=valid, observed_floor=floor & observed,
                       unobserved=valid & ~observed, metadata=metadata, split=split,
                       source=source, ood=source == "ScanNet++")


def assert_same(read: Observation, expected: Observation) -> None:
    assert read.obs_id == expected.obs_id
    for name in MAP_NAMES:
        got = getattr(read, name)
        assert got.dtype == np.bool_ and got.shape == (SIZE, SIZE)
        assert np.array_equal(got, getattr(expected, name)), name
    assert read.metadata == expected.metadata
    assert (read.split, read.source, read.ood) == (expected.split, expected.source, expected.ood)


def zip_folder(folder: Path, archive: Path, prefix: str = "") -> Path:
    """Zip ``folder`` with every member under ``prefix`` (independent of the reader)."""
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as handle:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                handle.write(path, prefix + path.relative_to(folder).as_posix())
    return archive


@pytest.fixture
def release_dir(tmp_path: Path) -> tuple[Path, list[Observation]]:
    observations = [
        make_observation("000001", 0, "train", "ScanNet"),
        make_observation("000002", 1, "val", "ZInD"),
        make_observation("000003", 2, "test", "ScanNet++"),
        make_observation("000004", 3, "test", "Matterport3D"),
    ]
    out = tmp_path / "release"
    write_release(observations, out)
    return out, observations


# ---------------------------------------------------------------- round trip


def test_round_trip_folder_is_exact(release_dir):
    out, observations = release_dir
    contents = read_release(out)
    assert contents.errors == []
    by_id = {o.obs_id: o for o in contents.observations}
    assert sorted(by_id) == ["000001", "000002", "000003", "000004"]
    for expected in observations:
        assert_same(by_id[expected.obs_id], expected)


def test_written_layout_and_pngs_follow_spec(release_dir):
    out, observations = release_dir
    folder = out / "validation" / "obs_000002"
    assert sorted(p.name for p in folder.iterdir()) == sorted([*MAP_FILES.values(),
                                                                METADATA_FILE])
    assert (out / "train" / "obs_000001").is_dir() and (out / "test" / "obs_000004").is_dir()
    image = Image.open(folder / "floor_map.png")
    assert image.format == "PNG" and image.mode == "L" and image.size == (SIZE, SIZE)
    pixels = np.asarray(image)
    assert set(np.unique(pixels).tolist()) == {0, 255}
    assert np.array_equal(pixels == 255, observations[1].floor)
    assert json.loads((folder / METADATA_FILE).read_text("utf-8")) == observations[1].metadata


def test_rewriting_what_was_read_gives_identical_bytes(release_dir, tmp_path):
    out, _ = release_dir
    again = tmp_path / "again"
    write_release(read_release(out).observations, again)
    first = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    second = {p.relative_to(again): p.read_bytes() for p in again.rglob("*") if p.is_file()}
    assert first == second and len(first) == 4 * 5


def test_zip_archive_reads_like_the_folder(release_dir, tmp_path):
    out, observations = release_dir
    archive = zip_folder(out, tmp_path / "FlatLands_final_dataset.zip", prefix="FlatLands/")
    with Release(archive) as release:
        assert release.is_archive and len(release) == 4
        by_id = {o.obs_id: o for o in release}
    for expected in observations:
        assert_same(by_id[expected.obs_id], expected)


def test_zip_with_odd_member_names_and_junk(release_dir, tmp_path):
    out, observations = release_dir
    archive = tmp_path / "odd.zip"
    with zipfile.ZipFile(archive, "w") as handle:
        handle.writestr("top/", b"")  # explicit folder entry
        for path in sorted((out / "test" / "obs_000004").iterdir()):
            handle.write(path, f"./top//test/obs_000004/{path.name}")
            handle.writestr(f"__MACOSX/top/test/obs_000004/._{path.name}", b"junk")
        handle.writestr("top/README.md", b"not an observation")
    with Release(archive) as release:
        assert [(e.obs_id, e.location) for e in release.entries] == [
            ("000004", "top/test/obs_000004")]
        assert_same(release[0], observations[3])


def test_release_pickles_and_reopens_the_archive(release_dir, tmp_path):
    out, _ = release_dir
    archive = zip_folder(out, tmp_path / "r.zip")
    release = Release(archive)
    first = release[0]
    clone = pickle.loads(pickle.dumps(release))
    assert_same(clone[0], first)
    release.close()
    clone.close()


def test_threaded_reading_keeps_order_and_subsets(release_dir):
    out, _ = release_dir
    release = Release(out)
    serial = [o.obs_id for o in release.iter_observations()]
    assert serial == [e.obs_id for e in release.entries]
    assert [o.obs_id for o in release.iter_observations(workers=3)] == serial
    subset = release.entries[::-2]
    assert [o.obs_id for o in release.iter_observations(entries=subset, workers=2)] == [
        e.obs_id for e in subset]


# ---------------------------------------------------------------- discovery, split, source


def test_any_nesting_and_split_rules(tmp_path):
    root = tmp_path / "data"
    # deep split folder, split folder 'Validation' in odd case, and no split folder at all
    cases = {
        "a/b/test/c/obs_1": ("test", {"provenance": {"original_split": "train"}}),
        "Validation/obs_2": ("val", {}),
        "misc/deeper/obs_3": ("val", {"provenance": {"original_split": "validation"}}),
        "obs_4": (None, {}),
    }
    for location, (_, metadata) in cases.items():
        obs = make_observation("x", metadata=metadata, split=None, source="unknown")
        write_observation(obs, tmp_path / "staging", split_folder=False)
        shutil.move(tmp_path / "staging" / "obs_x", root / location)
    release = Release(root)
    found = {e.location: e for e in release.entries}
    assert sorted(found) == sorted(cases)
    for location, (split, _) in cases.items():
        assert release.read(found[location]).split == split, location
    # provenance first: obs_1 now takes original_split 'train' over its 'test' folder
    by_provenance = Release(root, split_from="provenance")
    one = next(e for e in by_provenance.entries if e.location == "a/b/test/c/obs_1")
    assert by_provenance.read(one).split == "train"
    # a malformed original_split is ignored where a split folder decides, an error elsewhere
    (root / "a/b/test/c/obs_1" / METADATA_FILE).write_text(
        '{"provenance": {"original_split": "holdout"}}')
    assert release.read(found["a/b/test/c/obs_1"]).split == "test"
    with pytest.raises(FlatLandsDataError, match="'holdout' is not train"):
        by_provenance.read(one)


def test_duplicate_folder_names_get_path_ids(tmp_path):
    root = tmp_path / "upstream"
    for location in ("train/ARKitScenes/s1/observations", "train/ARKitScenes/s2/observations"):
        write_observation(make_observation("000", split=None, source="unknown",
                                           metadata={}), root / location, split_folder=False)
    write_observation(make_observation("7", split=None, metadata={}, source="unknown"), root,
                      split_folder=False)
    release = Release(root)
    ids = sorted(e.obs_id for e in release.entries)
    assert ids == ["7", "train__ARKitScenes__s1__observations__obs_000",
                   "train__ARKitScenes__s2__observations__obs_000"]
    observations = list(release)
    # split and source come from the folders above (no metadata at all)
    deep = [o for o in observations if o.obs_id.startswith("train__")]
    assert {(o.split, o.source) for o in deep} == {("train", "ARKitScenes")}
    # the path ids are valid folder names: they survive a round trip
    rewritten = tmp_path / "rewritten"
    write_release(observations, rewritten)
    assert sorted(e.obs_id for e in Release(rewritten).entries) == ids


def test_source_resolution_and_ood(tmp_path):
    cases = {  # id: (metadata, source the reader must report)
        "a": ({"scene": {"dataset": "scannetpp"}}, "ScanNet++"),
        "b": ({"scene": {"source_dataset": "ZInD"}}, "ZInD"),
        "c": ({"provenance": {"original_path": "train/ARKitScenes/4112/observations/obs_000"}},
              "ARKitScenes"),
        "d": ({}, "unknown"),
        "e": ({"scene": {"dataset": "procedural"}}, "procedural"),
    }
    root = tmp_path / "r"
    for obs_id, (metadata, source) in cases.items():
        write_observation(make_observation(obs_id, metadata=metadata, split=None, source=source),
                          root)
    got = {o.obs_id: (o.source, o.ood) for o in Release(root)}
    assert got == {"a": ("ScanNet++", True), "b": ("ZInD", False), "c": ("ARKitScenes", False),
                   "d": ("unknown", False), "e": ("procedural", False)}
    custom = {o.obs_id: o.ood for o in Release(root, ood_sources=["zind", "procedural"])}
    assert custom == {"a": False, "b": True, "c": False, "d": False, "e": True}


def test_name_helpers():
    assert [canonical_split(s) for s in ("train", "VAL", "validation", " Test ", "dev", 3)] == [
        "train", "val", "val", "test", None, None]
    assert canonical_split("valid") == "val"
    assert [canonical_source(s) for s in ("3rscan", "ARKit", "mp3d", "ScanNet", "scannet_pp",
                                          "zind", "MyLab")] == [
        "3RScan", "ARKitScenes", "Matterport3D", "ScanNet", "ScanNet++", "ZInD", "MyLab"]


def test_ood_sources_are_the_declared_plus_the_given_else_the_default():
    assert resolve_ood_sources([], None) == ("ScanNet++",)
    assert resolve_ood_sources([], None, stated=["Procedural"]) == ("ScanNet++",)
    assert resolve_ood_sources(["KTH"], None) == ("KTH", "ScanNet++")  # says nothing of it
    assert resolve_ood_sources(["ZInD"], None) == ("ScanNet++", "ZInD")
    assert resolve_ood_sources(["KTH"], None, stated=["scannetpp"]) == ("KTH",)
    assert resolve_ood_sources(["zind", "KTH"], ["ZInD", "mine"]) == ("ZInD", "mine", "KTH")
    assert resolve_ood_sources([], ()) == ()  # given, none: no default
    assert [declared_ood(m) for m in ({"provenance": {"ood": True}}, {"provenance": {
        "ood": False}}, {}, {"provenance": None}, {"provenance": {"ood": "yes"}})] == [
        True, False, None, None, None]


def test_missing_optional_metadata_is_tolerated(tmp_path):
    obs = make_observation("9", split="test", source="unknown", metadata={})
    write_release([obs], tmp_path / "r")
    (read,) = read_release(tmp_path / "r").observations
    assert_same(read, obs)
    # null sections read as missing
    path = tmp_path / "r" / "test" / "obs_9" / METADATA_FILE
    path.write_text('{"scene": null, "provenance": {"original_split": null}}')
    (read,) = read_release(tmp_path / "r").observations
    assert read.metadata == {"provenance": {"original_split": None}}
    assert (read.split, read.source) == ("test", "unknown")


def test_one_bit_png_and_a_single_observation_folder(tmp_path):
    observation = make_observation("8", split=None, metadata={}, source="unknown")
    folder = write_observation(observation, tmp_path / "r")
    Image.fromarray(observation.floor).convert("1").save(folder / "floor_map.png")
    assert Image.open(folder / "floor_map.png").mode == "1"
    # the folder itself can be given: it is the release's only observation
    (read,) = read_release(folder).observations
    assert_same(read, observation)


def test_read_release_filters_splits(release_dir):
    out, _ = release_dir
    assert [o.obs_id for o in read_release(out, splits=["test"]).observations] == [
        "000003", "000004"]
    assert [o.obs_id for o in read_release(out, splits=["validation"]).observations] == [
        "000002"]


# ---------------------------------------------------------------- bad input


def _png(array: np.ndarray, mode: str | None = None) -> bytes:
    buffer = io.BytesIO()
    image = Image.fromarray(array)
    (image.convert(mode) if mode else image).save(buffer, format="PNG")
    return buffer.getvalue()


def _break(folder: Path, kind: str) -> tuple[str, str]:
    """Damage one observation folder; return (file that must be named, words of the rule)."""
    floor = folder / "floor_map.png"
    if kind == "missing_png":
        (folder / "unobserved.png").unlink()
        return "unobserved.png", "missing unobserved.png"
    if kind == "wrong_size":
        floor.write_bytes(_png(np.zeros((128, 256), np.uint8)))
        return "floor_map.png", "256 x 128, expected 256 x 256"
    if kind == "non_binary":
        values = np.asarray(Image.open(floor)).copy()
        values[3, 7] = 128
        floor.write_bytes(_png(values))
        return "floor_map.png", "non-binary values: 1 cells"
    if kind == "rgb":
        floor.write_bytes(_png(np.zeros((256, 256), np.uint8), mode="RGB"))
        return "floor_map.png", "image mode RGB"
    if kind == "truncated_png":
        floor.write_bytes(floor.read_bytes()[:60])
        return "floor_map.png", "not a readable PNG"
    if kind == "empty_png":
        floor.write_bytes(b"")
        return "floor_map.png", "not a readable PNG (the file is empty)"
    if kind == "text_png":
        floor.write_text("not an image\n")
        return "floor_map.png", "not a readable PNG (not an image file Pillow knows)"
    if kind == "broken_json":
        (folder / METADATA_FILE).write_text('{"scene": {"dataset": "ScanNet",}}')
        return METADATA_FILE, "broken JSON"
    if kind == "json_not_object":
        (folder / METADATA_FILE).write_text("[1, 2]")
        return METADATA_FILE, "top level must be a JSON object"
    if kind == "bad_split":
        (folder / METADATA_FILE).write_text('{"provenance": {"original_split": "holdout"}}')
        return METADATA_FILE, "'holdout' is not train"
    if kind == "invariant":
        # an observed-floor cell that is not floor: F_obs <= F* broken
        floor.write_bytes(_png(np.zeros((256, 256), np.uint8)))
        return "", "F_obs <= F* violated"
    raise AssertionError(kind)


BAD_KINDS = ["missing_png", "wrong_size", "non_binary", "rgb", "truncated_png", "empty_png",
             "text_png", "broken_json",
             "json_not_object", "bad_split", "invariant"]


@pytest.mark.parametrize("container", ["folder", "zip"])
@pytest.mark.parametrize("kind", BAD_KINDS)
def test_each_bad_file_is_reported_with_path_and_reason(tmp_path, kind, container):
    observation = make_observation("5", split=None, metadata={}, source="unknown")
    root = tmp_path / "r"
    write_release([observation], root)
    file_name, words = _break(root / "obs_5", kind)
    path = root if container == "folder" else zip_folder(root, tmp_path / "r.zip")
    with pytest.raises(FlatLandsDataError) as caught:
        read_release(path)
    expected_where = (str(root / "obs_5" / file_name) if container == "folder"
                      else f"{path}!/obs_5" + (f"/{file_name}" if file_name else ""))
    assert caught.value.where == expected_where.rstrip("/")
    assert words in caught.value.rule
    assert isinstance(caught.value, InvariantError) == (kind == "invariant")


def test_broken_json_names_line_and_column(tmp_path):
    root = tmp_path / "r"
    write_release([make_observation("5", split=None, metadata={}, source="unknown")], root)
    (root / "obs_5" / METADATA_FILE).write_text('{\n  "scene": {\n    "dataset": ScanNet\n}}')
    with pytest.raises(FlatLandsDataError, match="line 3 column 16"):
        read_release(root)


def test_skip_invalid_keeps_going_and_counts(tmp_path):
    observations = [make_observation(f"{i}", seed=i, split="test", metadata={}, source="unknown")
                    for i in range(5)]
    root = tmp_path / "r"
    write_release(observations, root)
    _break(root / "test" / "obs_1", "non_binary")
    _break(root / "test" / "obs_3", "missing_png")
    with pytest.raises(FlatLandsDataError, match="non-binary"):
        read_release(root)
    contents = read_release(root, skip_invalid=True, workers=2)
    assert [o.obs_id for o in contents.observations] == ["0", "2", "4"]
    assert [Path(e.where).parent.name for e in contents.errors] == ["obs_1", "obs_3"]
    for read, expected in zip(contents.observations, observations[::2], strict=True):
        assert_same(read, expected)


def test_not_a_release(tmp_path):
    with pytest.raises(FlatLandsDataError, match="no such folder"):
        Release(tmp_path / "absent")
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(FlatLandsDataError, match="not a folder or a zip"):
        Release(text)


# ---------------------------------------------------------------- writer


def test_writer_leaves_nothing_when_an_observation_is_invalid(tmp_path):
    good = make_observation("1")
    bad = make_observation("2")
    bad.observed_floor = bad.observed_floor.copy()
    bad.observed_floor[0, 0] = True  # outside V and F*
    with pytest.raises(InvariantError, match="F_obs <= F"):
        write_release([good, make_observation("3"), bad], tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_writer_rejections(tmp_path):
    out = tmp_path / "out"
    cases = [
        (make_observation("../x"), "folder name"),
        (make_observation("a/b"), "folder name"),
        (make_observation(""), "folder name"),
        (make_observation("1", split="dev"), "split 'dev'"),
        (make_observation("1", source="ZInD", metadata={"scene": {"dataset": "ScanNet"}}),
         "disagrees"),
        (make_observation("1", metadata={"scene": {"area_m2": math.nan}}),
         "not JSON compliant: nan"),
    ]
    for observation, words in cases:
        with pytest.raises(FlatLandsDataError, match=words):
            write_release([observation], out)
        assert not out.exists()
    with pytest.raises(FlatLandsDataError, match="written twice"):
        write_release([make_observation("1"), make_observation("1")], out)
    # without split folders, a split must be recoverable from provenance.original_split
    with pytest.raises(FlatLandsDataError, match="without split folders"):
        write_release([make_observation("1", metadata={})], out, split_folders=False)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_writer_fills_in_the_source_and_refuses_to_clobber(tmp_path):
    obs = make_observation("1", split="train", source="ZInD", metadata={})
    folder = write_observation(obs, tmp_path / "r")
    assert folder == tmp_path / "r" / "train" / "obs_1"
    assert json.loads((folder / METADATA_FILE).read_text()) == {"scene": {"dataset": "ZInD"}}
    assert read_release(tmp_path / "r").observations[0].source == "ZInD"
    with pytest.raises(FlatLandsDataError, match="already exists"):
        write_observation(obs, tmp_path / "r")
    other = make_observation("1", seed=4, split="train", source="ZInD", metadata={})
    write_observation(other, tmp_path / "r", overwrite=True)
    assert np.array_equal(read_release(tmp_path / "r").observations[0].floor, other.floor)
    assert sorted(p.name for p in (tmp_path / "r" / "train").iterdir()) == ["obs_1"]
    with pytest.raises(FlatLandsDataError, match="not empty"):
        write_release([obs], tmp_path / "r")
    write_release([make_observation("2", split="test")], tmp_path / "r", overwrite=True)
    assert [e.location for e in Release(tmp_path / "r").entries] == ["test/obs_2"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_writer_converts_numpy_metadata(tmp_path):
    metadata = {"observation": {"camera_px": np.array([128, 192]), "r": np.float32(0.5),
                                "n": np.int64(3), "flag": np.bool_(True)}}
    write_release([make_observation("1", metadata=metadata, split=None, source="unknown")],
                  tmp_path / "r")
    (read,) = read_release(tmp_path / "r").observations
    assert read.metadata == {"observation": {"camera_px": [128, 192], "r": 0.5, "n": 3,
                                             "flag": True}}


# ---------------------------------------------------------------- metadata helpers


def test_map_statistics_hand_worked():
    valid = np.zeros((4, 4), bool)
    valid[:3] = True                       # 12 valid cells
    floor = valid.copy()
    floor[0] = False                       # 8 floor cells
    observed = valid.copy()
    observed[:2] = False                   # O = row 2 (4 cells)
    stats = map_statistics(floor, valid, floor & observed, valid & ~observed)
    assert stats["pixel_counts"] == {"floor_map": 8, "epistemic_mask": 12, "observed_floor": 4,
                                     "unobserved": 8, "eval_region": 8}
    assert stats["coverage"] == 12 / 16
    assert stats["conditional_signal_ratio"] == 0.5


def test_build_metadata_matches_release_conventions(tmp_path):
    obs = make_observation("1")
    metadata = build_metadata(obs.floor, obs.valid, obs.observed_floor, obs.unobserved,
                              source="scannet", scene_id="scene0001_00", global_id="obs_000001",
                              heading_deg=30.0, camera_floor_position_m=(1.5, -2.0),
                              split="train")
    r = obs.observed_floor.sum() / obs.floor.sum()
    assert metadata["observation"]["camera_px"] == [128, 192]
    assert metadata["observation"]["vfov_deg"] == pytest.approx(73.7398, abs=1e-4)
    assert metadata["observation"]["conditional_signal_ratio"] == pytest.approx(r)
    assert metadata["scene"]["dataset"] == "ScanNet"
    assert metadata["scene"]["resolution"] == 10.0 / 256
    provenance = metadata["provenance"]
    assert provenance["difficulty_score"] == pytest.approx((1 - r) / r)
    assert provenance["original_completion_ratio"] == pytest.approx(1 - r)
    assert provenance["quality_category"] == ("EASY" if r > 0.2 else "LEARNABLE")
    obs.metadata = metadata
    write_release([obs], tmp_path / "r")
    assert_same(read_release(tmp_path / "r").observations[0], obs)


# ---------------------------------------------------------------- command


def _validate(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    validate.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["validate", "--quiet", *argv])
    return args.func(args)


def test_validate_command(release_dir, tmp_path, capsys):
    out, _ = release_dir
    assert _validate([str(out)]) == 0
    printed = capsys.readouterr().out
    assert "test     ScanNet++        1               1" in printed
    assert "4 observation folders: 4 valid, 0 invalid" in printed
    _break(out / "train" / "obs_000001", "broken_json")
    with pytest.raises(FlatLandsDataError, match="broken JSON"):
        _validate([str(out)])
    assert _validate([str(out), "--skip-invalid", "--ood-source", "ZInD"]) == 2
    captured = capsys.readouterr()
    assert "4 observation folders: 3 valid, 1 invalid" in captured.out
    assert "val      ZInD             1               1" in captured.out
    assert f"invalid: {out / 'train' / 'obs_000001' / METADATA_FILE}: broken JSON" in captured.err
    (tmp_path / "empty").mkdir()
    with pytest.raises(FlatLandsDataError, match="no observation folders found"):
        _validate([str(tmp_path / "empty")])


def test_validate_reads_a_packed_store_back(release_dir, tmp_path, capsys):
    from flatlands.io.store import pack_release

    out, _ = release_dir
    store = tmp_path / "store"
    pack_release(out, store)
    capsys.readouterr()
    assert _validate([str(store)]) == 0
    printed = capsys.readouterr().out
    assert "test     ScanNet++        1               1" in printed
    assert "packed store of 4 observations: 4 valid, 0 invalid" in printed
    shard = next(store.glob("train*.flst"))
    data = bytearray(shard.read_bytes())
    for offset in range(len(data) // 2, len(data) // 2 + 64):  # inside the one record
        data[offset] ^= 0x5A
    shard.write_bytes(bytes(data))
    with pytest.raises(FlatLandsDataError, match=f"{shard.name}.*checksum"):
        _validate([str(store)])
    assert _validate([str(store), "--skip-invalid"]) == 2
    assert "packed store of 4 observations: 3 valid, 1 invalid" in capsys.readouterr().out
    (store / "manifest.json").unlink()
    with pytest.raises(FlatLandsDataError, match=r"no manifest\.json: a damaged packed store"):
        _validate([str(store)])
