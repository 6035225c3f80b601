"""Tests of flatlands.metrics against hand counts, closed forms and brute-force loops."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from flatlands import metrics

# --------------------------------------------------------------------------- brute force


def brute_counts(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> tuple[int, int, int, int]:
    """TP, FP, FN, TN of one (H, W) map by a loop over cells."""
    tp = fp = fn = tn = 0
    for row in range(pred.shape[0]):
        for col in range(pred.shape[1]):
            if not mask[row, col]:
                continue
            p, g = bool(pred[row, col]), bool(gt[row, col])
            tp += p and g
            fp += p and not g
            fn += g and not p
            tn += not p and not g
    return tp, fp, fn, tn


def brute_iou(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    inter = union = 0
    for row in range(a.shape[0]):
        for col in range(a.shape[1]):
            if mask[row, col]:
                inter += bool(a[row, col]) and bool(b[row, col])
                union += bool(a[row, col]) or bool(b[row, col])
    return 1.0 if union == 0 else inter / union


def brute_fidelity(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    tp, fp, fn, tn = brute_counts(pred, gt, mask)
    region = tp + fp + fn + tn
    return {
        "umr": (fp + fn) / region if region else float("nan"),
        "iou": tp / (tp + fp + fn) if tp + fp + fn else 1.0,
        "f1": 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 1.0,
    }


def brute_cell_variance(samples: np.ndarray, row: int, col: int) -> float:
    p = sum(bool(sample[row, col]) for sample in samples) / len(samples)
    return p * (1.0 - p)


def brute_mean_variance(samples: np.ndarray, region: np.ndarray) -> float:
    values = [brute_cell_variance(samples, row, col)
              for row in range(region.shape[0]) for col in range(region.shape[1])
              if region[row, col]]
    return sum(values) / len(values) if values else float("nan")


def brute_stochastic(samples: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    k = len(samples)
    per_sample = [brute_fidelity(sample, gt, mask) for sample in samples]
    ious = [score["iou"] for score in per_sample]
    to_truth = sum(1.0 - iou for iou in ious) / k
    between = sum(1.0 - brute_iou(samples[a], samples[b], mask)
                  for a in range(k) for b in range(k) if a != b)
    mes = to_truth - (between / (2 * k * (k - 1)) if k > 1 else 0.0)
    best = max(range(k), key=lambda index: (ious[index], -index))
    return {"mes": mes, "iou_mean": sum(ious) / k, "iou_best": ious[best],
            "var": brute_mean_variance(samples, mask), "best_index": best,
            "umr_best": per_sample[best]["umr"], "f1_best": per_sample[best]["f1"]}


def brute_erode(floor: np.ndarray, width: int) -> np.ndarray:
    """Erosion by explicit windows; cells outside the canvas count as floor."""
    half, (height, cols) = width // 2, floor.shape
    out = np.zeros_like(floor, dtype=bool)
    for row in range(height):
        for col in range(cols):
            out[row, col] = all(
                floor[r, c]
                for r in range(row - half, row + half + 1)
                for c in range(col - half, col + half + 1)
                if 0 <= r < height and 0 <= c < cols
            )
    return out


def brute_dilate(maps: np.ndarray, width: int) -> np.ndarray:
    half, (height, cols) = width // 2, maps.shape
    out = np.zeros_like(maps, dtype=bool)
    for row in range(height):
        for col in range(cols):
            out[row, col] = any(
                maps[r, c]
                for r in range(row - half, row + half + 1)
                for c in range(col - half, col + half + 1)
                if 0 <= r < height and 0 <= c < cols
            )
    return out


def brute_boundary_variance(samples: np.ndarray, floor: np.ndarray, unobserved: np.ndarray,
                            radius: int) -> dict[str, float]:
    width = 2 * radius + 1
    edge = floor & ~brute_erode(floor, 3)
    boundary = brute_dilate(edge, width) & floor & unobserved
    interior = brute_erode(floor, width) & unobserved
    return {"var_interior": brute_mean_variance(samples, interior),
            "var_boundary": brute_mean_variance(samples, boundary),
            "n_interior": int(interior.sum()), "n_boundary": int(boundary.sum())}


def brute_multi_solution(samples: np.ndarray, solutions: np.ndarray,
                         mask: np.ndarray) -> dict[str, float]:
    distances = [[1.0 - brute_iou(sample, solution, mask) for solution in solutions]
                 for sample in samples]
    d_pg = sum(min(row) for row in distances) / len(samples)
    nearest = [min(distances[k][j] for k in range(len(samples))) for j in range(len(solutions))]
    d_gp = sum(nearest) / len(solutions)
    k = len(samples)
    pairs = [1.0 - brute_iou(samples[a], samples[b], mask)
             for a in range(k) for b in range(k) if a != b]
    return {"d_pg": d_pg, "d_gp": d_gp, "d_sym": (d_pg + d_gp) / 2,
            "coverage": sum(d < 0.1 for d in nearest) / len(solutions),
            "diversity": sum(pairs) / len(pairs) if pairs else 0.0}


# --------------------------------------------------------------------------- random data


def structured_floor(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Floor maps: a full canvas with a few rectangular obstacles (so edges and interiors)."""
    *lead, height, width = shape
    floor = np.ones(shape, dtype=bool)
    for index in np.ndindex(*lead):
        for _ in range(rng.integers(1, 4)):
            top, left = rng.integers(0, height), rng.integers(0, width)
            floor[(*index, slice(top, top + rng.integers(1, 5)),
                   slice(left, left + rng.integers(1, 5)))] = False
    return floor


