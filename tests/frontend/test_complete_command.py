"""``flatlands complete`` end to end on a rendered frame, on bad input and in batch mode.

The frame (rendered here by exact ray casting): 160 x 120 px, fx = fy = 80, (cx, cy) =
(80, 60), the camera 1.25 m above a plane floor pitched down 15 deg, a 0.6 x 0.6 x 0.7 m
box 2.5 m ahead. Until ``flatlands.frontend.segmentation`` exists, the geometric floor
segmenter is replaced by the analytic floor mask (the pixels within 1 cm of the true floor
plane), so these tests always run.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from flatlands.cli import main
from flatlands.frontend.intrinsics import Intrinsics
from flatlands.frontend.pipeline import observe_frame

K = Intrinsics(fx=80.0, fy=80.0, cx=80.0, cy=60.0, width=160, height=120)
INTRINSICS = ["80", "80", "80", "60"]
HEIGHT_M, PITCH_DEG = 1.25, 15.0
BOX_LO = np.array([-0.3, 2.2, 0.0])
BOX_HI = np.array([0.3, 2.8, 0.7])
MAX_RANGE_M = 12.0
PITCH = math.radians(PITCH_DEG)
# camera X, Y, Z axes (columns) in world coordinates (x right, y forward, z up)
AXES = np.array([[1.0, 0.0, 0.0],
                 [0.0, -math.sin(PITCH), math.cos(PITCH)],
                 [0.0, -math.cos(PITCH), -math.sin(PITCH)]])
TRUE_UP = AXES.T @ np.array([0.0, 0.0, 1.0])  # world up in the camera frame


def render() -> np.ndarray:
    """z-depth float32 (120, 160) of the box scene (0 beyond 12 m or no hit)."""
    rows, cols = np.mgrid[0:K.height, 0:K.width]
    rays = np.stack([(cols - K.cx) / K.fx, (rows - K.cy) / K.fy, np.ones(rows.shape)],
                    axis=-1).reshape(-1, 3)
    dirs = rays @ AXES.T  # camera z = 1, so the ray parameter is the z-depth
    origin = np.array([0.0, 0.0, HEIGHT_M])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(dirs[:, 2] < 0, -HEIGHT_M / dirs[:, 2], np.inf)
        t1, t2 = (BOX_LO - origin) / dirs, (BOX_HI - origin) / dirs
    near = np.nanmax(np.minimum(t1, t2), axis=1)
    far = np.nanmin(np.maximum(t1, t2), axis=1)
    t = np.minimum(t_floor, np.where((near <= far) & (near > 0), near, np.inf))
    return np.where(t <= MAX_RANGE_M, t, 0.0).reshape(rows.shape).astype(np.float32)


DEPTH = render()


def save_frame(folder: Path, stem: str = "frame", depth: np.ndarray = DEPTH,
               depth_name: str | None = None) -> tuple[Path, Path, np.ndarray]:
    folder.mkdir(parents=True, exist_ok=True)
    rgb = np.random.default_rng(0).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    image = folder / f"{stem}.png"
    Image.fromarray(rgb).save(image)
    depth_path = folder / (depth_name or f"{stem}_depth.npy")
    np.save(depth_path, depth)
    return image, depth_path, rgb


def read_png(path: Path) -> np.ndarray:
    with Image.open(path) as image:
        assert image.mode == "L" and image.size == (256, 256)
        return np.array(image)


def command(image, depth, out, *extra) -> list[str]:
    args = ["complete", str(image), "--floor", "geometric", "--method", "nn_propagation",
            "--samples", "2", "--out", str(out), "--quiet"]
    if depth is not None:
        args += ["--depth", str(depth)]
    return args + list(extra)


# ------------------------------------------------------------------ one frame
def test_complete_a_rendered_frame(tmp_path, capsys):
    image, depth_path, rgb = save_frame(tmp_path / "in")
    out = tmp_path / "out"
    assert main(command(image, depth_path, out, "--intrinsics", *INTRINSICS)) == 0
    assert "wrote" in capsys.readouterr().out

    names = {"observed_floor.png", "unobserved.png", "sample_0.png", "sample_1.png",
             "floor_probability.png", "variance.png", "overlay.png", "completion.yaml",
             "completion.pgm", "completion_scale.png", "completion_scale.yaml",
             "occupancy_grid.npz", "summary.json"}
    assert {path.name for path in out.iterdir()} == names
    frame = observe_frame(rgb, DEPTH, K, floor="geometric")
    observed = read_png(out / "observed_floor.png") > 127
    unobserved = read_png(out / "unobserved.png") > 127
    assert np.array_equal(observed, frame.observed_floor) and observed.any()
    assert np.array_equal(unobserved, frame.unobserved)
    samples = [read_png(out / f"sample_{k}.png") > 127 for k in range(2)]
    for sample in samples:
        assert np.array_equal(sample[~unobserved], observed[~unobserved])
    probability = read_png(out / "floor_probability.png")
    assert np.array_equal(probability, np.round(255 * np.mean(samples, axis=0)))
    assert read_png(out / "variance.png").shape == (256, 256)
    with Image.open(out / "overlay.png") as overlay:
        assert overlay.size[0] > overlay.size[1]

    summary = json.loads((out / "summary.json").read_text())
    assert summary["image"] == str(image) and summary["depth"] == str(depth_path)
    assert summary["intrinsics"] == K.to_dict()
    assert abs(summary["camera_height_m"] - HEIGHT_M) < 0.02
    normal = np.array(summary["plane_normal_camera"])
    assert math.degrees(math.acos(np.clip(normal @ TRUE_UP, -1, 1))) < 1.0
    assert summary["pitch_deg"] == pytest.approx(PITCH_DEG, abs=0.5)
    assert summary["inlier_ratio"] > 0.99 and 0.05 < summary["floor_coverage"] < 1
    assert summary["observed_floor_cells"] == observed.sum()
    assert (summary["method"], summary["checkpoint"], summary["samples"], summary["seed"]) == (
        "nn_propagation", None, 2, 0)
    for stage in ("loading", "depth", "segmentation", "backprojection", "downsampling",
                  "outliers", "plane", "rasterisation", "completion", "writing"):
        assert summary["timings"][stage] >= 0, stage

    # the ROS pair: 1.0 m forward, 0.5 m left of the camera, located by map_server's rule,
    # has the floor state of canonical cell (192 - 25.6, 128 - 12.8) -> (166, 115)
    meta = yaml.safe_load((out / "completion.yaml").read_text())
    with Image.open(out / meta["image"]) as image_file:
        pgm = np.array(image_file)
    res, (ox, oy, yaw) = meta["resolution"], meta["origin"]
    assert yaw == 0 and res == pytest.approx(1 / 25.6)
    x, y = 1.0, 0.5
    j = math.floor((x - ox) / res)                    # x = ox + (j + 0.5) res
    i = pgm.shape[0] - 1 - math.floor((y - oy) / res)  # y = oy + (H - i - 0.5) res
    assert abs(ox + (j + 0.5) * res - x) <= res / 2 and abs(oy + (pgm.shape[0] - i - 0.5)
                                                            * res - y) <= res / 2
    row, col = math.floor(192 - 25.6 * 1.0 + 0.5), math.floor(128 - 25.6 * 0.5 + 0.5)
    assert (row, col) == (166, 115)
    floor = probability >= 128
    assert (pgm[i, j] == 254) == floor[row, col]
    assert pgm[i, j] == 254  # it is observed floor in this scene
    # and every cell, by the same rule
    ii, jj = np.mgrid[0:256, 0:256]
    xs, ys = ox + (jj + 0.5) * res, oy + (256 - ii - 0.5) * res
    rows = np.floor(192.5 - 25.6 * xs).astype(int)
    cols = np.floor(128.5 - 25.6 * ys).astype(int)
    assert np.array_equal(pgm == 254, floor[rows, cols])


def test_existing_out_is_refused_and_overwrite_replaces(tmp_path, capsys):
    image, depth_path, _ = save_frame(tmp_path / "in")
    out = tmp_path / "out"
    out.mkdir()
    assert main(command(image, depth_path, out, "--intrinsics", *INTRINSICS)) == 2
    assert "already exists" in capsys.readouterr().err and list(out.iterdir()) == []
    assert main(command(image, depth_path, out, "--intrinsics", *INTRINSICS,
                        "--overwrite")) == 0
    assert (out / "summary.json").is_file()


@pytest.mark.parametrize("factor, warned", [(1.0, False), (0.25, True), (2.5, True)])
def test_an_implausible_camera_height_is_warned_of_and_the_map_still_written(
        tmp_path, capsys, factor, warned):
    """Depth in the wrong units scales the fitted camera height (1.25 m here) by the same
    factor: a quarter (a TUM scale of 5000 on millimetres) or 2.5 times is warned of."""
    image, depth_path, _ = save_frame(tmp_path / "in", depth=DEPTH * factor)
    out = tmp_path / "out"
    assert main(command(image, depth_path, out, "--intrinsics", *INTRINSICS)) == 0
    err = capsys.readouterr().err
    height = json.loads((out / "summary.json").read_text())["camera_height_m"]
    assert height == pytest.approx(HEIGHT_M * factor, rel=0.02)
    assert (f"flatlands complete: warning: frame.png: the camera is {height:.2f} m above the "
            "fitted floor" in err) == warned, err
    assert ("check --depth-scale" in err) == warned


# ------------------------------------------------------------------ bad input
def wrong_size(folder: Path) -> Path:
    path = folder / "small.npy"
    np.save(path, DEPTH[:60])
    return path


def all_zero(folder: Path) -> Path:
    path = folder / "zero.npy"
    np.save(path, np.zeros_like(DEPTH))
    return path


BAD_INPUTS = {
    # name: (how to build the depth argument, extra arguments, expected words)
    "missing image": (None, ["--intrinsics", *INTRINSICS], ["nope.png", "not found"]),
    "missing depth": (lambda folder: folder / "absent.npy", ["--intrinsics", *INTRINSICS],
                      ["absent.npy", "not found"]),
    "wrong depth size": (wrong_size, ["--intrinsics", *INTRINSICS],
                         ["small.npy", "160 x 60, the image is 160 x 120"]),
    "all-zero depth": (all_zero, ["--intrinsics", *INTRINSICS],
                       ["zero.npy", "no valid measurement"]),
    "zero focal length": ("depth", ["--intrinsics", "0", "80", "80", "60"],
                          ["--intrinsics", "fx must be a finite number > 0"]),
    "principal point outside": ("depth", ["--intrinsics", "80", "80", "500", "60"],
                                ["--intrinsics", "principal point"]),
    "depth without intrinsics": ("depth", [], ["needs --intrinsics"]),
    "unknown method": ("depth", ["--intrinsics", *INTRINSICS, "--method", "magic"],
                       ["--method", "unknown method 'magic'"]),
    "rejected frame": ("wall", ["--intrinsics", *INTRINSICS], ["frame rejected"]),
    "negative outlier ratio": ("depth", ["--intrinsics", *INTRINSICS, "--outlier-std-ratio",
                                         "-1"], ["--outlier-std-ratio", "must be a number > 0"]),
    "segmentation model without segformer": ("depth", ["--intrinsics", *INTRINSICS,
                                                       "--seg-model", "models/segformer"],
                                             ["--seg-model", "only with --floor segformer",
                                              "the floor here is geometric"]),
    "hub depth model offline": ("depth", ["--depth-model", "apple/DepthPro-hf-not-cached"],
                                ["hub model apple/DepthPro-hf-not-cached",
                                 "huggingface-cli download"]),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, case):
    build, extra, words = BAD_INPUTS[case]
    image, depth_path, _ = save_frame(tmp_path / "in")
    np.save(tmp_path / "in" / "wall.npy", np.full_like(DEPTH, 4.0))
    if case == "missing image":
        image = tmp_path / "in" / "nope.png"
    if build == "wall":
        depth_path = tmp_path / "in" / "wall.npy"
    elif callable(build):
        depth_path = build(tmp_path / "in")
    out = tmp_path / "out"
    try:
        status = main(command(image, depth_path, out, *extra))
    except SystemExit as exit_:  # a value refused as it is parsed: argparse's usage + error
        status = exit_.code
    assert status == 2
    error = capsys.readouterr().err
    assert error.splitlines()[-1].startswith("flatlands complete: error: ")
    for word in words:
        assert word in error, (case, error)
    assert not out.exists()
    assert sorted(path.name for path in tmp_path.iterdir()) == ["in"]


# ------------------------------------------------------------------ batch mode
def test_batch_folder_with_one_degenerate_frame(tmp_path, capsys):
    folder = tmp_path / "frames"
    # RGB and 16-bit millimetre depth share the folder: rgb_X.png -> depth_X.png
    for stem, depth in (("rgb_a", DEPTH), ("rgb_b", np.full_like(DEPTH, 4.0))):
        save_frame(folder, stem)
        Image.fromarray(np.round(depth * 1000).astype(np.uint16)).save(
            folder / f"depth_{stem[4:]}.png")
    for path in folder.glob("*.npy"):
        path.unlink()
    out = tmp_path / "out"
    assert main(command(folder, folder, out, "--intrinsics", *INTRINSICS,
                        "--depth-scale", "1000")) == 0
    captured = capsys.readouterr()
    assert "2 frames: 1 completed, 1 rejected, 0 with bad input" in captured.out
    assert "rgb_b.png: rejected:" in captured.err
    assert sorted(path.name for path in out.iterdir()) == ["frames.json", "rgb_a"]
    assert (out / "rgb_a" / "summary.json").is_file()
    report = json.loads((out / "frames.json").read_text())
    frames = report["frames"]
    assert [Path(frame["image"]).name for frame in frames] == ["rgb_a.png", "rgb_b.png"]
    assert [Path(frame["depth"]).name for frame in frames] == ["depth_a.png", "depth_b.png"]
    assert [frame["status"] for frame in frames] == ["completed", "rejected"]
    assert frames[0]["reason"] is None and frames[0]["output"] == str(out / "rgb_a")
    assert isinstance(frames[1]["reason"], str) and frames[1]["reason"]
    assert frames[1]["output"] is None
    assert frames[0]["timings"]["completion"] >= 0
    # frames are seeded by their stem: the batch seed is recorded with the frame's
    summary = json.loads((out / "rgb_a" / "summary.json").read_text())
    assert summary["seed"] == 0 and summary["frame_seed"] != 0


def test_a_batch_rerun_resumes_keeping_the_completed_frames(tmp_path, capsys):
    """The same command again completes only what is missing: a completed frame's folder is
    kept as it was, a frame added since (or rejected before) is done; other settings are
    refused unless --overwrite."""
    folder = tmp_path / "frames"
    save_frame(folder, "rgb_a", depth_name="depth_a.npy")
    out = tmp_path / "out"
    argv = command(folder, folder, out, "--intrinsics", *INTRINSICS)
    assert main(argv) == 0
    first = (out / "rgb_a" / "summary.json").stat().st_mtime_ns
    assert argv[argv.index("--floor") + 1] == "geometric"  # the default with a depth:
    argv = [word for index, word in enumerate(argv)  # naming it or not is one run
            if "--floor" not in argv[max(index - 1, 0):index + 1]]
    assert "--floor" not in argv and "geometric" not in argv
    save_frame(folder, "rgb_b", depth_name="depth_b.npy")  # arrived later
    capsys.readouterr()
    assert main(argv) == 0
    assert "2 frames: 2 completed (1 by an earlier run), 0 rejected" in capsys.readouterr().out
    assert (out / "rgb_a" / "summary.json").stat().st_mtime_ns == first
    report = json.loads((out / "frames.json").read_text())
    assert [Path(frame["image"]).name for frame in report["frames"]] == ["rgb_a.png", "rgb_b.png"]
    assert (out / "rgb_b" / "summary.json").is_file()
    # another seed: refused, naming it; --overwrite redoes every frame
    assert main([*argv, "--seed", "3"]) == 2
    assert ("frames.json: a batch of other settings (seed); use --overwrite to redo every "
            "frame, or another --out") in capsys.readouterr().err
    assert main([*argv, "--seed", "3", "--overwrite"]) == 0
    assert (out / "rgb_a" / "summary.json").stat().st_mtime_ns != first
    assert json.loads((out / "frames.json").read_text())["settings"]["seed"] == 3


def test_batch_depth_matching_rule(tmp_path):
    from flatlands.workflows.complete import match_depth

    images, depths = tmp_path / "images", tmp_path / "depths"
    images.mkdir()
    depths.mkdir()
    for name in ("depth_1.png", "rgb_1.npy", "rgb_2.npy", "rgb_2.png", "cam_3.npy"):
        (depths / name).write_bytes(b"")
    assert match_depth(images / "rgb_1.jpg", depths) == depths / "depth_1.png"
    assert match_depth(images / "rgb_2.jpg", depths) == depths / "rgb_2.png"
    assert match_depth(images / "cam_3.jpeg", depths) == depths / "cam_3.npy"
    assert match_depth(images / "rgb_4.jpg", depths) is None
    (images / "cam_5.png").write_bytes(b"")
    assert match_depth(images / "cam_5.png", images) is None  # never the image itself
