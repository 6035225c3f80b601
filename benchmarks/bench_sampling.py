"""Stochastic samplers: batched vs sequential latency, and sample quality against steps.

**latency** — per-observation wall time of drawing K = 4 samples (paper steps: DDIM 50,
Heun 50, Heun 25; guidance s = 2) with the batched sampler (the K samples and the guided
and null passes of every observation in one forward per solver stage) against the
sequential reference (one sample and one pass per forward), measured in the same process on
the same observations; both draw the same samples (checked). Models come from
``--runs DIR`` (``DIR/<method>`` training runs) or, without it, are freshly initialised at
the ``cpu`` preset (speed does not depend on the weights).

**quality** — with ``--runs`` and ``--data``: MES and best-of-K IoU (IoU_b) against the
sampler steps (``--steps 5 10 25 50``) on the test split (``--every K``: every K-th
observation; ``--limit N``: the first N), through :func:`flatlands.evaluation.sweep.sweep`
(one resumable evaluation per step count under ``--out``), and a figure
``OUT/steps_quality.png``.

Run::

    python benchmarks/bench_sampling.py latency [--runs /work/runs] [--observations 4]
    python benchmarks/bench_sampling.py quality --runs /work/runs --data STORE \\
        --every 7 --out evals/steps
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from flatlands.methods import create_method
from flatlands.methods.samplers import SamplerMethod
from flatlands.training.checkpoint import save_model
from flatlands.training.config import TrainConfig
from flatlands.training.loop import build_objective

METHODS: tuple[str, ...] = ("diffusion", "flow_matching", "fm_xattn")


def evidence(count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Canonical 256 x 256 evidence: a room seen through a 90-degree wedge from the camera
    cell (192, 128), heading up; bool ``(count, 256, 256)`` F_obs and U."""
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[0:256, 0:256]
    bearing = np.degrees(np.arctan2(cols - 128, 192 - rows))
    distance = np.hypot(rows - 192, cols - 128)
    observed_floor = np.zeros((count, 256, 256), dtype=bool)
    unobserved = np.zeros((count, 256, 256), dtype=bool)
    for index in range(count):
        top, left = rng.integers(10, 80, 2)
        floor = np.zeros((256, 256), dtype=bool)
        floor[top:240, left:256 - left // 2] = True
        seen = (np.abs(bearing) <= 45) & (distance < rng.integers(60, 120))
        observed_floor[index] = floor & seen
        unobserved[index] = ~seen
    return observed_floor, unobserved


def load_or_initialise(method: str, runs: Path | None, scratch: Path) -> Path:
    """``runs/method`` if given, else a freshly initialised ``cpu``-preset model folder."""
    if runs is not None:
        return runs / method
    config = TrainConfig.cpu(method)
    objective = build_objective(config)
    torch.manual_seed(0)
    return save_model(scratch / method / "best", objective, objective.build_modules(),
                      config.resolution, config)


def time_predict(method: SamplerMethod, observed_floor: np.ndarray, unobserved: np.ndarray,
                 samples: int) -> tuple[float, np.ndarray]:
    """Seconds per observation of ``method.predict`` (best of 2 runs) and its output."""
    seeds = np.arange(len(observed_floor), dtype=np.int64)
    best, output = float("inf"), None
    for _ in range(2):
        started = time.perf_counter()
        output = method.predict(observed_floor, unobserved, samples, seeds)
        best = min(best, time.perf_counter() - started)
    return best / len(observed_floor), output


def latency(args: argparse.Namespace) -> None:
    observed_floor, unobserved = evidence(args.observations)
    print(f"K = {args.samples}, {args.observations} observations, torch threads "
          f"{torch.get_num_threads()}, weights: {args.runs or 'random cpu preset'}")
    print(f"{'method':<14} {'steps':>5} {'NFE':>4} {'NFE x K':>7} {'batched ms/obs':>15} "
          f"{'sequential ms/obs':>18} {'speed-up':>9} {'max |diff|':>10}")
    with tempfile.TemporaryDirectory() as scratch:
        for name, steps in [(name, steps) for name in args.methods
                            for steps in (args.steps or [None])]:
            folder = load_or_initialise(name, args.runs, Path(scratch))
            batched = create_method(name, folder, device="cpu", batch_size=args.observations,
                                    steps=steps)
            sequential = create_method(name, folder, device="cpu", sequential=True, steps=steps)
            fast, fast_out = time_predict(batched, observed_floor, unobserved, args.samples)
            slow, slow_out = time_predict(sequential, observed_floor, unobserved, args.samples)
            difference = float(np.abs(fast_out - slow_out).max())
            print(f"{name:<14} {batched.steps:>5} {batched.nfe:>4} "
                  f"{batched.nfe * args.samples:>7} {fast * 1e3:>15.0f} "
                  f"{slow * 1e3:>18.0f} {slow / fast:>8.2f}x {difference:>10.1e}")


def _overall(summary: dict, metric: str) -> float:
    """Mean of ``metric`` over ID and OOD together (weighted by their sizes)."""
    parts = [(summary["stochastic"][group]["n"], summary["stochastic"][group][metric][0])
             for group in ("ID", "OOD") if summary["stochastic"][group]["n"]]
    return sum(n * value for n, value in parts) / sum(n for n, _ in parts)


def quality(args: argparse.Namespace) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flatlands.workflows.sweep import sweep

    if args.runs is None or args.data is None or args.out is None:
        raise SystemExit("quality needs --runs, --data and --out")
    args.steps = args.steps or [5, 10, 25, 50]
    results: dict[str, list[dict]] = {}
    for name in args.methods:
        rows = sweep(args.data, name, str(args.runs / name), "steps", args.steps,
                     args.out / name, samples=args.samples, seed=0, split="test",
                     limit=args.limit, every=args.every, batch_size=args.batch_size,
                     progress=True)
        results[name] = rows
        print((args.out / name / "sweep.md").read_text())
    figure, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for name, rows in results.items():
        steps = [row["value"] for row in rows]
        for axis, metric in zip(axes, ("mes", "iou_best"), strict=True):
            # every observation of the split: ID and OOD weighted by their counts
            values = [_overall(row["summary"], metric) for row in rows]
            axis.plot(steps, values, marker="o", label=name)
    for axis, title in zip(axes, ("MES (lower is better)", "IoU_b, best of K (higher is "
                                  "better)"), strict=True):
        axis.set_xscale("log")
        axis.minorticks_off()  # log-scale minor labels would clutter the step ticks
        axis.set_xticks(args.steps, [str(step) for step in args.steps])
        axis.set_xlabel("sampler steps")
        axis.set_title(title, fontsize=10)
        axis.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    count = next(iter(results.values()))[0]["summary"]["n"]
    figure.suptitle(f"Sample quality vs sampler steps (K = {args.samples}, {count} test "
                    f"observations)", fontsize=10)
    figure.tight_layout()
    path = args.out / "steps_quality.png"
    figure.savefig(path, dpi=120)
    print(f"figure: {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("mode", choices=("latency", "quality"))
    parser.add_argument("--methods", nargs="+", default=list(METHODS))
    parser.add_argument("--runs", type=Path, default=None, help="folder of training runs")
    parser.add_argument("--samples", type=int, default=4, help="K")
    parser.add_argument("--observations", type=int, default=4, help="latency: observations")
    parser.add_argument("--threads", type=int, default=None, help="torch threads")
    parser.add_argument("--data", default=None, help="quality: data set (test split)")
    parser.add_argument("--limit", type=int, default=None, help="quality: first N observations")
    parser.add_argument("--every", type=int, default=1, help="quality: every K-th observation")
    parser.add_argument("--batch-size", type=int, default=16, help="quality: batch")
    parser.add_argument("--steps", type=int, nargs="+", default=None,
                        help="sampler steps: latency times each (default: the paper's); "
                        "quality sweeps them (default: 5 10 25 50)")
    parser.add_argument("--out", type=Path, default=None, help="quality: output folder")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    latency(args) if args.mode == "latency" else quality(args)


if __name__ == "__main__":
    main()
