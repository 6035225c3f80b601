"""Tests for flatlands.dataset.FlatLandsDataset: items, pooling, releases vs stores."""

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from flatlands.dataset import TENSOR_MAPS, FlatLandsDataset
from flatlands.io.release import write_release
from flatlands.io.store import pack_release, write_store
from flatlands.observation import Observation, check_invariants


def rect(r0, r1, c0, c1, size=256):
    values = np.zeros((size, size), dtype=bool)
    values[r0:r1, c0:c1] = True
    return values


def room(obs_id, shift, split):
    valid = rect(30 + shift, 250, 10, 240 - shift)
    floor = rect(90, 230, 50 + shift, 210)
    observed = valid & rect(100 + shift, 190, 70, 180)
    return Observation(obs_id=obs_id, floor=floor, valid=valid,
                       observed_floor=floor & observed, unobserved=valid & ~observed,
                       metadata={"scene": {"dataset": "ScanNet"}}, split=split,
                       source="ScanNet")


def hand_pooled_case():
    """A 256 x 256 observation whose 64 x 64 pooling (factor 4) is worked out by hand."""
    valid = rect(0, 128, 0, 256)
    valid[160:162, 40:44] = True  # block (40, 10): 8 of 16 cells -> pooled True (>= 0.5)
    valid[160:162, 80:83] = True  # block (40, 20): 6 of 16 cells -> pooled False
    valid[162, 80] = True         # ... 7 of 16, still False
    floor = rect(64, 128, 0, 128)
    floor[200:204, 200:204] = True  # block (50, 50): floor, but not valid -> dropped by F* &= V
    observed = rect(96, 128, 0, 256)  # O, inside V
    obs = Observation("hand", floor=floor, valid=valid, observed_floor=floor & observed,
                      unobserved=valid & ~observed, split="train", source="ScanNet")
    check_invariants(obs.floor, obs.valid, obs.observed_floor, obs.unobserved)

    expected_valid = rect(0, 32, 0, 64, size=64)
    expected_valid[40, 10] = True
    expected_floor = rect(16, 32, 0, 32, size=64)
    expected_observed = rect(24, 32, 0, 64, size=64)
    expected = {
        "valid": expected_valid,
        "floor": expected_floor,
        "observed_floor": expected_floor & expected_observed,
        "unobserved": expected_valid & ~expected_observed,
    }
    expected["eval_mask"] = expected["unobserved"] & expected_valid
    return obs, expected


def test_item_at_resolution_64_equals_hand_pooling():
    obs, expected = hand_pooled_case()
    dataset = FlatLandsDataset([obs], resolution=64)
    item = dataset[0]
    assert set(item) == {*TENSOR_MAPS, "index", "obs_id"}
    for name in TENSOR_MAPS:
        assert item[name].dtype == torch.bool and item[name].shape == (64, 64)
        assert torch.equal(item[name], torch.from_numpy(expected[name])), name
    assert item["index"] == 0 and item["obs_id"] == "hand"
    check_invariants(*(item[name].numpy() for name in
                       ("floor", "valid", "observed_floor", "unobserved")))
    assert int(item["eval_mask"].sum()) == 24 * 64 + 1  # rows 0..23 plus block (40, 10)


def test_full_resolution_items_are_the_maps():
    obs, _ = hand_pooled_case()
    item = FlatLandsDataset([obs])[-1]
    for name in ("floor", "valid", "observed_floor", "unobserved"):
        assert np.array_equal(item[name].numpy(), getattr(obs, name))
    assert np.array_equal(item["eval_mask"].numpy(), obs.unobserved & obs.valid)


def test_bad_resolution_and_index():
    obs, _ = hand_pooled_case()
    with pytest.raises(ValueError):
        FlatLandsDataset([obs], resolution=100)
    with pytest.raises(IndexError):
        FlatLandsDataset([obs])[1]


def test_split_of_an_in_memory_sequence():
    observations = [room("a", 0, "train"), room("b", 2, "test"), room("c", 4, None)]
    assert [FlatLandsDataset(observations, split="test")[0]["obs_id"]] == ["b"]
    assert FlatLandsDataset(observations, split="unsplit")[0]["obs_id"] == "c"
    assert len(FlatLandsDataset(observations, split="val")) == 0


@pytest.fixture(scope="module")
def release_and_store(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    observations = [room(f"r{i}", i, ("train", "val", "test", None)[i % 4]) for i in range(8)]
    write_release(observations, root / "release")
    pack_release(root / "release", root / "store", progress=False)
    return root / "release", root / "store"


@pytest.mark.parametrize("split", [None, "train", "test"])
def test_release_and_its_store_give_the_same_items(release_and_store, split):
    release, store = release_and_store
    from_release = FlatLandsDataset(release, split=split, resolution=64)
    from_store = FlatLandsDataset(store, split=split, resolution=64)
    assert len(from_release) == len(from_store) > 0
    for index in range(len(from_store)):
        a, b = from_release[index], from_store[index]
        assert a["obs_id"] == b["obs_id"] and a["index"] == b["index"] == index
        for name in TENSOR_MAPS:
            assert torch.equal(a[name], b[name]), name


def test_dataloader_batches_from_worker_processes(release_and_store):
    _, store = release_and_store
    dataset = FlatLandsDataset(store, resolution=32)
    loader = DataLoader(dataset, batch_size=3, num_workers=2, shuffle=False)
    batches = list(loader)
    assert [len(batch["obs_id"]) for batch in batches] == [3, 3, 2]
    first = batches[0]
    assert first["observed_floor"].shape == (3, 32, 32)
    assert first["observed_floor"].dtype == torch.bool
    assert first["index"].tolist() == [0, 1, 2]
    assert torch.equal(first["floor"][1], dataset[1]["floor"])
    assert batches[2]["obs_id"] == [dataset[6]["obs_id"], dataset[7]["obs_id"]]


def test_dataset_over_a_store_written_from_memory(tmp_path):
    observations = [room("m0", 1, "train"), room("m1", 3, "train")]
    write_store(observations, tmp_path / "store")
    dataset = FlatLandsDataset(tmp_path / "store", resolution=128)
    assert [dataset[i]["obs_id"] for i in range(2)] == ["m0", "m1"]
    pooled = observations[1].pooled(2)
    assert np.array_equal(dataset[1]["unobserved"].numpy(), pooled.unobserved)
