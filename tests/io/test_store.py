"""Tests for flatlands.io.store: the packed store's round trip, selection, checks, atomicity."""

import json
import pickle
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

from flatlands.errors import FlatLandsDataError, InvariantError
from flatlands.io import store as store_module
from flatlands.io.data import ReleaseObservations, open_observations
from flatlands.io.release import Release, write_release
from flatlands.io.store import (
    MANIFEST_NAME,
    ObservationEntry,
    PackedStore,
    is_store,
    pack_release,
    write_store,
)
from flatlands.observation import MAP_NAMES, Observation, check_invariants

HEADER = struct.Struct("<8sHHIIIQQQQII")  # the documented 64-byte data file header


def rect(r0, r1, c0, c1):
    values = np.zeros((256, 256), dtype=bool)
    values[r0:r1, c0:c1] = True
    return values


def make_observation(obs_id, shift=0, *, split="train", source="ScanNet", ood=False,
                     floor=None, derived=True):
    """Valid hand-made maps: V a big rectangle, F* a room, O a box in front of the camera.

    ``derived=False`` leaves one seen floor cell out of F_obs (allowed by the invariants,
    but then F_obs != F* & V & ~U, so the store keeps all four maps).
    """
    valid = rect(40 + shift, 256, 20, 236 - shift)
    floor = rect(100, 230 - shift, 60 + shift, 200) if floor is None else floor
    observed = valid & rect(110 + shift, 192, 80, 176)
    observed_floor = floor & observed
    if not derived:
        observed_floor[150, 100] = False
    metadata = {
        "observation": {"rotation_deg": 10.5 * shift, "camera_px": [128, 192]},
        "scene": {"dataset": source, "scene_id": f"scène-{shift}", "area_m2": None},
        "provenance": {"global_id": obs_id, "difficulty_score": 1.25, "tags": ["a", 1, True]},
    }
    return Observation(obs_id=obs_id, floor=floor, valid=valid, observed_floor=observed_floor,
                       unobserved=valid & ~observed, metadata=metadata, split=split,
                       source=source, ood=ood)


def sample_observations():
    return [
        make_observation("a0", 0, split="train"),
        make_observation("b1", 3, split="test", source="ScanNet++", ood=True),
        make_observation("c2", 5, split="val", source="ZInD", derived=False),
        make_observation("d3", 7, split=None, source="3RScan"),
        make_observation("e4", 9, split="train", floor=np.zeros((256, 256), bool)),
        make_observation("f5", 11, split="test", source="ARKitScenes"),
    ]


def assert_same(read, expected):
    assert read.obs_id == expected.obs_id
    for name in MAP_NAMES:
        values = getattr(read, name)
        assert values.dtype == np.bool_ and values.shape == (256, 256)
        assert np.array_equal(values, getattr(expected, name)), name
    assert read.metadata == expected.metadata
    assert (read.split, read.source, read.ood) == (expected.split, expected.source, expected.ood)


@pytest.fixture
def observations():
    return sample_observations()


@pytest.fixture
def packed(tmp_path, observations):
    out = tmp_path / "store"
    write_store(observations, out)
    return out


def record_offsets(data_file):
    """Record offsets of a data file, read with the documented layout (header, index)."""
    raw = data_file.read_bytes()
    fields = HEADER.unpack(raw[:HEADER.size])
    count, index_offset = fields[6], fields[7]
    return np.frombuffer(raw, "<i8", count + 1, index_offset), fields


def test_round_trip_is_exact_and_keeps_order(packed, observations):
    store = PackedStore(packed)
    assert len(store) == len(observations)
    for read, expected in zip(store, observations, strict=True):
        assert_same(read, expected)
    assert_same(store[-1], observations[-1])
    assert [obs.obs_id for obs in store[1:3]] == ["b1", "c2"]
    assert store.errors == []


def test_store_files_are_as_readable_as_plain_ones(packed, tmp_path):
    """The store's files (written through mkstemp) get a plain ``open()``'s permissions."""
    (tmp_path / "plain").write_bytes(b"")
    expected = (tmp_path / "plain").stat().st_mode & 0o777
    assert {path.stat().st_mode & 0o777 for path in Path(packed).iterdir()} == {expected}


