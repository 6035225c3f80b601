"""Free-space calibration: the columns (free_precision, free_recall), the probability
histogram, the free-space curve and the reliability numbers, on hand-worked cases and an
evaluate round trip."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from flatlands.cli import main
from flatlands.evaluation import calibration
from flatlands.evaluation.scoring import free_calibration, score_batch
from flatlands.files import none_to_nan
from flatlands.io.release import write_release
from flatlands.observation import Observation
from flatlands.report.results import load_evaluation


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
    # from P >= 0.9 on: (0,0) and (1,0), both floor
    result = free_calibration(one, probability, floor, region, threshold=0.9)
    assert result["free_precision"][0] == 1.0
    assert result["free_recall"][0] == pytest.approx(2 / 5)
    # nothing marked: precision is undefined (NaN), recall 0
    result = free_calibration(one, np.zeros((1, 2, 4)), floor, region)
    assert np.isnan(result["free_precision"][0]) and result["free_recall"][0] == 0


def _room(tmp_path) -> tuple[Observation, np.ndarray, np.ndarray, object]:
    """A rectangle of floor, its lower part seen: ``(observation, floor, seen, release)``."""
    floor = np.zeros((256, 256), dtype=bool)
    floor[40:200, 30:220] = True
    seen = np.zeros((256, 256), dtype=bool)
    seen[150:, 60:200] = True
    observation = Observation(obs_id="o", floor=floor, valid=np.ones((256, 256), dtype=bool),
                              observed_floor=floor & seen, unobserved=~seen, split="test",
                              source="ScanNet")
    data = tmp_path / "release"
    write_release([observation], data)
    return observation, floor, seen, data


def test_all_floor_is_as_precise_as_the_floor_is_common(tmp_path):
    _, floor, seen, data = _room(tmp_path)
    out = tmp_path / "evaluation"
    assert main(["evaluate", "--data", str(data), "--method", "all_floor", "--out", str(out),
                 "--quiet"]) == 0
    with open(out / "per_observation.csv") as stream:
        (row,) = list(csv.DictReader(stream))
    region = ~seen
    assert float(row["free_precision"]) == pytest.approx((floor & region).sum() / region.sum())
    assert float(row["free_recall"]) == 1.0
    assert "## Free-space calibration" in (out / "tables.md").read_text()


def test_evaluate_scores_the_free_threshold_it_is_given(tmp_path):
    from tests.zoo.test_zoo import _unet_run

    from flatlands.methods import create_method

    observation, floor, seen, data = _room(tmp_path)
    run = _unet_run(tmp_path)
    # the method's own probability, as complete's map uses it
    _, p = create_method("unet", run, conditioning="open").complete_with_probability(
        observation.observed_floor[None], ~seen[None], 1, seed=[0])
    region = ~seen
    rows = {}
    for threshold in ("0.8", "0.5"):
        out = tmp_path / f"t{threshold}"
        assert main(["evaluate", "--data", str(data), "--method", "unet", "--checkpoint",
                     str(run), "--conditioning", "open", "--free-threshold", threshold,
                     "--out", str(out), "--quiet"]) == 0
        with open(out / "per_observation.csv") as stream:
            (rows[threshold],) = list(csv.DictReader(stream))
        marked = (p[0] >= float(threshold)) & region
        recall = (marked & floor).sum() / (floor & region).sum()
        assert float(rows[threshold]["free_recall"]) == pytest.approx(recall)
        run_json = json.loads((out / "run.json").read_text())
        summary = json.loads((out / "summary.json").read_text())
        # only a changed threshold is recorded and named, so earlier runs still resume
        assert ("free_threshold" in run_json) == (threshold != "0.8")
        assert ("[free P >= 0.5]" in summary["method"]) == (threshold == "0.5")
    assert float(rows["0.5"]["free_recall"]) > float(rows["0.8"]["free_recall"])
    # another threshold into the same output is another run: refused
    assert main(["evaluate", "--data", str(data), "--method", "unet", "--checkpoint",
                 str(run), "--conditioning", "open", "--free-threshold", "0.6",
                 "--out", str(tmp_path / "t0.5"), "--quiet"]) == 2


def _four_cells() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P = 0.05 (not floor), 0.5, 0.97 and 1.0 (floor), in one 2 x 2 observation."""
    probability = np.array([[[0.05, 0.5], [0.97, 1.0]]])
    floor = np.array([[[False, True], [True, True]]])
    return probability, floor, np.ones_like(floor)


