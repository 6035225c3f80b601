"""Free-space calibration columns (free_precision, free_recall): a hand-worked case and an
evaluate round trip."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from flatlands.cli import main
from flatlands.evaluation.scoring import free_calibration
from flatlands.io.release import write_release
from flatlands.observation import Observation


def test_a_hand_worked_case():
    # a 1 x 2 x 4 map: region = all 8 cells; floor on the first 5
    floor = np.zeros((1, 2, 4), dtype=bool)
    floor[0, 0, :] = True
    floor[0, 1, 0] = True
    region = np.ones((1, 2, 4), dtype=bool)
    probability = np.array([[[0.9, 0.85, 0.5, 0.1], [0.95, 0.2, 0.81, 0.3]]])
    one = np.zeros((1, 1, 2, 4), dtype=bool)
    # marked free (P >= 0.8): (0,0) (0,1) (1,0) (1,2); truly floor among them: 3 of 4;
    # truly free cells: 5, of which 3 are marked
    result = free_calibration(one, probability, floor, region)
    assert result["free_precision"][0] == pytest.approx(3 / 4)
    assert result["free_recall"][0] == pytest.approx(3 / 5)
    # K = 2: a cell is marked only where both samples say floor as well
    two = np.zeros((1, 2, 2, 4), dtype=bool)
    two[0, :, 0, 0] = True            # both agree on (0, 0)
    two[0, 0, 0, 1] = True            # they disagree on (0, 1)
    two[0, :, 1, 2] = True            # both agree on the non-floor (1, 2)
    result = free_calibration(two, probability, floor, region)
    assert result["free_precision"][0] == pytest.approx(1 / 2)
    assert result["free_recall"][0] == pytest.approx(1 / 5)
    # nothing marked: precision is undefined (NaN), recall 0
    result = free_calibration(one, np.zeros((1, 2, 4)), floor, region)
    assert np.isnan(result["free_precision"][0]) and result["free_recall"][0] == 0


def test_all_floor_is_as_precise_as_the_floor_is_common(tmp_path):
    floor = np.zeros((256, 256), dtype=bool)
    floor[40:200, 30:220] = True
    seen = np.zeros((256, 256), dtype=bool)
    seen[150:, 60:200] = True
    observation = Observation(obs_id="o", floor=floor, valid=np.ones((256, 256), dtype=bool),
                              observed_floor=floor & seen, unobserved=~seen, split="test",
                              source="ScanNet")
    data = tmp_path / "release"
    write_release([observation], data)
    out = tmp_path / "evaluation"
    assert main(["evaluate", "--data", str(data), "--method", "all_floor", "--out", str(out),
                 "--quiet"]) == 0
    with open(out / "per_observation.csv") as stream:
        (row,) = list(csv.DictReader(stream))
    region = ~seen
    assert float(row["free_precision"]) == pytest.approx((floor & region).sum() / region.sum())
    assert float(row["free_recall"]) == 1.0
    assert "## Free-space calibration" in (out / "tables.md").read_text()