def test_manifest_counts_and_files(packed):
    manifest = json.loads((packed / MANIFEST_NAME).read_text())
    assert manifest["format"] == "flatlands-store" and manifest["version"] == 1
    assert manifest["map_size"] == [256, 256]
    assert manifest["map_names"] == list(MAP_NAMES)
    assert manifest["ood_sources"] == ["ScanNet++"]  # the flagged sources (ood kept as given)
    assert {key: split["count"] for key, split in manifest["splits"].items()} == {
        "train": 2, "val": 1, "test": 2, "unsplit": 1}
    assert list(manifest["splits"]) == ["train", "val", "test", "unsplit"]
    names = sorted(path.name for path in packed.iterdir())
    assert names == ["manifest.json", "test.flst", "train.flst", "unsplit.flst", "val.flst"]
    assert is_store(packed) and is_store(packed / MANIFEST_NAME)


def test_write_store_returns_counts(tmp_path, observations):
    assert write_store(observations, tmp_path / "s") == {"train": 2, "val": 1, "test": 2,
                                                         "unsplit": 1}


@pytest.mark.parametrize(("split", "ids"), [
    ("train", ["a0", "e4"]), ("test", ["b1", "f5"]), ("val", ["c2"]), ("validation", ["c2"]),
    ("unsplit", ["d3"]), (None, ["a0", "b1", "c2", "d3", "e4", "f5"]),
])
def test_split_selection(packed, observations, split, ids):
    store = PackedStore(packed, split=split)
    assert [entry.obs_id for entry in store.entries] == ids
    by_id = {obs.obs_id: obs for obs in observations}
    for read in store:
        assert_same(read, by_id[read.obs_id])


def test_missing_standard_split_is_empty_and_unknown_split_is_an_error(tmp_path, packed):
    out = tmp_path / "train_only"
    write_store([make_observation("x", 1)], out)
    assert len(PackedStore(out, split="test")) == 0
    with pytest.raises(FlatLandsDataError, match="holdout"):
        PackedStore(packed, split="holdout")


def test_entries_and_quantity_arrays_match_the_maps(packed, observations):
    store = PackedStore(packed)
    assert store.entries[1] == ObservationEntry(
        obs_id="b1", location=f"{packed / 'test.flst'}!/b1", split="test",
        source="ScanNet++", ood=True)
    for i, obs in enumerate(observations):
        entry = store.entries[i]
        assert (entry.obs_id, entry.split, entry.source, entry.ood) == (
            obs.obs_id, obs.split, obs.source, obs.ood)
        floor_cells = int(obs.floor.sum())
        expected_r = obs.observed_floor.sum() / floor_cells if floor_cells else 0.0
        region = obs.unobserved & obs.valid
        expected_prevalence = (obs.floor & region).sum() / region.sum()
        assert store.r_cond[i] == pytest.approx(expected_r, abs=1e-15)
        assert store.floor_prevalence[i] == pytest.approx(expected_prevalence, abs=1e-15)
    assert store.r_cond[4] == 0.0  # zero-floor observation
    assert store.r_cond.dtype == np.float64 and store.ood.tolist() == [
        False, True, False, False, False, False]


def test_ood_sources_recomputed_at_write_and_at_open(tmp_path, observations, packed):
    out = tmp_path / "zind_ood"
    write_store(observations, out, ood_sources=("zind",))  # canonical spelling applied
    assert [e.source for e in PackedStore(out).entries if e.ood] == ["ZInD"]
    assert json.loads((out / MANIFEST_NAME).read_text())["ood_sources"] == ["ZInD"]
    reopened = PackedStore(packed, ood_sources=["3RScan", "ZInD"])
    assert [e.obs_id for e in reopened.entries if e.ood] == ["c2", "d3"]
    assert reopened[3].ood and not reopened[1].ood