def random_batch(seed: int, n: int = 3, k: int = 4, height: int = 16, width: int = 16,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(samples (N, K, H, W), floor (N, H, W), eval_mask (N, H, W)); samples are the floor
    with random cells flipped, so IoUs are neither trivial nor all alike."""
    rng = np.random.default_rng(seed)
    floor = structured_floor(rng, (n, height, width))
    flips = rng.random((n, k, height, width)) < rng.uniform(0.05, 0.4, size=(n, k, 1, 1))
    samples = floor[:, None] ^ flips
    eval_mask = rng.random((n, height, width)) < 0.7
    return samples, floor, eval_mask


SHAPES = [(16, 16), (7, 9)]  # 7 x 9 = 63 cells exercises the partial packed word


# --------------------------------------------------------------------------- hand-worked


def test_confusion_counts_hand_worked() -> None:
    pred = np.array([[[1, 1, 0, 0],
                      [1, 0, 0, 0],
                      [0, 0, 1, 1],
                      [1, 1, 1, 1]]], dtype=bool)
    gt = np.array([[[1, 0, 1, 0],
                    [1, 1, 0, 0],
                    [0, 0, 1, 0],
                    [0, 0, 0, 0]]], dtype=bool)
    eval_mask = np.array([[[1, 1, 1, 1],
                           [1, 1, 1, 1],
                           [1, 1, 1, 1],
                           [0, 0, 0, 0]]], dtype=bool)  # last row is outside M_eval
    # On M_eval: TP at (0,0),(1,0),(2,2); FP at (0,1),(2,3); FN at (0,2),(1,1); TN the other 5.
    counts = metrics.confusion_counts(pred, gt, eval_mask)
    assert {key: value.tolist() for key, value in counts.items()} == {
        "tp": [3], "fp": [2], "fn": [2], "tn": [5]}
    assert all(value.dtype == np.int64 for value in counts.values())
    scores = metrics.fidelity(pred, gt, eval_mask)
    np.testing.assert_allclose(scores["umr"], [4 / 12])
    np.testing.assert_allclose(scores["iou"], [3 / 7])
    np.testing.assert_allclose(scores["f1"], [6 / 10])


def test_confusion_counts_broadcast_over_samples() -> None:
    samples, floor, eval_mask = random_batch(1)
    counts = metrics.confusion_counts(samples, floor, eval_mask)
    assert counts["tp"].shape == samples.shape[:2]
    for n, k in itertools.product(range(samples.shape[0]), range(samples.shape[1])):
        expected = brute_counts(samples[n, k], floor[n], eval_mask[n])
        assert tuple(int(counts[key][n, k]) for key in ("tp", "fp", "fn", "tn")) == expected


def test_empty_set_convention() -> None:
    empty = np.zeros((1, 4, 4), dtype=bool)
    eval_mask = np.ones((1, 4, 4), dtype=bool)
    scores = metrics.fidelity(empty, empty, eval_mask)
    assert scores["iou"].tolist() == [1.0]
    assert scores["f1"].tolist() == [1.0]
    assert scores["umr"].tolist() == [0.0]
    assert float(metrics.jaccard_distance(empty[0], empty[0], eval_mask[0])) == 0.0
    # Floor outside M_eval only is still "no floor" for the metric.
    outside = np.zeros((1, 4, 4), dtype=bool)
    outside[0, 0, 0] = True
    partial_mask = ~outside
    assert metrics.fidelity(outside, empty, partial_mask)["iou"].tolist() == [1.0]
    samples = np.zeros((1, 3, 4, 4), dtype=bool)
    result = metrics.stochastic(samples, empty, eval_mask)
    assert result["mes"].tolist() == [0.0]
    assert result["iou_best"].tolist() == [1.0]
    assert result["var"].tolist() == [0.0]
    assert metrics.micro_iou(empty, empty, eval_mask) == 1.0


def test_one_empty_side_gives_distance_one() -> None:
    floor = np.zeros((1, 4, 4), dtype=bool)
    floor[0, :2] = True
    empty = np.zeros_like(floor)
    eval_mask = np.ones_like(floor)
    assert float(metrics.jaccard_distance(floor, empty, eval_mask)[0]) == 1.0
    scores = metrics.fidelity(empty, floor, eval_mask)
    assert scores["iou"].tolist() == [0.0]
    assert scores["f1"].tolist() == [0.0]
    np.testing.assert_allclose(scores["umr"], [0.5])


def test_umr_is_nan_for_empty_eval_mask() -> None:
    maps = np.ones((1, 4, 4), dtype=bool)
    scores = metrics.fidelity(maps, maps, np.zeros_like(maps))
    assert np.isnan(scores["umr"][0])
    assert scores["iou"][0] == 1.0
    assert np.isnan(metrics.stochastic(maps[:, None], maps, np.zeros_like(maps))["var"][0])


def test_single_sample_reduces_to_deterministic() -> None:
    samples, floor, eval_mask = random_batch(2, k=1)
    result = metrics.stochastic(samples, floor, eval_mask)
    scores = metrics.fidelity(samples[:, 0], floor, eval_mask)
    np.testing.assert_allclose(result["mes"], 1.0 - scores["iou"])
    np.testing.assert_array_equal(result["var"], np.zeros(3))
    np.testing.assert_array_equal(result["iou_mean"], result["iou_best"])
    np.testing.assert_array_equal(result["best_index"], np.zeros(3, dtype=np.int64))
    np.testing.assert_allclose(result["umr_best"], scores["umr"])
    np.testing.assert_allclose(result["f1_best"], scores["f1"])


def _row_maps(cells: list[set[int]], width: int = 10) -> np.ndarray:
    maps = np.zeros((len(cells), 1, width), dtype=bool)
    for index, chosen in enumerate(cells):
        maps[index, 0, sorted(chosen)] = True
    return maps


def test_mes_hand_computed_two_and_three_samples() -> None:
    # One row of 10 cells; the last two lie outside M_eval and hold conflicting junk.
    eval_mask = np.zeros((1, 1, 10), dtype=bool)
    eval_mask[0, 0, :8] = True
    gt = _row_maps([{0, 1, 2, 3, 9}])
    y1, y2, y3 = {0, 1, 2, 8}, {2, 3, 4, 5, 9}, {8}
    # d(Y1, F*) = 1 - 3/4 = 1/4; d(Y2, F*) = 1 - 2/6 = 2/3; d(Y1, Y2) = 1 - 1/6 = 5/6;
    # Y3 is empty on M_eval: d(Y3, anything non-empty) = 1.
    two = _row_maps([y1, y2])[None]
    mes_two = (1 / 4 + 2 / 3) / 2 - (2 * 5 / 6) / (2 * 2 * 1)
    result = metrics.stochastic(two, gt, eval_mask)
    np.testing.assert_allclose(result["mes"], [mes_two])
    np.testing.assert_allclose(mes_two, 1 / 24)
    np.testing.assert_allclose(result["iou_mean"], [(3 / 4 + 2 / 6) / 2])
    np.testing.assert_allclose(result["iou_best"], [3 / 4])
    three = _row_maps([y1, y2, y3])[None]
    mes_three = (1 / 4 + 2 / 3 + 1) / 3 - 2 * (5 / 6 + 1 + 1) / (2 * 3 * 2)
    np.testing.assert_allclose(metrics.stochastic(three, gt, eval_mask)["mes"], [mes_three])
    np.testing.assert_allclose(mes_three, 1 / 6)
    expected_pairs = np.array([[0, 5 / 6, 1], [5 / 6, 0, 1], [1, 1, 0]])
    np.testing.assert_allclose(metrics.pairwise_jaccard_distances(three, eval_mask)[0],
                               expected_pairs)


def test_variance_closed_form() -> None:
    samples = np.zeros((1, 4, 1, 3), dtype=bool)
    samples[0, 0, 0, 0] = True  # cell 0: 1 of 4 samples say floor -> p(1-p) = 3/16
    samples[0, :, 0, 1] = True  # cell 1: all agree -> 0
    samples[0, :2, 0, 2] = True  # cell 2: 2 of 4 -> 1/4, but outside M_eval
    gt = np.zeros((1, 1, 3), dtype=bool)
    only_cell0 = np.array([[[True, False, False]]])
    np.testing.assert_allclose(metrics.stochastic(samples, gt, only_cell0)["var"], [0.1875])
    two_cells = np.array([[[True, True, False]]])
    np.testing.assert_allclose(metrics.stochastic(samples, gt, two_cells)["var"], [0.09375])
    all_cells = np.ones((1, 1, 3), dtype=bool)
    np.testing.assert_allclose(metrics.stochastic(samples, gt, all_cells)["var"],
                               [(0.1875 + 0.25) / 3])


def test_best_index_first_on_ties() -> None:
    gt = _row_maps([{0, 1}], width=4)
    eval_mask = np.ones((1, 1, 4), dtype=bool)
    samples = _row_maps([{0}, {0, 1, 2}, {1}, {0, 1}], width=4)[None]
    # IoUs: 1/2, 2/3, 1/2, 1 -> best is index 3; then a tie between 0 and 2 only.
    assert metrics.stochastic(samples, gt, eval_mask)["best_index"].tolist() == [3]
    tied = _row_maps([{3}, {0}, {1}], width=4)[None]
    assert metrics.stochastic(tied, gt, eval_mask)["best_index"].tolist() == [1]


def test_micro_iou_hand_count() -> None:
    pred = np.zeros((2, 2, 2), dtype=bool)
    gt = np.zeros((2, 2, 2), dtype=bool)
    pred[0] = [[1, 1], [0, 0]]
    gt[0] = [[1, 0], [0, 0]]  # TP 1, FP 1
    pred[1] = [[0, 0], [0, 1]]
    gt[1] = [[1, 1], [0, 1]]  # TP 1, FN 2
    eval_mask = np.ones((2, 2, 2), dtype=bool)
    assert metrics.micro_iou(pred, gt, eval_mask) == pytest.approx(2 / 5)
    per_observation = metrics.fidelity(pred, gt, eval_mask)["iou"]
    np.testing.assert_allclose(per_observation, [1 / 2, 1 / 3])  # macro mean would be 5/12
    eval_mask[1, 0, 0] = False  # removes one FN
    assert metrics.micro_iou(pred, gt, eval_mask) == pytest.approx(2 / 4)


def test_mean_std() -> None:
    mean, std = metrics.mean_std(np.array([1.0, np.nan, 3.0, 2.0]))
    assert mean == pytest.approx(2.0)
    assert std == pytest.approx(np.sqrt(2 / 3))
    nan_mean, nan_std = metrics.mean_std(np.array([np.nan, np.nan]))
    assert np.isnan(nan_mean) and np.isnan(nan_std)
    assert all(np.isnan(metrics.mean_std(np.array([]))))


@pytest.mark.parametrize("width", [1, 3, 5, 15])
def test_square_morphology_matches_brute_force(width: int) -> None:
    maps = np.random.default_rng(width).random((2, 7, 9)) < 0.8  # width 15 > the 7 x 9 map
    eroded, dilated = metrics.erode_square(maps, width), metrics.dilate_square(maps, width)
    for n in range(2):
        np.testing.assert_array_equal(eroded[n], brute_erode(maps[n], width))
        np.testing.assert_array_equal(dilated[n], brute_dilate(maps[n], width))
    with pytest.raises(ValueError, match="odd"):
        metrics.erode_square(maps, 4)


def test_boundary_sets_hand_worked() -> None:
    floor = np.ones((1, 7, 7), dtype=bool)
    floor[0, 3, 3] = False
    unobserved = np.ones_like(floor)
    interior, boundary = metrics.boundary_sets(floor, unobserved, radius=1)
    # Interior: cells whose 3 x 3 window misses the hole (the canvas edge is floor).
    expected_interior = np.ones((7, 7), dtype=bool)
    expected_interior[2:5, 2:5] = False
    np.testing.assert_array_equal(interior[0], expected_interior)
    # Edge: the 8 neighbours of the hole; dilated by 3 x 3 -> the 5 x 5 around it, minus it.
    expected_boundary = np.zeros((7, 7), dtype=bool)
    expected_boundary[1:6, 1:6] = True
    expected_boundary[3, 3] = False
    np.testing.assert_array_equal(boundary[0], expected_boundary)
    # A map that is all floor has no edge at all (border convention) and is all interior.
    full = np.ones((1, 7, 7), dtype=bool)
    interior_full, boundary_full = metrics.boundary_sets(full, unobserved, radius=3)
    assert interior_full.all() and not boundary_full.any()


def test_boundary_variance_hand_worked() -> None:
    floor = np.ones((1, 7, 7), dtype=bool)
    floor[0, 3, 3] = False
    unobserved = np.ones_like(floor)
    samples = np.repeat(floor[:, None], 2, axis=1)
    samples[0, 1, 0, 0] = False  # interior cell, p = 1/2
    samples[0, 1, 2, 2] = False  # boundary cell, p = 1/2
    samples[0, 1, 3, 3] = True  # non-floor: in neither set
    result = metrics.boundary_variance(samples, floor, unobserved, radius=1)
    np.testing.assert_allclose(result["var_interior"], [0.25 / 40])
    np.testing.assert_allclose(result["var_boundary"], [0.25 / 24])
    assert result["n_interior"].tolist() == [40] and result["n_boundary"].tolist() == [24]
    empty = metrics.boundary_variance(samples, floor, np.zeros_like(floor), radius=1)
    assert np.isnan(empty["var_interior"][0]) and np.isnan(empty["var_boundary"][0])


def test_multi_solution_hand_worked() -> None:
    eval_mask = np.ones((1, 10), dtype=bool)
    solutions = _row_maps([set(range(10)), {0, 1, 2, 3, 4}])
    samples = _row_maps([set(range(9)), {0, 1}])
    # D = [[1 - 9/10, 1 - 5/9], [1 - 2/10, 1 - 2/5]] = [[0.1, 4/9], [0.8, 0.6]].
    result = metrics.multi_solution(samples, solutions, eval_mask)
    assert result["d_pg"] == pytest.approx((0.1 + 0.6) / 2)
    assert result["d_gp"] == pytest.approx((0.1 + 4 / 9) / 2)
    assert result["d_sym"] == pytest.approx(((0.1 + 0.6) / 2 + (0.1 + 4 / 9) / 2) / 2)
    assert result["coverage"] == 0.0  # 0.1 is not < 0.1
    assert result["diversity"] == pytest.approx(1 - 2 / 9)
    exact = metrics.multi_solution(solutions[:1], solutions, eval_mask)
    assert exact["coverage"] == 0.5 and exact["diversity"] == 0.0 and exact["d_pg"] == 0.0


# --------------------------------------------------------------------------- brute-force checks


@pytest.mark.parametrize("shape", SHAPES)
def test_fidelity_matches_brute_force(shape: tuple[int, int]) -> None:
    samples, floor, eval_mask = random_batch(3, height=shape[0], width=shape[1])
    scores = metrics.fidelity(samples[:, 0], floor, eval_mask)
    per_sample = metrics.per_sample_fidelity(samples, floor, eval_mask)
    for n in range(samples.shape[0]):
        expected = brute_fidelity(samples[n, 0], floor[n], eval_mask[n])
        for key in ("umr", "iou", "f1"):
            assert scores[key][n] == pytest.approx(expected[key])
        for k in range(samples.shape[1]):
            expected_k = brute_fidelity(samples[n, k], floor[n], eval_mask[n])
            for key in ("umr", "iou", "f1"):
                assert per_sample[key][n, k] == pytest.approx(expected_k[key])


@pytest.mark.parametrize("shape", SHAPES)
def test_stochastic_matches_brute_force(shape: tuple[int, int]) -> None:
    samples, floor, eval_mask = random_batch(4, height=shape[0], width=shape[1])
    samples[0, 2] = samples[0, 1]  # duplicated samples: a tie and a zero distance
    result = metrics.stochastic(samples, floor, eval_mask)
    distances = metrics.pairwise_jaccard_distances(samples, eval_mask)
    for n in range(samples.shape[0]):
        expected = brute_stochastic(samples[n], floor[n], eval_mask[n])
        for key, value in expected.items():
            assert result[key][n] == pytest.approx(value), key
        for a, b in itertools.product(range(samples.shape[1]), repeat=2):
            assert distances[n, a, b] == pytest.approx(
                1.0 - brute_iou(samples[n, a], samples[n, b], eval_mask[n]))
    assert result["best_index"].dtype == np.int64


@pytest.mark.parametrize(("shape", "radius"), [((16, 16), 2), ((16, 16), 7), ((7, 9), 1)])
def test_boundary_variance_matches_brute_force(shape: tuple[int, int], radius: int) -> None:
    samples, floor, unobserved = random_batch(5, height=shape[0], width=shape[1])
    result = metrics.boundary_variance(samples, floor, unobserved, radius=radius)
    for n in range(samples.shape[0]):
        expected = brute_boundary_variance(samples[n], floor[n], unobserved[n], radius)
        for key, value in expected.items():
            np.testing.assert_allclose(result[key][n], value, err_msg=key)
    assert np.isfinite(result["var_boundary"]).all()  # the obstacles always give an edge


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("k", [1, 4])
def test_multi_solution_matches_brute_force(shape: tuple[int, int], k: int) -> None:
    samples, floor, eval_mask = random_batch(6, n=1, k=k, height=shape[0], width=shape[1])
    rng = np.random.default_rng(60)
    solutions = floor[0][None] ^ (rng.random((3, *shape)) < np.array([0.0, 0.02, 0.3])[:, None,
                                                                                       None])
    samples = np.concatenate([solutions[:1], samples[0]])[:k]  # one exact match
    result = metrics.multi_solution(samples, solutions, eval_mask[0])
    expected = brute_multi_solution(samples, solutions, eval_mask[0])
    assert result == pytest.approx(expected)
    assert result["coverage"] >= 1 / 3


def test_best_of_k_curve() -> None:
    samples, floor, eval_mask = random_batch(7, n=5, k=6)
    curve = metrics.best_of_k_curve(samples, floor, eval_mask)
    assert curve.shape == (5, 6)
    assert (np.diff(curve, axis=1) >= 0).all()
    np.testing.assert_allclose(curve[:, -1], metrics.stochastic(samples, floor, eval_mask)[
        "iou_best"])
    for n in range(5):
        for k in range(6):
            best = max(brute_iou(samples[n, j], floor[n], eval_mask[n]) for j in range(k + 1))
            assert curve[n, k] == pytest.approx(best)


# --------------------------------------------------------------------------- invariances


def test_cells_outside_eval_mask_never_matter() -> None:
    samples, floor, eval_mask = random_batch(8)
    rng = np.random.default_rng(80)
    outside = ~eval_mask
    flipped_samples = samples ^ (rng.random(samples.shape) < 0.5) & outside[:, None]
    flipped_floor = floor ^ (rng.random(floor.shape) < 0.5) & outside
    assert (flipped_samples != samples).any() and (flipped_floor != floor).any()
    for function in (metrics.stochastic, metrics.per_sample_fidelity):
        before, after = function(samples, floor, eval_mask), function(flipped_samples,
                                                                       flipped_floor, eval_mask)
        for key in before:
            np.testing.assert_array_equal(before[key], after[key], err_msg=key)
    before, after = (metrics.fidelity(samples[:, 0], floor, eval_mask),
                     metrics.fidelity(flipped_samples[:, 0], flipped_floor, eval_mask))
    for key in before:
        np.testing.assert_array_equal(before[key], after[key])
    np.testing.assert_array_equal(metrics.pairwise_jaccard_distances(samples, eval_mask),
                                  metrics.pairwise_jaccard_distances(flipped_samples, eval_mask))
    np.testing.assert_array_equal(metrics.best_of_k_curve(samples, floor, eval_mask),
                                  metrics.best_of_k_curve(flipped_samples, flipped_floor,
                                                          eval_mask))
    assert metrics.micro_iou(samples[:, 0], floor, eval_mask) == metrics.micro_iou(
        flipped_samples[:, 0], flipped_floor, eval_mask)
    solutions = samples[1]  # any stack scored on observation 0's mask
    flipped_solutions = solutions ^ (rng.random(solutions.shape) < 0.5) & outside[0]
    assert metrics.multi_solution(samples[0], solutions, eval_mask[0]) == \
        metrics.multi_solution(flipped_samples[0], flipped_solutions, eval_mask[0])
    # The boundary study is on U: samples outside U (here eval_mask) never matter.
    np.testing.assert_equal(metrics.boundary_variance(samples, floor, eval_mask, radius=2),
                            metrics.boundary_variance(flipped_samples, floor, eval_mask,
                                                      radius=2))


def test_torch_tensors_match_numpy() -> None:
    samples, floor, eval_mask = random_batch(9)
    tensors = [torch.from_numpy(values) for values in (samples, floor, eval_mask)]
    as_float = [tensor.float().requires_grad_(False) for tensor in tensors]
    expected = metrics.stochastic(samples, floor, eval_mask)
    for inputs in (tensors, as_float):
        result = metrics.stochastic(*inputs)
        for key in expected:
            np.testing.assert_array_equal(result[key], expected[key])
            assert isinstance(result[key], np.ndarray)
    np.testing.assert_array_equal(metrics.fidelity(tensors[0][:, 0], *tensors[1:])["iou"],
                                  metrics.fidelity(samples[:, 0], floor, eval_mask)["iou"])
    np.testing.assert_equal(metrics.boundary_variance(*tensors, radius=2),
                            metrics.boundary_variance(samples, floor, eval_mask, radius=2))
    assert metrics.mean_std(torch.tensor([1.0, 3.0])) == (2.0, 1.0)


def test_numeric_maps_read_as_binary() -> None:
    samples, floor, eval_mask = random_batch(10)
    as_png = [values.astype(np.uint8) * 255 for values in (samples, floor, eval_mask)]
    expected = metrics.stochastic(samples, floor, eval_mask)
    result = metrics.stochastic(*as_png)
    for key in expected:
        np.testing.assert_array_equal(result[key], expected[key])


def test_a_probability_of_exactly_one_half_is_floor() -> None:
    """SPEC: a probability map is floor where P >= 0.5, so 0.5 itself is floor."""
    values = np.array([0.0, 0.4999, 0.5, 0.5001, 1.0])
    np.testing.assert_array_equal(metrics.as_binary(values), [False, False, True, True, True])
    np.testing.assert_array_equal(metrics.as_binary(torch.tensor(values, dtype=torch.float32)),
                                  [False, False, True, True, True])
    # scored: a half-probability sample over a floor cell is a hit
    sample = np.full((1, 1, 1, 2), 0.5)
    floor = np.array([[[True, False]]])
    region = np.ones((1, 1, 2), dtype=bool)
    assert metrics.fidelity(sample[:, 0], floor, region)["iou"][0] == 0.5


def test_popcount_fallback_without_bitwise_count(monkeypatch: pytest.MonkeyPatch) -> None:
    samples, floor, eval_mask = random_batch(12, height=7, width=9)
    expected = metrics.stochastic(samples, floor, eval_mask)
    if hasattr(np, "bitwise_count"):
        monkeypatch.delattr(np, "bitwise_count")  # the NumPy < 2.0 lookup-table path
    result = metrics.stochastic(samples, floor, eval_mask)
    for key in expected:
        np.testing.assert_array_equal(result[key], expected[key])


def test_shape_errors() -> None:
    samples, floor, eval_mask = random_batch(11)
    with pytest.raises(ValueError, match="4 dimensions"):
        metrics.stochastic(samples[:, 0], floor, eval_mask)
    with pytest.raises(ValueError, match="gt"):
        metrics.stochastic(samples, floor[:2], eval_mask)
    with pytest.raises(ValueError, match="eval_mask"):
        metrics.fidelity(samples[:, 0], floor, eval_mask[:, :8])
    with pytest.raises(ValueError, match="radius"):
        metrics.boundary_variance(samples, floor, eval_mask, radius=-1)
    with pytest.raises(ValueError, match="solutions"):
        metrics.multi_solution(samples[0], samples[1][:, :8], eval_mask[0])
