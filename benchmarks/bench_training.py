"""Training throughput of the learned methods at the ``cpu`` preset, one process.

For each objective that is importable (``unet``, ``pconv_unet``, ``lama``) it runs the shared
training loop (:func:`flatlands.training.loop.train`) for ``--steps`` steps at the cpu
preset's model, resolution and batch (no validation, one checkpoint at the end) on a
generated release of room-like observations (or ``--data``), and reads the per-step
throughput the loop logs (training only: data loading, pooling, forward, backward and
optimizer steps; checkpoint writing excluded). The first ``--warmup`` steps are dropped.

Each figure is the best of ``--repeats`` interleaved rounds (shared machines are noisy).
Printed per method: observations/s, steps/s, and the ratio to the data pipeline alone
(FlatLandsDataset + pooling collate, the same DataLoader settings) run in the same process,
plus the ratio to U-Net.

Usage::

    python benchmarks/bench_training.py --steps 30
    python benchmarks/bench_training.py --methods unet lama --resolution 128 --device cuda
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from flatlands.io.release import write_release
from flatlands.observation import Observation
from flatlands.training.config import TrainConfig
from flatlands.training.loop import (
    LOG_FILE,
    GlobalBatchOrder,
    PooledBatch,
    StepBatchSampler,
    open_split,
    train,
)
from flatlands.training.objective import get_objective

METHODS: tuple[str, ...] = ("unet", "pconv_unet", "lama")


def make_release(root: Path, count: int, seed: int = 0) -> Path:
    """A release of ``count`` train observations: a rectangular room, the lower part seen."""
    rng = np.random.default_rng(seed)
    observations = []
    for index in range(count):
        floor = np.zeros((256, 256), dtype=bool)
        top, left = rng.integers(0, 96, 2)
        bottom, right = rng.integers(160, 256, 2)
        floor[top:bottom, left:right] = True
        valid = np.ones((256, 256), dtype=bool)
        seen = np.zeros((256, 256), dtype=bool)
        seen[128 + rng.integers(0, 64):, 48 + rng.integers(0, 48):208] = True
        observations.append(Observation(
            obs_id=f"bench{index}", floor=floor, valid=valid, observed_floor=floor & seen,
            unobserved=valid & ~seen, split="train", source="ScanNet"))
    write_release(observations, root)
    return root


def available(methods: list[str]) -> list[str]:
    """The methods whose objective can be imported."""
    found = []
    for name in methods:
        try:
            get_objective(name)
        except (KeyError, ImportError) as error:
            print(f"{name}: skipped ({error})")
            continue
        found.append(name)
    return found


def data_throughput(data: Path, config: TrainConfig, steps: int) -> float:
    """Observations/s of the data pipeline alone (read, stack, pool)."""
    dataset = open_split(data, "train")
    order = GlobalBatchOrder(len(dataset), config.batch_size, config.seed)
    loader = DataLoader(dataset, batch_sampler=StepBatchSampler(order, 0, steps, slice(None)),
                        collate_fn=PooledBatch(config.factor), num_workers=config.num_workers)
    started = time.perf_counter()
    for _ in loader:
        pass
    return steps * config.batch_size / (time.perf_counter() - started)


def training_throughput(data: Path, config: TrainConfig, out: Path, warmup: int,
                        device: str | None) -> float:
    """Median observations/s over the logged steps after ``warmup``."""
    train(config, data, out, progress=False, device=device)
    rates = [record["obs_per_s"] for record in
             (json.loads(line) for line in (out / LOG_FILE).read_text().splitlines())
             if "obs_per_s" in record and record["step"] > warmup]
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", nargs="+", default=list(METHODS))
    parser.add_argument("--steps", type=int, default=20, help="training steps per method")
    parser.add_argument("--warmup", type=int, default=3, help="first steps left out")
    parser.add_argument("--resolution", type=int, default=None, help="default: cpu preset")
    parser.add_argument("--batch-size", type=int, default=None, help="default: cpu preset")
    parser.add_argument("--workers", type=int, default=0, help="DataLoader workers")
    parser.add_argument("--n", type=int, default=64, help="generated observations")
    parser.add_argument("--data", default=None, help="use this release or store instead")
    parser.add_argument("--device", default=None, help="default: CUDA if available, else CPU")
    parser.add_argument("--repeats", type=int, default=2,
                        help="rounds over all methods; the best round of each is printed")
    args = parser.parse_args()

    methods = available(args.methods)
    with tempfile.TemporaryDirectory() as temporary:
        root = Path(temporary)
        data = Path(args.data) if args.data else make_release(root / "release", args.n)
        overrides: dict = {"steps": args.steps, "val_every": 0, "log_every": 1,
                           "checkpoint_every": args.steps, "num_workers": args.workers}
        if args.resolution:
            overrides["resolution"] = args.resolution
        if args.batch_size:
            overrides["batch_size"] = args.batch_size
        print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, "
              f"device {args.device or ('cuda' if torch.cuda.is_available() else 'cpu')}")
        if not methods:
            return
        configs = {name: TrainConfig.cpu(name, **overrides) for name in methods}
        first_config = next(iter(configs.values()))
        rates: dict[str, list[float]] = {name: [] for name in [*methods, "data"]}
        for repeat in range(args.repeats):  # rounds interleave the methods; best round kept
            rates["data"].append(data_throughput(data, first_config, args.steps))
            for name, config in configs.items():
                rates[name].append(training_throughput(
                    data, config, root / f"run_{name}_{repeat}", args.warmup, args.device))
        pipeline = max(rates["data"])
        results = {name: (max(rates[name]), config) for name, config in configs.items()}
        print(f"data pipeline alone: {pipeline:9.1f} obs/s "
              f"({first_config.resolution} x {first_config.resolution}, "
              f"batch {first_config.batch_size})")
        baseline = results.get("unet", next(iter(results.values())))[0]
        print(f"{'method':<12} {'res':>4} {'batch':>5} {'obs/s':>9} {'steps/s':>8} "
              f"{'x data':>7} {'x unet':>7}")
        for name, (rate, config) in results.items():
            print(f"{name:<12} {config.resolution:>4} {config.batch_size:>5} {rate:>9.1f} "
                  f"{rate / config.batch_size:>8.2f} {rate / pipeline:>7.3f} "
                  f"{rate / baseline:>7.3f}")


if __name__ == "__main__":
    main()