def test_corrupt_blob_names_store_observation_and_rule(packed):
    data_file = packed / "test.flst"
    offsets, _ = record_offsets(data_file)
    raw = bytearray(data_file.read_bytes())
    middle = (offsets[1] + offsets[2]) // 2  # inside the record of f5, the second test one
    raw[middle] ^= 0xFF
    raw[middle + 1] ^= 0x55
    data_file.write_bytes(bytes(raw))
    store = PackedStore(packed, split="test")
    assert store[0].obs_id == "b1"  # the other record is untouched
    with pytest.raises(FlatLandsDataError) as caught:
        store[1]
    assert str(data_file) in str(caught.value) and "f5" in str(caught.value)
    assert "checksum" in caught.value.rule


def test_damaged_index_is_refused_at_open(packed):
    data_file = packed / "train.flst"
    raw = bytearray(data_file.read_bytes())
    raw[-3] ^= 0x01  # inside the table
    data_file.write_bytes(bytes(raw))
    with pytest.raises(FlatLandsDataError, match=r"train\.flst"):
        PackedStore(packed)


def broken(kind, derived):
    """An observation breaking one SPEC §2 rule; with ``derived`` F_obs = F* & V & ~U still
    holds (so the store keeps three maps and rebuilds F_obs), else it does not."""
    obs = make_observation("bad", 2, derived=derived)
    if kind == "fobs_outside_floor":
        obs.observed_floor = obs.observed_floor.copy()
        obs.observed_floor[120, 30] = True  # valid and seen, but not floor
    elif kind == "unobserved_outside_valid":
        obs.unobserved = obs.unobserved.copy()
        obs.unobserved[5, 5] = True  # V is False there, so F* & V & ~U is unchanged
    elif kind == "observed_and_unobserved":
        obs.unobserved = obs.unobserved | obs.observed_floor
    elif kind == "empty_eval":
        obs.unobserved = np.zeros_like(obs.unobserved)
        if derived:
            obs.observed_floor = obs.floor & obs.valid
    return obs


@pytest.mark.parametrize(("kind", "derived"), [
    ("fobs_outside_floor", False), ("observed_and_unobserved", False),
    ("unobserved_outside_valid", False), ("unobserved_outside_valid", True),
    ("empty_eval", False), ("empty_eval", True),
])
def test_invariant_violations_in_a_record_raise_the_rule(tmp_path, monkeypatch, kind, derived):
    obs = broken(kind, derived)
    assert derived == np.array_equal(obs.observed_floor,
                                     obs.floor & obs.valid & ~obs.unobserved)
    with pytest.raises(InvariantError) as expected:
        check_invariants(obs.floor, obs.valid, obs.observed_floor, obs.unobserved)
    with pytest.raises(InvariantError):
        write_store([obs], tmp_path / "refused")  # the writer refuses it
    assert not (tmp_path / "refused").exists()
    # Bypass the writer's check to get a bad record on disk, as a damaged file would.
    monkeypatch.setattr(Observation, "check", lambda self: None)
    out = tmp_path / "store"
    write_store([obs], out)
    store = PackedStore(out)
    assert store._files[0].layouts[0] == (1 if derived else 0)  # both decode paths run
    with pytest.raises(InvariantError) as caught:
        store[0]
    assert caught.value.rule == expected.value.rule
    assert caught.value.where == f"{out / 'train.flst'}!/bad"


def test_duplicate_ids_and_mixed_shapes_are_refused(tmp_path):
    with pytest.raises(FlatLandsDataError, match="duplicate"):
        write_store([make_observation("x", 1), make_observation("x", 2)], tmp_path / "dup")
    small = Observation("s", *(np.ones((8, 8), bool),) * 2, np.zeros((8, 8), bool),
                        np.ones((8, 8), bool))
    with pytest.raises(FlatLandsDataError, match="shape"):
        write_store([make_observation("x", 1), small], tmp_path / "shapes")
    assert not (tmp_path / "dup").exists() and not (tmp_path / "shapes").exists()


