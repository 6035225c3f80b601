"""Random-access reads: PNG release folders vs the packed store, in one process.

Builds a release of N room-like observations (or takes one with ``--data``), packs it,
and measures, on fresh reader objects and shuffled indices:

- reads per second of ``Release`` (PNG folders) and ``PackedStore``, and their ratio;
- bytes per observation: the four PNGs + ``metadata.json`` vs the store's data files;
- optionally (``--loader``) items per second through ``FlatLandsDataset`` and a
  ``DataLoader`` (``num_workers=0``, batch 32, shuffled), the pattern of training.

Files are read from the OS page cache after the first pass (nothing here drops it), so the
figures are the decoding cost, which is what differs between the formats.

Usage::

    python benchmarks/bench_store.py --n 1000 --loader
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from torch.utils.data import DataLoader

from flatlands.dataset import FlatLandsDataset
from flatlands.grid import CAMERA_CELL, CAMERA_HEIGHT_M, CELLS_PER_METRE, GRID_SIZE, HFOV_DEG
from flatlands.io.release import SOURCES, Release, build_metadata, write_release
from flatlands.io.store import MANIFEST_NAME, PackedStore, pack_release
from flatlands.observation import Observation

NEAREST_SEEN_CELLS = CAMERA_HEIGHT_M / math.tan(math.radians(36.87)) * CELLS_PER_METRE
"""Floor closer than 1.667 m is below the image at pitch 0 (SPEC §3), in cells."""


def _dilate(values: np.ndarray, radius: int) -> np.ndarray:
    """Square dilation of a bool map by ``radius`` cells (walls around the floor)."""
    padded = np.pad(values, radius)
    out = np.zeros_like(values)
    size = values.shape[0]
    for dr in range(2 * radius + 1):
        for dc in range(2 * radius + 1):
            out |= padded[dr:dr + size, dc:dc + size]
    return out


def _footprint(floor: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Cells seen from the camera: inside the 90 deg wedge, beyond the near blind zone, and
    not behind a non-floor cell along the ray (every obstacle a full-height occluder)."""
    row0, col0 = CAMERA_CELL
    angles = np.radians(np.linspace(-HFOV_DEG / 2, HFOV_DEG / 2, 721))
    radii = np.arange(0.0, 1.5 * GRID_SIZE, 0.5)
    rows = np.rint(row0 - np.cos(angles)[:, None] * radii).astype(int)
    cols = np.rint(col0 + np.sin(angles)[:, None] * radii).astype(int)
    inside = (rows >= 0) & (rows < GRID_SIZE) & (cols >= 0) & (cols < GRID_SIZE)
    rows, cols = np.clip(rows, 0, GRID_SIZE - 1), np.clip(cols, 0, GRID_SIZE - 1)
    blocking = inside & ~floor[rows, cols]
    # a ray sees up to and including its first blocking cell
    before = np.cumsum(blocking, axis=1) - blocking
    seen = inside & (before == 0) & (radii[None, :] >= NEAREST_SEEN_CELLS)
    observed = np.zeros_like(floor)
    observed[rows[seen], cols[seen]] = True
    return observed & valid


def room_observation(rng: np.random.Generator, obs_id: str, split: str,
                     source: str) -> Observation | None:
    """A room-like observation (union of rectangles as floor, furniture holes, walls as the
    valid border, a wedge-shaped viewshed); None when it fails the SPEC §3 acceptance."""
    floor = np.zeros((GRID_SIZE, GRID_SIZE), dtype=bool)
    row0, col0 = CAMERA_CELL
    top, left = rng.integers(60, row0 - 20), rng.integers(20, col0 - 20)
    floor[top:rng.integers(row0 + 10, 250), left:rng.integers(col0 + 20, 236)] = True
    for _ in range(rng.integers(1, 5)):  # further rooms and corridors
        height, width = rng.integers(12, 100, size=2)
        r, c = rng.integers(0, GRID_SIZE - height), rng.integers(0, GRID_SIZE - width)
        floor[r:r + height, c:c + width] = True
    for _ in range(rng.integers(1, 6)):  # furniture
        height, width = rng.integers(6, 28, size=2)
        r, c = rng.integers(0, GRID_SIZE - height), rng.integers(0, GRID_SIZE - width)
        if not (r - 4 <= row0 < r + height + 4 and c - 4 <= col0 < c + width + 4):
            floor[r:r + height, c:c + width] = False
    valid = _dilate(floor, 4)
    observed = _footprint(floor, valid)
    obs = Observation(obs_id=obs_id, floor=floor, valid=valid,
                      observed_floor=floor & observed, unobserved=valid & ~observed,
                      split=split, source=source, ood=source == "ScanNet++")
    if (valid.mean() < 0.10 or floor.sum() < 100 or obs.observed_floor.sum() < 50
            or not obs.eval_mask.any()):
        return None
    obs.metadata = build_metadata(
        floor, valid, obs.observed_floor, obs.unobserved, source=source,
        scene_id=f"scene{obs_id}", global_id=obs_id, heading_deg=float(rng.uniform(0, 360)),
        camera_floor_position_m=rng.uniform(-5, 5, size=2).tolist(), split=split,
        original_path=f"{split}/{source}/scene{obs_id}/observations/obs_000",
        original_obs_id="obs_000", scene_area_m2=float(floor.sum()) / CELLS_PER_METRE**2,
        floor_height_m=0.0, axis_transform="z_up", crop={"size": [GRID_SIZE, GRID_SIZE]},
    )
    return obs


