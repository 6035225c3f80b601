"""Fusion speed: frames per second of ``flatlands fuse`` on a rendered 640 x 480 sequence.

A robot path through a procedural scene (:func:`~flatlands.workflows.trajectory_study.robot_path`)
is rendered at the SPEC camera's 640 x 480 (depth and floor labels), written as PNG depth in
millimetres with a Redwood ``.log`` trajectory, and fused with each method (completion
every ``--every`` frames and after the last, geometric floor). Printed per method: frames
per second over the whole run (reading, the front end, fusion, completion), the seconds
per completion, and the share of the time the front end takes. The issue's goal: 20
frames with completion every 5th at >= 2 frames/s with the shipped U-Net.

Run::

    python benchmarks/bench_fuse.py [--frames 20] [--every 5] [--methods unet fm_residual]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image


def write_sequence(folder: Path, frames: int, seed: int) -> tuple[float, float, float, float]:
    """Render ``frames`` poses of procedural scene 0 into ``folder`` (rgb/, depth/,
    trajectory.log); returns the intrinsics."""
    from flatlands.frontend.render import face_is_floor, render_view, scene_mesh
    from flatlands.scenes.procedural import generate_scene
    from flatlands.workflows.trajectory_study import robot_path

    scene = generate_scene(0, seed)
    path = robot_path(scene, frames, np.random.default_rng(seed))
    if path is None:
        raise SystemExit(f"scene 0 of seed {seed} has no long path: try another --seed")
    mesh = scene_mesh(scene)
    faces = face_is_floor(mesh)
    (folder / "rgb").mkdir()
    (folder / "depth").mkdir()
    lines = []
    for index, (x, y, heading) in enumerate(path):
        view = render_view(mesh, faces, (x, y), heading)
        height, width = view.depth_m.shape
        Image.fromarray(np.zeros((height, width, 3), dtype=np.uint8)).save(
            folder / "rgb" / f"{index:04d}.png")
        Image.fromarray(np.round(view.depth_m * 1000).astype(np.uint16)).save(
            folder / "depth" / f"{index:04d}.png")
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = view.camera_to_world, view.camera_origin_m
        lines.append(f"{index} {index} {index + 1}")
        lines += [" ".join(f"{value:.9f}" for value in row) for row in pose]
    (folder / "trajectory.log").write_text("\n".join(lines) + "\n")
    intrinsics = view.intrinsics
    return intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--every", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--methods", nargs="+", default=["all_floor", "unet", "fm_residual"])
    args = parser.parse_args()

    from flatlands.workflows.fuse import FuseTask, fuse

    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        intrinsics = write_sequence(folder, args.frames, args.seed)
        print(f"{args.frames} frames of 640 x 480, completion every {args.every} and after "
              "the last, geometric floor")
        print("| method | K | frames/s | s per completion | front end share | skipped |")
        print("|---|---|---|---|---|---|")
        for method in args.methods:
            out = folder / f"out_{method}"
            task = FuseTask(frames=str(folder / "rgb"), trajectory=str(folder / "trajectory.log"),
                            depth=str(folder / "depth"), depth_scale=1000.0,
                            intrinsics=intrinsics, method=method, every=args.every,
                            out=str(out), quiet=True)
            started = time.perf_counter()
            fuse(task)
            seconds = time.perf_counter() - started
            summary = json.loads((out / "summary.json").read_text())
            records = [json.loads(line) for line in
                       (out / "frames.jsonl").read_text().splitlines()]
            completions = [r["completion_s"] for r in records if "completion_s" in r]
            front = sum(sum(r.get("timings", {}).values()) for r in records)
            print(f"| {method} | {summary['samples']} | {summary['frames_per_second']:.2f} | "
                  f"{np.mean(completions):.3f} | {front / summary['seconds']:.0%} | "
                  f"{summary['skipped'] or 'none'} |  (wall {seconds:.1f} s with model loading)")


if __name__ == "__main__":
    main()