def test_failure_midway_leaves_no_store_and_no_temp_file(tmp_path, monkeypatch, observations):
    real_encode = store_module._encode_record
    calls = []

    def failing_encode(obs):
        calls.append(obs.obs_id)
        if len(calls) == 4:
            raise RuntimeError("disk on fire")
        return real_encode(obs)

    monkeypatch.setattr(store_module, "_encode_record", failing_encode)
    existing = tmp_path / "existing_empty"
    existing.mkdir()
    for out in (tmp_path / "new", existing):
        calls.clear()
        with pytest.raises(RuntimeError, match="disk on fire"):
            write_store(observations, out)
        assert len(calls) == 4
    assert not (tmp_path / "new").exists()
    assert list(existing.iterdir()) == []


def test_failing_source_keeps_the_previous_store(tmp_path, observations, packed):
    before = {path.name: path.read_bytes() for path in packed.iterdir()}

    def interrupted():
        yield observations[0]
        yield observations[1]
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_store(interrupted(), packed)
    assert {path.name: path.read_bytes() for path in packed.iterdir()} == before
    assert len(PackedStore(packed)) == len(observations)


def test_repack_replaces_the_store_and_drops_stale_split_files(packed, observations):
    write_store(observations[:1], packed)
    assert sorted(path.name for path in packed.iterdir()) == ["manifest.json", "train.flst"]
    assert [obs.obs_id for obs in PackedStore(packed)] == ["a0"]


def test_temp_files_of_a_killed_pack_are_cleaned_by_the_next(packed, observations):
    stale = packed / ".train.k1ll3d00.tmp"  # what tempfile.mkstemp left when killed
    stale.write_bytes(b"partial")
    write_store(observations, packed)
    assert not stale.exists()
    assert len(PackedStore(packed)) == len(observations)


def test_non_store_folder_is_not_overwritten(tmp_path, observations):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(FlatLandsDataError, match="not empty"):
        write_store(observations, out)
    assert [path.name for path in out.iterdir()] == ["notes.txt"]
    assert not is_store(out)
    with pytest.raises(FlatLandsDataError, match="no manifest"):
        PackedStore(out)


def test_pickled_store_reads_in_the_copy(packed, observations):
    store = PackedStore(packed, split="train")
    assert_same(store[0], observations[0])  # maps the file in this process first
    copy = pickle.loads(pickle.dumps(store))
    assert [e.obs_id for e in copy.entries] == ["a0", "e4"]
    assert_same(copy[1], observations[4])
    store.close()
    assert_same(store[1], observations[4])  # re-mapped after close


def test_store_replaced_after_open_is_detected(tmp_path, packed, observations):
    store = PackedStore(packed)
    copy = pickle.loads(pickle.dumps(store))  # not mapped yet
    write_store(observations[::-1], packed)
    with pytest.raises(FlatLandsDataError, match="changed"):
        copy[0]


def test_empty_input_gives_an_empty_store(tmp_path):
    assert write_store([], tmp_path / "empty") == {}
    store = PackedStore(tmp_path / "empty")
    assert len(store) == 0 and store.entries == [] and store.r_cond.shape == (0,)


# --------------------------------------------------------------------------- open_observations


@pytest.fixture
def release_store_zip(tmp_path, observations):
    release = tmp_path / "release"
    write_release(observations, release)
    archive = tmp_path / "release.zip"
    with zipfile.ZipFile(archive, "w") as bundle:
        for path in sorted(release.rglob("*")):
            if path.is_file():
                bundle.write(path, path.relative_to(release).as_posix())
    store = tmp_path / "store"
    write_store(Release(release), store)
    return release, store, archive


@pytest.mark.parametrize("split", [None, "train", "test", "val", "unsplit"])
def test_open_observations_gives_the_same_sequence_for_each_format(release_store_zip, split):
    release, store, archive = release_store_zip
    opened = [open_observations(path, split=split) for path in (release, store, archive)]
    assert isinstance(opened[0], ReleaseObservations) and isinstance(opened[1], PackedStore)
    listed = [[(e.obs_id, e.split, e.source, e.ood) for e in obs.entries] for obs in opened]
    assert listed[0] == listed[1] == listed[2]
    assert len(listed[0]) == len(opened[1]) > 0
    for reads in zip(*opened, strict=True):
        for read in reads[1:]:
            assert_same(read, reads[0])
    assert all(obs.errors == [] for obs in opened)
    assert opened[2].entries[0].location.startswith(f"{archive}!/")