def build_release(root: Path, count: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    observations, attempt = [], 0
    while len(observations) < count:
        split = ("train",) * 8 + ("val", "test")
        obs = room_observation(rng, f"{attempt:06d}", split[attempt % 10],
                               SOURCES[attempt % len(SOURCES)])
        attempt += 1
        if obs is not None:
            observations.append(obs)
    write_release(observations, root)


def png_bytes_per_observation(release: Path) -> float:
    folders = [path.parent for path in release.rglob("metadata.json")]
    names = ("floor_map.png", "epistemic_mask.png", "observed_floor.png", "unobserved.png",
             "metadata.json")
    return sum((folder / name).stat().st_size for folder in folders for name in names) / len(
        folders)


def store_bytes_per_observation(store: Path) -> float:
    import json

    manifest = json.loads((store / MANIFEST_NAME).read_text())
    size = sum((store / split["file"]).stat().st_size for split in manifest["splits"].values())
    return size / manifest["total"]


def best_rates(runs: list[Callable[[], int]], repeats: int) -> list[float]:
    """Items per second of each run (the fastest of ``repeats``), the runs interleaved so
    that a change of machine load affects all of them alike."""
    best = [math.inf] * len(runs)
    counts = [0] * len(runs)
    for _ in range(repeats):
        for i, run in enumerate(runs):
            start = time.perf_counter()
            counts[i] = run()
            best[i] = min(best[i], time.perf_counter() - start)
    return [count / seconds for count, seconds in zip(counts, best, strict=True)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000, help="observations to generate")
    parser.add_argument("--data", type=Path, default=None, help="use this release instead")
    parser.add_argument("--reads", type=int, default=None, help="random reads (default: all)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per reader, best kept")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--loader", action="store_true", help="also time a DataLoader")
    args = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix="bench_store_"))
    try:
        release = args.data
        if release is None:
            release = work / "release"
            start = time.perf_counter()
            build_release(release, args.n, args.seed)
            print(f"built {args.n} observations in {time.perf_counter() - start:.1f} s")
        store = work / "store"
        start = time.perf_counter()
        summary = pack_release(release, store, progress=False)
        total = summary["total"]
        print(f"packed {total} observations in {time.perf_counter() - start:.1f} s")

        order = np.random.default_rng(args.seed + 1).permutation(total)
        order = order[:args.reads] if args.reads else order

        def read_release() -> int:
            observations = Release(release)
            for index in order:
                observations[int(index)]
            return len(order)

        def read_store() -> int:
            observations = PackedStore(store)
            for index in order:
                observations[int(index)]
            return len(order)

        open_release, open_store = (1.0 / rate for rate in best_rates(
            [lambda: len(Release(release).entries) and 1,
             lambda: len(PackedStore(store).entries) and 1], args.repeats))
        png_rate, store_rate = best_rates([read_release, read_store], args.repeats)
        png_size, store_size = png_bytes_per_observation(release), store_bytes_per_observation(
            store)

        print(f"\n{len(order)} random reads (shuffled), fresh readers, best of {args.repeats}")
        print(f"{'':<22}{'PNG folders':>14}{'store':>14}{'ratio':>10}")
        print(f"{'reads / s':<22}{png_rate:>14.0f}{store_rate:>14.0f}"
              f"{store_rate / png_rate:>9.1f}x")
        print(f"{'us / read':<22}{1e6 / png_rate:>14.1f}{1e6 / store_rate:>14.1f}")
        print(f"{'bytes / observation':<22}{png_size:>14.0f}{store_size:>14.0f}"
              f"{store_size / png_size:>10.3f}")
        print(f"{'open (ms)':<22}{open_release * 1e3:>14.1f}{open_store * 1e3:>14.1f}")

        if args.loader:
            def loader_rate(path: Path) -> Callable[[], int]:
                def run() -> int:
                    dataset = FlatLandsDataset(path)
                    loader = DataLoader(dataset, batch_size=32, shuffle=True, num_workers=0)
                    seen = 0
                    for batch in loader:
                        seen += len(batch["obs_id"])
                        if seen >= len(order):
                            break
                    return seen
                return run

            loader_png, loader_store = best_rates([loader_rate(release), loader_rate(store)],
                                                  args.repeats)
            print(f"{'DataLoader items / s':<22}{loader_png:>14.0f}{loader_store:>14.0f}"
                  f"{loader_store / loader_png:>9.1f}x")
            print("  (FlatLandsDataset at 256 x 256, batch 32, shuffled, num_workers=0; "
                  "the release is opened through open_observations, which lists metadata)")
    finally:
        shutil.rmtree(work)


if __name__ == "__main__":
    main()
