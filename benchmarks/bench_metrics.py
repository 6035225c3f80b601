"""Time the vectorised metrics against a per-observation loop baseline (same process).

Scores N = 64 observations with K = 4 samples on the canonical 256 x 256 grid:
``stochastic`` + ``fidelity`` (of sample 0) + ``boundary_variance`` (r = 7). The baseline
loops over observations, samples and sample pairs with plain NumPy boolean reductions and
2-D scipy morphology, the way a first implementation would. Both are checked to agree
before the timings are printed as a speed-up ratio.

Run: ``python benchmarks/bench_metrics.py [--repeats 3] [--seed 0]``
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
from scipy import ndimage

from flatlands import metrics
from flatlands.grid import CAMERA_CELL, GRID_SIZE

N_OBSERVATIONS = 64
N_SAMPLES = 4
RADIUS = metrics.BOUNDARY_RADIUS


def structured_batch(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random rooms with obstacles, a camera wedge, and samples that perturb the floor.

    Returns:
        samples bool ``(N, K, 256, 256)``, floor F* bool ``(N, 256, 256)`` and the
        unobserved region U bool ``(N, 256, 256)`` (every cell valid, so M_eval = U).
    """
    rng = np.random.default_rng(seed)
    size = GRID_SIZE
    rows, cols = np.mgrid[0:size, 0:size]
    floor = np.zeros((N_OBSERVATIONS, size, size), dtype=bool)
    unobserved = np.zeros_like(floor)
    for n in range(N_OBSERVATIONS):
        for _ in range(rng.integers(1, 4)):  # rooms
            top, left = rng.integers(0, size // 2, size=2)
            height, width = rng.integers(size // 4, size, size=2)
            floor[n, top:top + height, left:left + width] = True
        for _ in range(rng.integers(3, 12)):  # furniture
            top, left = rng.integers(0, size, size=2)
            height, width = rng.integers(4, 40, size=2)
            floor[n, top:top + height, left:left + width] = False
        heading = rng.uniform(-np.pi, np.pi)
        bearing = np.arctan2(cols - CAMERA_CELL[1], CAMERA_CELL[0] - rows) - heading
        in_wedge = np.abs(np.angle(np.exp(1j * bearing))) < np.pi / 4
        distance = np.hypot(rows - CAMERA_CELL[0], cols - CAMERA_CELL[1])
        unobserved[n] = ~(in_wedge & (distance > 20) & (distance < rng.uniform(60, 180)))
    samples = np.empty((N_OBSERVATIONS, N_SAMPLES, size, size), dtype=bool)
    for n in range(N_OBSERVATIONS):
        for k in range(N_SAMPLES):
            shift = rng.integers(-3, 4, size=2)
            guess = np.roll(floor[n], tuple(shift), axis=(0, 1))
            noise = ndimage.uniform_filter(rng.random((size, size)), 9) > 0.53
            guess = guess ^ noise
            samples[n, k] = np.where(unobserved[n], guess, floor[n])  # clamp the evidence
    return samples, floor, unobserved


def vectorised(samples: np.ndarray, floor: np.ndarray,
               unobserved: np.ndarray) -> dict[str, np.ndarray]:
    result = metrics.stochastic(samples, floor, unobserved)
    result.update({f"det_{key}": value
                   for key, value in metrics.fidelity(samples[:, 0], floor, unobserved).items()})
    result.update(metrics.boundary_variance(samples, floor, unobserved, radius=RADIUS))
    return result


def _ratio(numerator: float, denominator: float, empty: float) -> float:
    return numerator / denominator if denominator > 0 else empty


def naive(samples: np.ndarray, floor: np.ndarray,
          unobserved: np.ndarray) -> dict[str, np.ndarray]:
    """Per-observation reference: loops over observations, samples and pairs."""
    n_obs, k = samples.shape[:2]
    keys = ("mes", "iou_mean", "iou_best", "var", "det_umr", "det_iou", "det_f1",
            "var_interior", "var_boundary")
    out = {key: np.zeros(n_obs) for key in keys}
    wide = np.ones((2 * RADIUS + 1, 2 * RADIUS + 1), dtype=bool)
    for n in range(n_obs):
        mask, truth = unobserved[n], floor[n] & unobserved[n]
        ious, umrs, f1s = [], [], []
        for j in range(k):
            pred = samples[n, j] & mask
            tp = np.sum(pred & truth)
            fp = np.sum(pred & ~truth)
            fn = np.sum(~pred & truth)
            ious.append(_ratio(tp, tp + fp + fn, 1.0))
            f1s.append(_ratio(2 * tp, 2 * tp + fp + fn, 1.0))
            umrs.append((fp + fn) / mask.sum())
        between = 0.0
        for a in range(k):
            for b in range(k):
                if a != b:
                    inter = np.sum(samples[n, a] & samples[n, b] & mask)
                    union = np.sum((samples[n, a] | samples[n, b]) & mask)
                    between += 1.0 - _ratio(inter, union, 1.0)
        out["mes"][n] = np.mean([1.0 - iou for iou in ious]) - between / (2 * k * (k - 1))
        out["iou_mean"][n], out["iou_best"][n] = np.mean(ious), np.max(ious)
        p = samples[n].mean(axis=0)
        cell_var = p * (1.0 - p)
        out["var"][n] = cell_var[mask].mean()
        out["det_umr"][n], out["det_iou"][n], out["det_f1"][n] = umrs[0], ious[0], f1s[0]
        edge = floor[n] & ~ndimage.binary_erosion(floor[n], np.ones((3, 3), bool),
                                                  border_value=1)
        boundary = ndimage.binary_dilation(edge, wide) & floor[n] & mask
        interior = ndimage.binary_erosion(floor[n], wide, border_value=1) & mask
        out["var_interior"][n] = cell_var[interior].mean() if interior.any() else np.nan
        out["var_boundary"][n] = cell_var[boundary].mean() if boundary.any() else np.nan
    return out


def best_time(function: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    samples, floor, unobserved = structured_batch(args.seed)
    fast, slow = vectorised(samples, floor, unobserved), naive(samples, floor, unobserved)
    for key, expected in slow.items():
        np.testing.assert_allclose(fast[key], expected, rtol=1e-12, atol=1e-12, err_msg=key)
    fast_s = best_time(lambda: vectorised(samples, floor, unobserved), args.repeats)
    slow_s = best_time(lambda: naive(samples, floor, unobserved), args.repeats)
    print(f"N={N_OBSERVATIONS} K={N_SAMPLES} {GRID_SIZE}x{GRID_SIZE} r={RADIUS}, "
          f"best of {args.repeats}; results agree")
    print(f"  mean IoU_b {fast['iou_best'].mean():.3f}, MES {fast['mes'].mean():.3f}, "
          f"Var int/bnd {np.nanmean(fast['var_interior']):.4f}/"
          f"{np.nanmean(fast['var_boundary']):.4f}")
    print(f"  per-observation loop: {slow_s * 1e3:8.1f} ms")
    print(f"  vectorised metrics:   {fast_s * 1e3:8.1f} ms")
    print(f"  speed-up: {slow_s / fast_s:.1f}x")


if __name__ == "__main__":
    main()