def test_open_observations_ood_sources(release_store_zip):
    release, store, _ = release_store_zip
    for path in (release, store):
        flagged = [e.obs_id for e in open_observations(path).entries if e.ood]
        assert flagged == ["b1"]
        chosen = open_observations(path, ood_sources=("ZInD",))
        assert [e.obs_id for e in chosen.entries if e.ood] == ["c2"]


def _declaring(observation, ood):
    provenance = {**observation.metadata["provenance"], "ood": ood}
    observation.metadata = {**observation.metadata, "provenance": provenance}
    return observation


def test_what_the_release_declares_is_kept_in_every_format(tmp_path):
    """provenance.ood (flatlands build --ood-source): ZInD declared OOD, ScanNet++ declared
    in distribution (so the default does not apply to it), 3RScan silent."""
    observations = [
        _declaring(make_observation("a0", 0, split="test", source="ZInD"), True),
        _declaring(make_observation("b1", 3, split="test", source="ScanNet++"), False),
        make_observation("c2", 5, split="test", source="3RScan"),
    ]
    release = tmp_path / "release"
    write_release(observations, release)
    store = tmp_path / "store"
    pack_release(release, store, progress=False)
    manifest = json.loads((store / MANIFEST_NAME).read_text())
    assert manifest["declared_ood_sources"] == manifest["ood_sources"] == ["ZInD"]
    for path in (release, store):
        opened = open_observations(path)
        assert [e.obs_id for e in opened.entries if e.ood] == ["a0"]
        assert opened.ood_sources == ("ZInD",)
        given = open_observations(path, ood_sources=["3rscan"])
        assert [e.obs_id for e in given.entries if e.ood] == ["a0", "c2"]
        assert given.ood_sources == ("3rscan", "ZInD") and given[2].ood
    # writing the observations as they are keeps their flags, and records the declaration
    write_store(Release(release), tmp_path / "kept")
    assert json.loads((tmp_path / "kept" / MANIFEST_NAME).read_text())[
        "declared_ood_sources"] == ["ZInD"]


def test_open_observations_rejects_what_is_neither(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "notes.txt").write_text("hello")
    for path, rule in [(tmp_path / "missing", "no such"), (tmp_path / "notes.txt", "neither"),
                       (tmp_path / "empty", "no observation folders")]:
        with pytest.raises(FlatLandsDataError) as caught:
            open_observations(path)
        assert caught.value.where == str(path) and rule in caught.value.rule


def test_open_release_skip_invalid_metadata(release_store_zip):
    release, _, _ = release_store_zip
    broken_json = next(release.rglob("obs_c2")) / "metadata.json"
    broken_json.write_text("{not json")
    with pytest.raises(FlatLandsDataError) as caught:
        open_observations(release)
    assert caught.value.where == str(broken_json)
    opened = open_observations(release, skip_invalid=True)
    assert "c2" not in [e.obs_id for e in opened.entries] and len(opened) == 5
    assert [error.where for error in opened.errors] == [str(broken_json)]
    assert len(open_observations(release, split="test", skip_invalid=True).errors) == 0


def test_lazy_metadata_parses_on_access_and_names_the_record():
    from flatlands.io.store import LazyMetadata

    metadata = LazyMetadata(b'{"scene": {"dataset": "ScanNet"}}', "s.flst!/a")
    assert metadata == {"scene": {"dataset": "ScanNet"}}
    assert dict(metadata) == {"scene": {"dataset": "ScanNet"}}
    for data, rule in ((b"{broken", "not JSON"), (b"[1, 2]", "not a JSON object")):
        with pytest.raises(FlatLandsDataError, match=rule) as info:
            len(LazyMetadata(data, "s.flst!/b"))
        assert info.value.where == "s.flst!/b"


def test_packing_a_store_again_is_refused_with_what_to_do(packed, tmp_path):
    with pytest.raises(FlatLandsDataError, match=r"store: is already a packed store \(every "
                                                 r"command reads it as it is"):
        pack_release(packed, tmp_path / "again", progress=False)
    assert not (tmp_path / "again").exists()
