"""End to end: a hand-built release, the four naive methods, figures checked by hand.

The observations are axis-aligned rectangles: a room (F*), an observed rectangle O and a
full valid canvas. With O a rectangle and V the whole canvas, the nearest cell outside U of
an unobserved cell is its coordinate clamped into O, so NN propagation has a closed form.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from flatlands.cli import main
from flatlands.io.release import write_release
from flatlands.methods import observation_seed
from flatlands.observation import Observation

from .layouts import LAYOUTS, SIZE
from .layouts import make_observation as _observation


def _counts(pred: np.ndarray, gt: np.ndarray, region: np.ndarray) -> tuple[int, int, int, int]:
    tp = int((pred & gt & region).sum())
    fp = int((pred & ~gt & region).sum())
    fn = int((~pred & gt & region).sum())
    return tp, fp, fn, int(region.sum())


def _iou(pred, gt, region) -> float:
    tp, fp, fn, _ = _counts(pred, gt, region)
    return 1.0 if tp + fp + fn == 0 else tp / (tp + fp + fn)


def _expected_fidelity(pred, obs) -> dict[str, float]:
    region = obs.unobserved & obs.valid
    tp, fp, fn, n = _counts(pred, obs.floor, region)
    both_empty = tp + fp + fn == 0
    return {"umr": (fp + fn) / n, "iou": 1.0 if both_empty else tp / (tp + fp + fn),
            "f1": 1.0 if both_empty else 2 * tp / (2 * tp + fp + fn)}


def _nn_completion(obs: Observation, layout) -> np.ndarray:
    """Closed form: clamp every cell into the observed rectangle and copy F_obs there."""
    seen_rows, seen_cols = layout[5], layout[6]
    rows = np.clip(np.arange(SIZE), seen_rows[0], seen_rows[1] - 1)
    cols = np.clip(np.arange(SIZE), seen_cols[0], seen_cols[1] - 1)
    return obs.observed_floor[np.ix_(rows, cols)]


def _expected_completions(method: str, obs: Observation, layout, samples: int) -> np.ndarray:
    """bool (K, H, W) completions computed without the toolkit's methods."""
    if method == "all_floor":
        raw = np.ones((1, SIZE, SIZE), dtype=bool)
    elif method == "all_obstacle":
        raw = np.zeros((1, SIZE, SIZE), dtype=bool)
    elif method == "nn_propagation":
        raw = _nn_completion(obs, layout)[None]
    else:  # uniform_random: Bernoulli(0.5) from the observation's documented seed
        rng = np.random.default_rng(observation_seed(0, obs.obs_id))
        raw = rng.random((samples, SIZE, SIZE)) < 0.5
    raw = np.broadcast_to(raw, (samples, SIZE, SIZE))
    return obs.observed_floor | (obs.unobserved & raw)


def _read_csv(path: Path) -> dict[str, dict[str, str]]:
    with path.open() as stream:
        return {row["obs_id"]: row for row in csv.DictReader(stream)}


@pytest.mark.parametrize(
    ("method", "samples"),
    [("all_obstacle", 1), ("all_floor", 1), ("nn_propagation", 1), ("uniform_random", 4)],
)
def test_naive_methods_match_hand_computed_figures(release, tmp_path, method, samples):
    out = tmp_path / method
    status = main(["evaluate", "--data", str(release), "--method", method, "--samples",
                   str(samples), "--out", str(out), "--batch-size", "4", "--quiet"])
    assert status == 0
    rows = _read_csv(out / "per_observation.csv")
    test_layouts = [layout for layout in LAYOUTS if layout[1] == "test"]
    assert sorted(rows) == sorted(layout[0] for layout in test_layouts)  # train excluded

    expected_iou = {"ID": [], "OOD": []}
    for layout in test_layouts:
        obs = _observation(layout)
        row = rows[obs.obs_id]
        region = obs.unobserved & obs.valid
        completions = _expected_completions(method, obs, layout, samples)
        first = _expected_fidelity(completions[0], obs)
        for name in ("umr", "iou", "f1"):
            assert float(row[name]) == pytest.approx(first[name], abs=1e-12), (obs.obs_id, name)
        ious = [_iou(c, obs.floor, region) for c in completions]
        distances = [[1 - _iou(a, b, region) for b in completions] for a in completions]
        mes = np.mean([1 - v for v in ious])
        if samples > 1:
            mes -= sum(distances[k][j] for k in range(samples) for j in range(samples)
                       if k != j) / (2 * samples * (samples - 1))
        p = completions.mean(axis=0)
        assert float(row["iou_best"]) == pytest.approx(max(ious), abs=1e-12)
        assert float(row["iou_mean"]) == pytest.approx(np.mean(ious), abs=1e-12)
        assert float(row["mes"]) == pytest.approx(mes, abs=1e-12)
        assert float(row["var"]) == pytest.approx((p * (1 - p))[region].mean(), abs=1e-12)
        r = obs.observed_floor.sum() / obs.floor.sum()
        prevalence = (obs.floor & region).sum() / region.sum()
        assert float(row["r_cond"]) == pytest.approx(r, abs=1e-12)
        assert float(row["floor_prevalence"]) == pytest.approx(prevalence, abs=1e-12)
        assert row["tier"] == ("easy" if r > 0.2 else "learnable" if r >= 0.1 else "below_release")
        assert int(row["hard"]) == int(r <= 0.2 and prevalence < 0.5)
        assert int(row["ood"]) == int(layout[2] == "ScanNet++")
        best = completions[int(np.argmax(ious))]
        expected_iou["OOD" if obs.ood else "ID"].append(
            max(ious) if samples > 1 else _expected_fidelity(best, obs)["iou"])

    summary = json.loads((out / "summary.json").read_text())
    for group, values in expected_iou.items():
        mean, std = summary["fidelity"][group]["iou"]
        assert mean == pytest.approx(np.mean(values), abs=1e-12)
        assert std == pytest.approx(np.std(values), abs=1e-12)
    tables = (out / "tables.md").read_text()
    assert f"{np.mean(expected_iou['ID']):.3f}" in tables
    for title in ("Fidelity", "Stochastic calibration", "First-sample fidelity", "Per tier",
                  "Per source", "Hard subset", "K-sensitivity", "Boundary variance"):
        assert f"## {title}" in tables


def test_layouts_cover_tiers_and_hard_subset():
    ratios = []
    for layout in LAYOUTS[:6]:
        obs = _observation(layout)
        region = obs.unobserved & obs.valid
        ratios.append((obs.observed_floor.sum() / obs.floor.sum(),
                       (obs.floor & region).sum() / region.sum()))
    assert any(r > 0.2 for r, _ in ratios)
    assert any(0.1 <= r <= 0.2 for r, _ in ratios)
    assert any(r <= 0.2 and p < 0.5 for r, p in ratios)


def test_an_empty_split_says_which_splits_the_data_has(tmp_path, capsys):
    """A small build can put every scene in train: the error counts the splits it has and
    names --split all."""
    train_only = [_observation(layout) for layout in LAYOUTS if layout[1] == "train"]
    write_release(train_only, tmp_path / "release")
    argv = ["evaluate", "--data", str(tmp_path / "release"), "--method", "all_floor",
            "--out", str(tmp_path / "out"), "--quiet"]
    assert main(argv) == 2
    error = capsys.readouterr().err
    assert f"no observations to evaluate (split 'test'); it has {len(train_only)} in train: " \
           "--split all scores every split" in error
    assert main([*argv, "--split", "all"]) == 0
