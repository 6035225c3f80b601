"""Several data sets read as one (``flatlands train --data A --data B*N``)."""

from __future__ import annotations

import numpy as np
import pytest

from flatlands.cli import main
from flatlands.dataset import FlatLandsDataset
from flatlands.errors import FlatLandsDataError
from flatlands.io.data import CombinedObservations, open_combined, parse_weighted
from flatlands.io.release import write_release
from flatlands.observation import Observation


def _observation(obs_id: str, split: str, source: str) -> Observation:
    valid = np.zeros((256, 256), bool)
    valid[16:240, 16:240] = True
    seen = np.zeros_like(valid)
    seen[150:230, 100:160] = True
    floor = valid.copy()
    floor[40:60, 40:60] = False
    return Observation(obs_id=obs_id, floor=floor, valid=valid, observed_floor=floor & seen,
                       unobserved=valid & ~seen, split=split, source=source)


@pytest.fixture
def two_releases(tmp_path):
    first, second = tmp_path / "proc", tmp_path / "real"
    write_release([_observation(f"p{i}", "train", "procedural") for i in range(3)]
                  + [_observation("pv", "val", "procedural")], first)
    write_release([_observation("r0", "train", "IPA"), _observation("r1", "test", "IPA")],
                  second)
    return first, second


def test_parts_are_concatenated_with_their_weights(two_releases):
    first, second = two_releases
    combined = open_combined([str(first), f"{second}*3"])
    assert isinstance(combined, CombinedObservations) and len(combined) == 4 + 3 * 2
    ids = [entry.obs_id for entry in combined.entries]
    assert sorted(ids[:4]) == ["p0", "p1", "p2", "pv"] and ids[4:] == ids[4:6] * 3
    assert sorted(ids[4:6]) == ["r0", "r1"]
    assert [obs.obs_id for obs in combined] == ids
    train = FlatLandsDataset(combined, split="train", resolution=64)
    assert len(train) == 3 + 3  # the real train observation three times
    assert {train.observation(i).source for i in range(len(train))} == {"procedural", "IPA"}
    with pytest.raises(IndexError):
        combined[len(combined)]


def test_weights_are_checked(tmp_path):
    assert parse_weighted("data/x") == ("data/x", 1)
    assert parse_weighted("data/x*20") == ("data/x", 20)
    for bad in ("data/x*0", "data/x*two", "data/x*"):
        with pytest.raises(FlatLandsDataError, match="PATH\\*N"):
            parse_weighted(bad)


def test_train_on_two_data_sets_from_the_command_line(two_releases, tmp_path):
    first, second = two_releases
    run = tmp_path / "run"
    assert main(["train", "--method", "unet", "--data", str(first), "--data", f"{second}*2",
                 "--preset", "cpu", "--out", str(run), "--steps", "2", "--batch-size", "2",
                 "--resolution", "32", "--workers", "0", "--device", "cpu", "--quiet"]) == 0
    assert (run / "last" / "config.json").is_file()
