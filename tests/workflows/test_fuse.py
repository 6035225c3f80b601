"""``flatlands fuse`` on frames rendered here with known poses: a floor with a box seen by
two cameras, fused into one ROS map whose cells land where the world puts them."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image
from tests.frontend.test_outputs import read_map_server
from tests.zoo.test_zoo import _entry, _unet_run

from flatlands import zoo
from flatlands.cli import main

WIDTH, HEIGHT, FOCAL = 160, 120, 80.0
HEIGHT_M, PITCH_DEG = 1.25, 20.0
BOX_LO, BOX_HI = np.array([0.6, 2.6, 0.0]), np.array([1.2, 3.2, 0.7])  # world, metres


def camera_to_world(x: float, y: float, yaw: float, height: float = HEIGHT_M) -> np.ndarray:
    """A camera at floor point (x, y), ``height`` up, heading ``yaw`` (counter-clockwise
    from +y), pitched down by PITCH_DEG; columns of the rotation = camera x, y, z."""
    pitch = math.radians(PITCH_DEG)
    forward = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    right = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    axes = np.stack([right, -math.sin(pitch) * forward - math.cos(pitch) * up,
                     math.cos(pitch) * forward - math.sin(pitch) * up], axis=1)
    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = axes, (x, y, height)
    return transform


def render(pose: np.ndarray) -> np.ndarray:
    """z-depth (m) of the floor z = 0 and the box, 0 where nothing is hit within 8 m."""
    rows, cols = np.mgrid[0:HEIGHT, 0:WIDTH]
    rays = np.stack([(cols - WIDTH / 2) / FOCAL, (rows - HEIGHT / 2) / FOCAL,
                     np.ones(rows.shape)], axis=-1).reshape(-1, 3)
    dirs = rays @ pose[:3, :3].T
    origin = pose[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(dirs[:, 2] < 0, -origin[2] / dirs[:, 2], np.inf)
        t1, t2 = (BOX_LO - origin) / dirs, (BOX_HI - origin) / dirs
    near, far = np.nanmax(np.minimum(t1, t2), axis=1), np.nanmin(np.maximum(t1, t2), axis=1)
    t = np.minimum(t_floor, np.where((near <= far) & (near > 0), near, np.inf))
    return np.where(t <= 8.0, t, 0.0).reshape(rows.shape)


def write_log(path, poses) -> None:
    lines = []
    for index, pose in enumerate(poses):
        lines.append(f"{index} {index} {index + 1}")
        lines += [" ".join(f"{value:.12f}" for value in row) for row in pose]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture
def sequence(tmp_path):
    rgb_dir, depth_dir = tmp_path / "rgb", tmp_path / "depth"
    rgb_dir.mkdir()
    depth_dir.mkdir()
    poses = [camera_to_world(0.0, 0.0, 0.0),
             camera_to_world(-1.0, 1.5, math.radians(-30)),  # stepped left and ahead, turned right
             camera_to_world(0.0, 0.5, 0.0, height=-0.5),      # below the floor: a bad pose
             camera_to_world(0.0, 1.0, 0.0)]                  # its depth is missing
    rng = np.random.default_rng(0)
    for index, pose in enumerate(poses):
        Image.fromarray(rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)).save(
            rgb_dir / f"{index:03d}.png")
        if index != 3:
            depth = np.round(render(pose) * 1000).astype(np.uint16)
            Image.fromarray(depth).save(depth_dir / f"{index:03d}.png")
    write_log(tmp_path / "trajectory.log", poses)
    return tmp_path


def world_pixel(meta: dict, height: int, x: float, y: float) -> tuple[int, int]:
    """map_server's rule: pixel (i, j) has its centre at origin + ((j + 0.5) r,
    (H - i - 0.5) r)."""
    resolution, (origin_x, origin_y, _) = meta["resolution"], meta["origin"]
    j = math.floor((x - origin_x) / resolution)
    i = height - 1 - math.floor((y - origin_y) / resolution)
    return i, j


def test_two_views_fuse_where_the_world_puts_them(sequence, capsys):
    out = sequence / "fused"
    assert main(["fuse", str(sequence / "rgb"), "--depth", str(sequence / "depth"),
                 "--trajectory", str(sequence / "trajectory.log"), "--depth-scale", "1000",
                 "--intrinsics", str(FOCAL), str(FOCAL), str(WIDTH / 2), str(HEIGHT / 2),
                 "--method", "all_floor", "--every", "1", "--out", str(out),
                 "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_total"] == 4 and summary["frames_fused"] == 2
    assert summary["skipped"] == {"bad pose": 1, "missing depth": 1}
    assert summary["completions"] == 2
    records = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    assert [record["status"] for record in records] == ["fused", "fused", "skipped", "skipped"]
    assert records[1]["x_m"] == pytest.approx(-1.0, abs=0.02)
    assert records[1]["y_m"] == pytest.approx(1.5, abs=0.02)
    assert records[1]["yaw_deg"] == pytest.approx(-30.0, abs=0.5)
    meta = yaml.safe_load((out / "map.yaml").read_text())
    assert meta["mode"] == "trinary" and meta["resolution"] == pytest.approx(1 / 25.6)
    levels = np.asarray(Image.open(out / "map.pgm"))

    def level(x: float, y: float) -> int:
        return int(levels[world_pixel(meta, levels.shape[0], x, y)])

    # the box top is seen (not floor) by both cameras; open floor beside it is free
    assert level(0.9, 2.7) == 0
    assert level(-0.5, 2.5) == 254
    # floor only the second camera sees (left of the first camera's view) is free
    assert level(-2.6, 3.2) == 254
    # cells of the grown grid outside both completion windows: unknown, and transparent in
    # the probability image
    unknown = levels == 205
    assert unknown.any() and summary["unknown_cells"] == unknown.sum()
    alpha = np.asarray(Image.open(out / "floor_probability.png"))[..., 3]
    assert np.array_equal(alpha == 0, unknown)
    for name in ("variance.png", "trajectory.png"):
        assert (out / name).is_file()
    printed = capsys.readouterr()
    assert "fused 2 of 4 frames" in printed.out and "warning" not in printed.err
    # the probabilities in ROS's own encodings, read back by the independent reader: one
    # view of floor is P = sigmoid(logit 0.8), of the box top sigmoid(-logit 0.8) or, seen
    # twice, sigmoid(-2 logit 0.8); All-Floor's completed cells P = 1
    scale, scale_meta = read_map_server(out / "map_scale.yaml")
    assert scale_meta["mode"] == "scale" and scale_meta["origin"] == meta["origin"]
    assert scale[world_pixel(meta, levels.shape[0], -2.6, 3.2)] == 20
    assert scale[world_pixel(meta, levels.shape[0], 0.9, 2.7)] in (80, 94)
    assert (scale[unknown] == -1).all() and (scale[levels == 254] <= 50).all()  # P >= 0.5
    grid = np.load(out / "occupancy_grid.npz")
    assert grid["data"].dtype == np.int8 and grid["data"].shape == levels.shape
    assert list(grid["origin"]) == [*meta["origin"][:2], 0.0, 0.0, 0.0, 0.0, 1.0]
    assert grid["resolution"] == meta["resolution"] and grid["height"] == levels.shape[0]
    # nav_msgs rows run bottom-up; the 8-bit scale image rounds P to 1/255
    assert np.abs(grid["data"][::-1].astype(int) - scale).max() <= 1
    assert np.array_equal(grid["data"][::-1] == -1, unknown)
    # an observed cell has 0.01 <= P <= 0.99 (occupancy 1..99), a completed one P = 1 (or
    # 0 where the window's nearest cell was observed non-floor): the variance image shows
    # the completed cells only, also those the second frame then observed
    occupancy = grid["data"][::-1]
    variance_alpha = np.asarray(Image.open(out / "variance.png"))[..., 3]
    assert (variance_alpha[occupancy == 0] > 0).all()
    assert (variance_alpha[(occupancy > 0) & (occupancy < 100)] == 0).all()


def test_a_learned_method_fuses_with_its_fusion_variant_unless_told(sequence, empty_zoo):
    run = _unet_run(sequence)
    zoo.ship_model(run, _entry("unet-one-view"))
    zoo.ship_model(run, _entry("unet-multi-view", default=False), fusion_default=True)
    argv = ["fuse", str(sequence / "rgb"), "--depth", str(sequence / "depth"), "--trajectory",
            str(sequence / "trajectory.log"), "--depth-scale", "1000", "--intrinsics",
            str(FOCAL), str(FOCAL), str(WIDTH / 2), str(HEIGHT / 2), "--method", "unet",
            "--every", "4", "--quiet"]
    for extra, expected in (([], str(empty_zoo / "unet-multi-view")),
                            (["--checkpoint", "unet-one-view"], "unet-one-view")):
        out = sequence / f"fused-{len(extra)}"
        assert main([*argv, *extra, "--out", str(out)]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["checkpoint"] == expected and summary["completions"] == 1


def test_a_malformed_trajectory_stops_with_its_line(sequence, capsys):
    (sequence / "bad.log").write_text("0 0 1\n1 0 0\n")
    assert main(["fuse", str(sequence / "rgb"), "--depth", str(sequence / "depth"),
                 "--trajectory", str(sequence / "bad.log"), "--intrinsics", "80", "80", "80",
                 "60", "--method", "all_floor", "--out", str(sequence / "out"),
                 "--quiet"]) == 2
    assert "bad.log:2: truncated record" in capsys.readouterr().err
    assert not (sequence / "out").exists()


@pytest.mark.parametrize("name, rule", [("missing", "FRAMES not found"),
                                        ("trajectory.log", "FRAMES must be a folder of images")])
def test_frames_that_are_not_a_folder_or_a_bag_stop_with_the_rule(sequence, capsys, name,
                                                                   rule):
    assert main(["fuse", str(sequence / name), "--depth", str(sequence / "depth"),
                 "--trajectory", str(sequence / "trajectory.log"), "--intrinsics", "80", "80",
                 "80", "60", "--method", "all_floor", "--out", str(sequence / "out"),
                 "--quiet"]) == 2
    assert f"{sequence / name}: {rule}" in capsys.readouterr().err
    assert not (sequence / "out").exists()


def test_a_run_that_fuses_no_frame_names_each_reason_and_writes_nothing(sequence, capsys):
    depth = sequence / "depth-bad-pose-only"
    depth.mkdir()
    (sequence / "depth" / "002.png").rename(depth / "002.png")  # the camera below the floor
    argv = ["fuse", str(sequence / "rgb"), "--trajectory", str(sequence / "trajectory.log"),
            "--depth-scale", "1000", "--intrinsics", str(FOCAL), str(FOCAL), str(WIDTH / 2),
            str(HEIGHT / 2), "--method", "all_floor", "--out", str(sequence / "out"),
            "--quiet"]
    assert main([*argv, "--depth", str(depth)]) == 2
    error = capsys.readouterr().err
    assert "no frame could be fused: 3 missing depth (first 000.png: missing depth); " in error
    assert "1 rejected floor fit (first 002.png: rejected floor fit: no floor plane below" in error
    assert not (sequence / "out").exists()
    # nothing was left behind, so the mended command runs without --overwrite
    (depth / "002.png").rename(sequence / "depth" / "002.png")
    assert main([*argv, "--depth", str(sequence / "depth")]) == 0


def test_a_frame_whose_file_cannot_be_read_is_skipped_and_counted(sequence):
    depth = sequence / "depth" / "001.png"
    depth.write_bytes(depth.read_bytes()[:200])  # truncated
    out = sequence / "fused"
    assert main(["fuse", str(sequence / "rgb"), "--depth", str(sequence / "depth"),
                 "--trajectory", str(sequence / "trajectory.log"), "--depth-scale", "1000",
                 "--intrinsics", str(FOCAL), str(FOCAL), str(WIDTH / 2), str(HEIGHT / 2),
                 "--method", "all_floor", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_fused"] == 1
    assert summary["skipped"] == {"unreadable frame": 1, "bad pose": 1, "missing depth": 1}
    records = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    assert records[1]["reason"].startswith(f"unreadable frame: {depth}: ")


def test_depth_in_the_wrong_units_is_warned_of(sequence, capsys):
    """A depth scale 4 times too large puts the first camera 0.31 m above its floor."""
    out = sequence / "fused"
    assert main(["fuse", str(sequence / "rgb"), "--depth", str(sequence / "depth"),
                 "--trajectory", str(sequence / "trajectory.log"), "--depth-scale", "4000",
                 "--intrinsics", str(FOCAL), str(FOCAL), str(WIDTH / 2), str(HEIGHT / 2),
                 "--method", "all_floor", "--out", str(out), "--quiet"]) == 0
    assert ("flatlands fuse: warning: 000.png: the camera is 0.31 m above the fitted floor"
            in capsys.readouterr().err)


@pytest.mark.parametrize("change, rule", [
    (("--depth-scale", None), "--depth-scale: the depth files are 16-bit PNGs"),
    (("--intrinsics", "0"), "--intrinsics: fx and fy must be numbers > 0, got 0 and 80"),
])
def test_an_option_every_frame_needs_is_checked_once_up_front(sequence, capsys, change, rule):
    argv = ["fuse", str(sequence / "rgb"), "--depth", str(sequence / "depth"),
            "--trajectory", str(sequence / "trajectory.log"), "--depth-scale", "1000",
            "--intrinsics", str(FOCAL), str(FOCAL), str(WIDTH / 2), str(HEIGHT / 2),
            "--method", "all_floor", "--out", str(sequence / "out"), "--quiet"]
    option, value = change
    at = argv.index(option)
    argv = argv[:at] + argv[at + 2:] if value is None else [
        *argv[:at + 1], value, *argv[at + 2:]]
    assert main(argv) == 2
    assert f"flatlands fuse: error: {rule}" in capsys.readouterr().err
    assert not (sequence / "out").exists()


def test_tum_frames_take_their_own_depth_else_the_nearest_within_20_ms(sequence):
    from scipy.spatial.transform import Rotation

    rgb, depth = sequence / "tum-rgb", sequence / "tum-depth"
    rgb.mkdir()
    depth.mkdir()
    poses = [camera_to_world(0.0, 0.0, 0.0), camera_to_world(-1.0, 1.5, math.radians(-30)),
             camera_to_world(0.0, 1.0, 0.0)]
    # image time, depth file time: its own stem, 12 ms later, 30 ms later (too far)
    times = [(100.0, 100.0), (101.0, 101.012), (102.0, 102.030)]
    lines = []
    for index, ((image_time, depth_time), pose) in enumerate(zip(times, poses, strict=True)):
        (sequence / "rgb" / f"{index:03d}.png").replace(rgb / f"{image_time:.6f}.png")
        Image.fromarray(np.round(render(pose) * 1000).astype(np.uint16)).save(
            depth / f"{depth_time:.6f}.png")
        quaternion = Rotation.from_matrix(pose[:3, :3]).as_quat()  # x, y, z, w
        lines.append(" ".join(f"{value:.9f}" for value in (image_time, *pose[:3, 3],
                                                              *quaternion)))
    (sequence / "groundtruth.txt").write_text("\n".join(lines) + "\n")
    out = sequence / "fused-tum"
    assert main(["fuse", str(rgb), "--depth", str(depth), "--trajectory",
                 str(sequence / "groundtruth.txt"), "--depth-scale", "1000", "--intrinsics",
                 str(FOCAL), str(FOCAL), str(WIDTH / 2), str(HEIGHT / 2), "--method",
                 "all_floor", "--out", str(out), "--quiet"]) == 0
    records = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    assert [Path(record["depth"]).name if record["depth"] else None for record in records] \
        == ["100.000000.png", "101.012000.png", None]
    assert [record["status"] for record in records] == ["fused", "fused", "skipped"]
    assert records[1]["x_m"] == pytest.approx(-1.0, abs=0.02)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["skipped"] == {"missing depth": 1}


@pytest.mark.parametrize("ros1", [False, True], ids=["ROS 2 bag", "ROS 1 bag"])
def test_a_bag_fuses_like_its_files_and_its_map_bag_matches_the_map(sequence, tmp_path,
                                                                  write_ros2_bag, ros1):
    from rosbags.highlevel import AnyReader

    poses = [camera_to_world(0.0, 0.0, 0.0), camera_to_world(-1.0, 1.5, math.radians(-30))]
    frames = []
    for index, pose in enumerate(poses):
        rgb = np.asarray(Image.open(sequence / "rgb" / f"{index:03d}.png"))
        depth = np.asarray(Image.open(sequence / "depth" / f"{index:03d}.png"))
        frames.append((10.0 + index, rgb, depth, pose))
    bag = write_ros2_bag(tmp_path / ("recording.bag" if ros1 else "recording"), frames,
                         (FOCAL, FOCAL, WIDTH / 2, HEIGHT / 2), ros1_bag=ros1)
    out = tmp_path / "from_bag"
    assert main(["fuse", str(bag), "--method", "all_floor", "--every", "1", "--map-bag",
                 "--out", str(out), "--quiet"]) == 0
    files = tmp_path / "from_files"
    (tmp_path / "two.log").write_text("".join(
        f"{i} {i} {i + 1}\n" + "\n".join(" ".join(f"{v:.12f}" for v in row) for row in pose)
        + "\n" for i, pose in enumerate(poses)))
    (tmp_path / "rgb2").mkdir()
    for index in range(2):
        (tmp_path / "rgb2" / f"{index:03d}.png").write_bytes(
            (sequence / "rgb" / f"{index:03d}.png").read_bytes())
    assert main(["fuse", str(tmp_path / "rgb2"), "--depth", str(sequence / "depth"),
                 "--trajectory", str(tmp_path / "two.log"), "--depth-scale", "1000",
                 "--intrinsics", str(FOCAL), str(FOCAL), str(WIDTH / 2), str(HEIGHT / 2),
                 "--method", "all_floor", "--every", "1", "--out", str(files),
                 "--quiet"]) == 0
    levels = np.asarray(Image.open(out / "map.pgm"))
    assert np.array_equal(levels, np.asarray(Image.open(files / "map.pgm")))
    with AnyReader([out / "map.bag"]) as reader:
        messages = [reader.deserialize(raw, connection.msgtype)
                    for connection, _, raw in reader.messages()]
    assert len(messages) == 2  # one grid per completion
    last = messages[-1]
    grid = np.asarray(last.data, dtype=np.int16).reshape(last.info.height, last.info.width)
    # nav_msgs rows run bottom-up and hold 100 (1 - P): free in the PGM (P >= 0.5) is
    # 0..50, occupied 51..100, unknown -1
    grid = grid[::-1]
    trinary = np.where(grid < 0, 205, np.where(grid <= 50, 254, 0))
    assert np.array_equal(trinary, levels)
    assert (grid[levels == 254] < 50).any() and (grid[levels == 0] > 50).all()
    meta = yaml.safe_load((out / "map.yaml").read_text())
    assert (last.info.origin.position.x, last.info.origin.position.y) == pytest.approx(
        tuple(meta["origin"][:2]))
    # the same run again into the same folder without --map-bag leaves no stale bag
    assert main(["fuse", str(bag), "--method", "all_floor", "--every", "1", "--overwrite",
                 "--out", str(out), "--quiet"]) == 0
    assert (out / "map.pgm").is_file() and not (out / "map.bag").exists()


def test_the_fused_map_rule_keeps_unsure_completions_unknown():
    from flatlands.workflows.fuse import trinary_map

    probability = np.array([[0.6, 0.4, 0.9, 0.5, 0.1, np.nan]])
    observed = np.array([[True, True, False, False, False, False]])
    # observed: by the log-odds' sign; completed: by the thresholds; nothing: unknown
    assert trinary_map(probability, observed).tolist() == [[254, 0, 254, 205, 0, 205]]
    assert trinary_map(probability, observed, 0.5, 0.4).tolist() == [[254, 0, 254, 254, 0,
                                                                      205]]


def test_the_fused_map_is_free_only_where_every_sample_says_floor(sequence):
    from flatlands.workflows.fuse import trinary_map

    probability = np.array([[0.9, 0.9, 0.9, 0.1]])
    agree = np.array([[1.0, 0.0, np.nan, 0.0]])  # NaN: a one-sample completion
    assert trinary_map(probability, np.zeros((1, 4), bool), agree=agree).tolist() == [
        [254, 205, 254, 0]]
    # through fuse: K = 8 random completions, free from P = 0.5 on, yet a completed cell is
    # free only where all 8 say floor (P = 1, occupancy 0)
    out = sequence / "random"
    assert main(["fuse", str(sequence / "rgb"), "--depth", str(sequence / "depth"),
                 "--trajectory", str(sequence / "trajectory.log"), "--depth-scale", "1000",
                 "--intrinsics", str(FOCAL), str(FOCAL), str(WIDTH / 2), str(HEIGHT / 2),
                 "--method", "uniform_random", "-K", "8", "--free-threshold", "0.5",
                 "--every", "1", "--out", str(out), "--quiet"]) == 0
    levels = np.asarray(Image.open(out / "map.pgm"))
    occupancy = np.load(out / "occupancy_grid.npz")["data"][::-1]
    completed = (occupancy >= 0) & (np.asarray(Image.open(out / "variance.png"))[..., 3] > 0)
    assert (occupancy[completed & (levels == 254)] == 0).all()
    disagree = completed & (occupancy > 0) & (occupancy <= 50)  # 0.5 <= P < 1
    assert disagree.sum() > 1000 and (levels[disagree] == 205).all()
    assert (levels[completed & (occupancy == 0)] == 254).all()
