"""Visibility sweep vs the brute-force oracle, and whole-observation synthesis speed.

Builds a multi-room apartment as a :class:`BEVScene` (walls with doorways, beds, tables,
sofas, counters, wardrobes, chairs, pillars; outside the flat is invalid) and measures,
in one process:

1. the viewshed sweep against the per-cell line-of-sight oracle of
   ``tests/synthesis/test_visibility.py`` on the same egocentric canvases: on the
   canonical 256 x 256 canvas the oracle decides every cell; on the 1024 x 1024
   synthesis canvas it decides a random sample of the frustum cells and its time is
   scaled to all cells (its cost is per cell). Prints times, the ratio and agreement
   (over the whole canvas, as SPEC §3 states it, and over the frustum cells only);
2. ``synthesize`` throughput: poses per second and accepted observations per second
   through :func:`observe_scene`, with a breakdown of one pose's stages.

Usage::

    python benchmarks/bench_visibility.py            # about a minute on 2 cores
    python benchmarks/bench_visibility.py --quick
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import time
from pathlib import Path

import numpy as np

from flatlands.scenes.scene import BEVScene, SceneMetadata
from flatlands.synthesis.camera import sample_poses
from flatlands.synthesis.config import SynthesisConfig
from flatlands.synthesis.observe import (
    egocentric_layers,
    observe_scene,
    pool_binary,
    synthesize,
)
from flatlands.synthesis.visibility import sweep_geometry, viewshed

ORACLE_FILE = Path(__file__).resolve().parents[1] / "tests" / "synthesis" / "test_visibility.py"


def load_oracle():
    """``line_of_sight_reference`` from the test module (the oracle lives with the tests)."""
    spec = importlib.util.spec_from_file_location("flatlands_visibility_oracle", ORACLE_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.line_of_sight_reference


def build_apartment(seed: int, resolution_m: float = 0.02) -> BEVScene:
    """A 14 m x 10 m flat: an open-plan living room and kitchen with a corridor running
    into it, four rooms off the corridor, doorways 0.8-1.0 m, furniture.

    Walls are 0.1 m thick and full height (1.25 m); outside the outer wall is invalid.
    """
    rng = np.random.default_rng(seed)
    width_m, depth_m, margin_m, wall = 14.0, 10.0, 0.6, 0.1
    cols = round((width_m + 2 * margin_m) / resolution_m)
    rows = round((depth_m + 2 * margin_m) / resolution_m)
    height = np.zeros((rows, cols), np.float32)
    valid = np.zeros((rows, cols), bool)

    def cells(x0: float, y0: float, x1: float, y1: float) -> tuple[slice, slice]:
        """Raster slices of the world box [x0, x1] x [y0, y1] (y up, row 0 at the top)."""
        c0 = round((x0 + margin_m) / resolution_m)
        c1 = round((x1 + margin_m) / resolution_m)
        r0 = rows - round((y1 + margin_m) / resolution_m)
        r1 = rows - round((y0 + margin_m) / resolution_m)
        return slice(max(r0, 0), max(r1, 0)), slice(max(c0, 0), max(c1, 0))

    valid[cells(-wall, -wall, width_m + wall, depth_m + wall)] = True
    for box in ((-wall, -wall, width_m + wall, 0), (-wall, depth_m, width_m + wall,
                                                    depth_m + wall),
                (-wall, -wall, 0, depth_m + wall), (width_m, -wall, width_m + wall,
                                                    depth_m + wall)):
        height[cells(*box)] = 1.25
    corridor_low, corridor_high = 3.8, 5.2
    living_right = rng.uniform(8.0, 9.5)
    # rooms below the corridor: three, split at jittered positions, a door each
    height[cells(0, corridor_low - wall, width_m, corridor_low)] = 1.25
    splits = np.sort(rng.uniform(3.0, width_m - 3.0, 2))
    edges = [0.0, *splits, width_m]
    for x in splits:
        height[cells(x, 0, x + wall, corridor_low)] = 1.25
    for x0, x1 in itertools.pairwise(edges):
        door = rng.uniform(0.8, 1.0)
        start = rng.uniform(x0 + 0.3, x1 - 0.3 - door)
        height[cells(start, corridor_low - wall, start + door, corridor_low)] = 0.0
        furnish(height, cells, rng, x0 + wall, 0.0, x1, corridor_low - wall)
    # above: the open-plan living room and kitchen (no wall to the corridor) and a bedroom
    height[cells(living_right, corridor_high, living_right + wall, depth_m)] = 1.25
    height[cells(living_right, corridor_high, width_m, corridor_high + wall)] = 1.25
    door = rng.uniform(0.8, 1.0)
    start = rng.uniform(living_right + 0.3, width_m - 0.3 - door)
    height[cells(start, corridor_high, start + door, corridor_high + wall)] = 0.0
    furnish(height, cells, rng, living_right + wall, corridor_high + wall, width_m, depth_m)
    height[cells(0.0, depth_m - 0.6, 3.5, depth_m)] = 0.9                  # kitchen counter
    height[cells(1.5, depth_m - 2.6, 3.3, depth_m - 1.7)] = 0.9            # island
    height[cells(4.5, corridor_high + 0.6, 6.7, corridor_high + 1.5)] = 0.45   # sofa
    height[cells(4.8, corridor_high + 2.2, 6.0, corridor_high + 2.9)] = 0.75   # table
    height[cells(living_right - 0.5, depth_m - 2.2, living_right, depth_m)] = 1.25  # shelf
    height[cells(3.9, corridor_high - 0.3, 4.2, corridor_high)] = 1.25     # a pillar
    floor = valid & (height == 0)
    height[~valid] = 0
    scene = BEVScene(floor=floor, height=height, valid=valid, resolution_m=resolution_m,
                     origin_m=(-margin_m, -margin_m),
                     metadata=SceneMetadata(source="Procedural", scene_id=f"flat_{seed}"))
    scene.check()
    return scene


def furnish(height: np.ndarray, cells, rng: np.random.Generator,
            x0: float, y0: float, x1: float, y1: float) -> None:
    """Put 2-5 pieces (bed, table, sofa, counter, wardrobe, chairs, pillar) in a room."""
    pieces = [(2.0, 1.6, 0.5), (1.2, 0.8, 0.75), (2.0, 0.9, 0.45), (2.4, 0.6, 0.9),
              (1.0, 0.6, 1.25), (0.45, 0.45, 0.45), (0.45, 0.45, 0.45), (0.3, 0.3, 1.25)]
    for index in rng.choice(len(pieces), size=rng.integers(2, 6), replace=False):
        w, d, z = pieces[index]
        if rng.random() < 0.5:
            w, d = d, w
        if x1 - x0 < w + 0.2 or y1 - y0 < d + 0.2:
            continue
        px = rng.uniform(x0 + 0.05, x1 - w - 0.05)
        py = rng.uniform(y0 + 0.05, y1 - d - 0.05)
        height[cells(px, py, px + w, py + d)] = z


def best_of(function, repeats: int) -> tuple[float, object]:
    best, result = np.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def bench_sweep(scene: BEVScene, oracle, rng: np.random.Generator, poses: list,
                sample_cells: int) -> None:
    """Sweep vs oracle on the canonical (s = 1) and the synthesis (s = 4) canvas."""
    print("== viewshed sweep vs brute-force line-of-sight oracle (same canvases)")
    for supersampling in (1, 4):
        config = SynthesisConfig(supersampling=supersampling)
        sweep_total = oracle_total = wrong_cells = frustum_wrong = 0.0
        canvas_cells = frustum_cells = 0
        for pose in poses:
            _, height, valid = egocentric_layers(scene, pose, config)
            args = (height, valid, config.canvas_cell_m, config.canvas_camera_rc, config.camera)
            viewshed(*args)                                  # builds the cached traversal
            region = sweep_geometry(height.shape, config.canvas_cell_m,
                                    config.canvas_camera_rc, config.camera).region
            sweep_time, observed = best_of(lambda a=args: viewshed(*a), 5)
            # s = 1: the oracle decides every cell; s = 4: a random sample of the frustum
            # cells (outside the frustum both say "unseen"), its time scaled to all of them
            if supersampling == 1:
                chosen = np.arange(height.size)
            else:
                chosen = rng.choice(region, size=min(sample_cells, region.size), replace=False)
            start = time.perf_counter()
            reference = oracle(*args, cells=chosen)
            elapsed = time.perf_counter() - start
            scale = 1.0 if supersampling == 1 else region.size / chosen.size
            wrong = np.count_nonzero(observed.ravel()[chosen] != reference) * scale
            in_frustum = np.isin(chosen, region) if supersampling == 1 else slice(None)
            frustum_wrong += np.count_nonzero((observed.ravel()[chosen] != reference)
                                              [in_frustum]) * scale
            sweep_total += sweep_time
            oracle_total += elapsed * scale
            wrong_cells += wrong
            canvas_cells += height.size
            frustum_cells += region.size
        how = "oracle on every cell" if supersampling == 1 else \
            f"oracle on {sample_cells} frustum cells per canvas, time scaled"
        print(f"  {config.canvas_size} x {config.canvas_size} ({how}):")
        print(f"    sweep {1e3 * sweep_total / len(poses):.1f} ms, oracle "
              f"{oracle_total / len(poses):.2f} s per canvas -> sweep "
              f"{oracle_total / sweep_total:.0f}x faster")
        print(f"    agreement {100 * (1 - wrong_cells / canvas_cells):.3f} % of canvas cells, "
              f"{100 * (1 - frustum_wrong / frustum_cells):.3f} % of frustum cells")


def bench_synthesis(scenes: list[BEVScene], config: SynthesisConfig) -> None:
    """One pose's stages, then whole scenes through observe_scene."""
    print("== synthesize()")
    scene = scenes[0]
    stream = sample_poses(scene, config, np.random.default_rng(1))
    poses = [next(stream) for _ in range(20)]
    s = config.supersampling
    canvases = [egocentric_layers(scene, pose, config) for pose in poses]
    viewshed(canvases[0][1], canvases[0][2], config.canvas_cell_m, config.canvas_camera_rc,
             config.camera)

    def per_pose(function) -> float:
        return min(best_of(lambda i=i: function(i), 3)[0] for i in range(len(poses)))

    def median_pose(function) -> float:
        return float(np.median([best_of(lambda i=i: function(i), 3)[0]
                                for i in range(len(poses))]))

    stages = {
        "egocentric layers": lambda i: egocentric_layers(scene, poses[i], config),
        "pool V, F*": lambda i: (pool_binary(canvases[i][2], s), pool_binary(canvases[i][0], s)),
        "viewshed": lambda i: viewshed(canvases[i][1], canvases[i][2], config.canvas_cell_m,
                                       config.canvas_camera_rc, config.camera),
        "synthesize": lambda i: synthesize(scene, poses[i], config, obs_id="x"),
    }
    print("  one pose (median over 20 poses): " + ", ".join(
        f"{name} {1e3 * median_pose(function):.1f} ms" for name, function in stages.items()))
    counts: dict[str, int] = {}
    start = time.perf_counter()
    for index, scene in enumerate(scenes):
        _, scene_counts = observe_scene(scene, config, seed=index,
                                        make_id=lambda k, i=index: f"{i:04d}_{k:03d}")
        for key, value in scene_counts.items():
            counts[key] = counts.get(key, 0) + value
    elapsed = time.perf_counter() - start
    print(f"  observe_scene on {len(scenes)} flats, 1 process: {counts['attempts']} poses, "
          f"{counts['accepted']} accepted, {counts['kept']} kept (r_cond >= 0.10) in "
          f"{elapsed:.1f} s")
    print(f"    {counts['attempts'] / elapsed:.1f} poses/s, {counts['accepted'] / elapsed:.1f} "
          f"accepted/s, {counts['kept'] / elapsed:.1f} kept/s")
    print("    rejections: " + ", ".join(f"{key[9:]} {value}" for key, value in counts.items()
                                       if key.count(".") == 2 and value))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer canvases and scenes")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = SynthesisConfig()
    rng = np.random.default_rng(args.seed)
    scenes = [build_apartment(args.seed + i) for i in range(2 if args.quick else 6)]
    stream = sample_poses(scenes[0], config, np.random.default_rng(args.seed))
    poses = [next(stream) for _ in range(2 if args.quick else 4)]
    bench_sweep(scenes[0], load_oracle(), rng, poses,
                sample_cells=3000 if args.quick else 10000)
    bench_synthesis(scenes, config)


if __name__ == "__main__":
    main()