def test_the_histogram_puts_each_cell_in_its_bin():
    probability, floor, region = _four_cells()
    bins = calibration.histogram(probability, floor, region)
    edges = calibration.PROBABILITY_EDGES
    # 0.05 in [0, 0.1); 0.5 in [0.5, 0.6); 0.97 in [0.95, 0.99); 1.0 in the last bin (P >= 1)
    expected = {edges.index(0.0): (1, 0), edges.index(0.5): (1, 1),
                edges.index(0.95): (1, 1), len(edges) - 1: (1, 1)}
    for i in range(len(edges)):
        cells, floors = expected.get(i, (0, 0))
        assert (bins["cells"][0, i], bins["floor"][0, i]) == (cells, floors)
    assert bins["p_sum"][0, edges.index(0.95)] == pytest.approx(0.97)
    # a float32 7 / 10 (just below 0.7) is on the edge, as P >= 0.7 means for K = 10
    edge = calibration.histogram(np.full((1, 1, 1), 0.7, dtype=np.float32),
                                 np.ones((1, 1, 1), dtype=bool), np.ones((1, 1, 1), dtype=bool))
    assert edge["cells"][0, edges.index(0.7)] == 1
    # cells outside the region are not counted
    region[0, 0, 0] = False
    assert calibration.histogram(probability, floor, region)["cells"][0, 0] == 0


def test_the_free_curve_and_the_reliability_numbers_by_hand():
    probability, floor, region = _four_cells()
    bins = calibration.histogram(probability, floor, region)
    total = {key: bins[key][0].astype(np.float64) for key in calibration.HISTOGRAM_KEYS}
    curve = {point["threshold"]: point for point in calibration.free_curve(total)}
    # t = 0: every cell marked, 3 of 4 floor; t = 0.6: 0.97 and 1.0, both floor, 2 of 3
    # floor cells; t = 1: only the 1.0 cell
    assert (curve[0.0]["precision"], curve[0.0]["recall"]) == (pytest.approx(0.75), 1.0)
    assert (curve[0.6]["precision"], curve[0.6]["recall"]) == (1.0, pytest.approx(2 / 3))
    assert (curve[1.0]["precision"], curve[1.0]["recall"]) == (1.0, pytest.approx(1 / 3))
    # the highest recall at precision >= 0.98: t = 0.1 marks 0.5, 0.97, 1.0 (all floor)
    best = calibration.recall_at_precision(list(curve.values()))
    assert (best["threshold"], best["recall"]) == (0.1, 1.0)
    assert np.isnan(calibration.recall_at_precision(list(curve.values()), 1.5)["recall"])
    # ECE: |0.05 - 0| + |0.5 - 1| + |0.97 - 1| + |1 - 1|, over 4 cells
    numbers = calibration.reliability(total)
    assert numbers["ece"] == pytest.approx((0.05 + 0.5 + 0.03) / 4)
    assert numbers["floor_share"][calibration.PROBABILITY_EDGES.index(0.5)] == 1.0
    assert np.isnan(numbers["mean_p"][calibration.PROBABILITY_EDGES.index(0.2)])


def test_a_samplers_histogram_is_that_of_its_samples_mean():
    rng = np.random.default_rng(0)
    size = 256
    floor = rng.random((size, size)) < 0.7
    seen = np.zeros((size, size), dtype=bool)
    seen[200:, :] = True
    observation = Observation(obs_id="o", floor=floor, valid=np.ones((size, size), dtype=bool),
                              observed_floor=floor & seen, unobserved=~seen)
    samples = rng.random((1, 4, size, size)) < 0.6
    samples[:, :, seen] = floor[seen]
    (record,) = score_batch([observation], samples)
    mean = samples[0].mean(axis=0)[~seen]
    truth = floor[~seen]
    # brute force: K = 4 means are k / 4; 0.25 lies in [0.2, 0.3), 0.75 in [0.7, 0.8)
    for value, lower in ((0.0, 0.0), (0.25, 0.2), (0.5, 0.5), (0.75, 0.7), (1.0, 1.0)):
        i = calibration.PROBABILITY_EDGES.index(lower)
        assert record["pbin"]["cells"][i] == np.sum(mean == value)
        assert record["pbin"]["floor"][i] == np.sum(truth[mean == value])
    assert sum(record["pbin"]["cells"]) == (~seen).sum()


def test_the_report_reads_back_the_histogram_evaluate_wrote(tmp_path):
    floor = np.zeros((256, 256), dtype=bool)
    floor[40:200, 30:220] = True
    seen = np.zeros((256, 256), dtype=bool)
    seen[150:, 60:200] = True
    observations = [Observation(obs_id=f"o{i}", floor=np.roll(floor, 3 * i, axis=1),
                                valid=np.ones((256, 256), dtype=bool),
                                observed_floor=np.roll(floor, 3 * i, axis=1) & seen,
                                unobserved=~seen, split="test", source="ScanNet")
                    for i in range(3)]
    data = tmp_path / "release"
    write_release(observations, data)
    out = tmp_path / "evaluation"
    assert main(["evaluate", "--data", str(data), "--method", "uniform_random", "-K", "4",
                 "--out", str(out), "--quiet"]) == 0
    summary = none_to_nan(json.loads((out / "summary.json").read_text()))
    written = summary["probability"]
    result = load_evaluation(out)
    read = result.summary["probability"]
    assert read["reliability"]["cells"] == written["reliability"]["cells"]
    assert read["recall_at_precision"] == pytest.approx(written["recall_at_precision"],
                                                        nan_ok=True)
    assert result.summary["calibration"] == pytest.approx(summary["calibration"])
    assert sum(read["reliability"]["cells"]) == 3 * (~seen).sum()
    assert "## Free-space curve" in (out / "tables.md").read_text()
