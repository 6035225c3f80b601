"""Completing a front-end observation and writing its output folder.

The ROS map is checked against ``map_server``'s own pixel rule and against the project's
reader of ROS maps, not against the writer's formula.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml
from PIL import Image

from flatlands.errors import FlatLandsDataError
from flatlands.frontend import outputs
from flatlands.frontend.intrinsics import Intrinsics
from flatlands.frontend.outputs import (
    complete_observation,
    completion_from_samples,
    write_outputs,
)
from flatlands.frontend.pipeline import FrameObservation
from flatlands.frontend.rosmap_writer import ros_map_image, ros_map_origin
from flatlands.methods import create_method
from flatlands.scenes.rosmap import load_rosmap_scene

CELL_M = 1.0 / 25.6


def point_cell(forward_m: float, left_m: float) -> tuple[int, int]:
    """The canonical cell holding the floor point ``forward`` ahead and ``left`` to the left
    of the camera (SPEC §1 grid rule: right = +col)."""
    return math.floor(192.5 - 25.6 * forward_m), math.floor(128.5 - 25.6 * left_m)


def make_frame(observed_floor: np.ndarray, unobserved: np.ndarray,
               valid: np.ndarray | None = None) -> FrameObservation:
    valid = np.ones((256, 256), dtype=bool) if valid is None else valid
    unobserved = unobserved & valid
    mask = np.zeros((12, 16), dtype=bool)
    mask[8:] = True
    return FrameObservation(
        observed_floor=observed_floor, unobserved=unobserved, footprint=valid & ~unobserved,
        valid=valid, floor_mask=mask, depth_m=np.ones((12, 16), np.float32),
        intrinsics=Intrinsics(fx=10.0, fy=10.0, cx=8.0, cy=6.0, width=16, height=12),
        plane_normal_camera=np.array([0.0, -1.0, 0.0]), camera_height_m=1.25, pitch_deg=0.0,
        roll_deg=0.0, inlier_ratio=1.0, floor_coverage=float(mask.mean()),
        floor_pixels=int(mask.sum()), observed_floor_cells=int(observed_floor.sum()),
        timings={"depth": 0.0},
    )


@pytest.fixture
def frame() -> FrameObservation:
    """F_obs: a 20 x 20 block ahead of the camera; U: the left half of the map."""
    observed = np.zeros((256, 256), dtype=bool)
    observed[150:170, 130:150] = True
    unobserved = np.zeros((256, 256), dtype=bool)
    unobserved[:, :128] = True
    return make_frame(observed, unobserved)


def read_png(path) -> np.ndarray:
    with Image.open(path) as image:
        assert image.mode == "L"
        return np.array(image)


# ------------------------------------------------------------------ completion
def test_complete_observation_probability_and_variance(frame):
    method = create_method("uniform_random")
    completion = complete_observation(frame, method, samples=4, seed=3)
    samples = completion.samples
    assert samples.shape == (4, 256, 256) and samples.dtype == np.bool_
    outside = ~frame.unobserved
    assert all(np.array_equal(sample[outside], frame.observed_floor[outside])
               for sample in samples)
    p = samples.mean(axis=0)
    assert completion.floor_probability.dtype == np.float32
    assert np.allclose(completion.floor_probability, p)
    assert np.allclose(completion.variance, p * (1 - p))
    assert 0.0 < completion.variance.max() <= 0.25
    # the seed is the observation's seed, used as is
    again = method.complete(frame.observed_floor[None], frame.unobserved[None], 4, seed=[3])
    assert np.array_equal(again[0], samples)
    assert not np.array_equal(complete_observation(frame, method, 4, seed=4).samples, samples)


def test_completion_from_samples_checks_shape():
    with pytest.raises(ValueError, match="samples must have shape"):
        completion_from_samples(np.zeros((2, 64, 64), bool))


# ------------------------------------------------------------------ ROS map
def test_ros_map_origin_by_hand():
    # camera cell (192, 128) -> image pixel (i, j) = (128, 255 - 192 = 63), whose centre
    # must be (0, 0): origin = -(63.5, 127.5) cells
    assert ros_map_origin() == (-63.5 * CELL_M, -127.5 * CELL_M, 0.0)
    assert ros_map_origin()[:2] == (-2.48046875, -4.98046875)


def test_ros_map_puts_forward_left_where_map_server_looks(tmp_path):
    # nothing observed: the map is the completion; one floor cell at 1.0 m forward, 0.5 m
    # left, a second 2 m forward, 1 m right
    frame = make_frame(np.zeros((256, 256), dtype=bool), np.ones((256, 256), dtype=bool))
    floor = np.zeros((256, 256), dtype=bool)
    target = point_cell(1.0, 0.5)
    assert target == (166, 115)  # (192 - 25.6, 128 - 12.8) by the grid rule
    floor[target] = True
    floor[point_cell(2.0, -1.0)] = True
    completion = completion_from_samples(floor[None])
    write_outputs(tmp_path / "out", frame, completion, None, {})

    meta = yaml.safe_load((tmp_path / "out" / "completion.yaml").read_text())
    assert meta["image"] == "completion.pgm"
    assert meta["resolution"] == pytest.approx(CELL_M)
    assert meta["negate"] == 0 and meta["occupied_thresh"] == 0.65
    assert meta["free_thresh"] == 0.196 and meta["origin"][2] == 0.0
    with Image.open(tmp_path / "out" / "completion.pgm") as image:
        assert image.format == "PPM" and image.mode == "L"  # 8-bit binary PGM
        pixels = np.array(image)
    assert (tmp_path / "out" / "completion.pgm").read_bytes()[:2] == b"P5"
    assert sorted(np.unique(pixels).tolist()) == [0, 254]
    # map_server: pixel (i, j) has centre x = ox + (j + .5) r, y = oy + (H - i - .5) r
    ox, oy, _ = meta["origin"]
    res, height = meta["resolution"], pixels.shape[0]
    free_i, free_j = np.nonzero(pixels == 254)
    centres = sorted(zip((ox + (free_j + 0.5) * res).tolist(),
                         (oy + (height - free_i - 0.5) * res).tolist(), strict=True))
    expected = sorted([(1.0, 0.5), (2.0, -1.0)])
    for (x, y), (x_expected, y_expected) in zip(centres, expected, strict=True):
        assert abs(x - x_expected) <= res / 2 and abs(y - y_expected) <= res / 2

    # the same through the project's reader of ROS maps (BEVScene frame: x, y as in ROS)
    scene = load_rosmap_scene(tmp_path / "out" / "completion.yaml")
    assert scene.resolution_m == pytest.approx(CELL_M)
    rows = scene.floor.shape[0]
    i = rows - 1 - math.floor((0.5 - scene.origin_m[1]) / scene.resolution_m)
    j = math.floor((1.0 - scene.origin_m[0]) / scene.resolution_m)
    assert scene.floor[i, j] and scene.floor.sum() == 2
    assert scene.valid.all()  # 254 free, 0 occupied: no unknown cell


def test_ros_map_image_rotates_forward_to_the_right():
    floor = np.zeros((256, 256), dtype=bool)
    floor[0, :] = True  # the forward edge
    image = ros_map_image(floor)
    assert (image[:, 255] == 254).all() and (image[:, :255] == 0).all()
    floor = np.zeros((256, 256), dtype=bool)
    floor[:, 0] = True  # the left edge
    assert (ros_map_image(floor)[0] == 254).all()


# ------------------------------------------------------------------ the folder
def test_write_outputs_files_and_levels(tmp_path, frame):
    samples = np.zeros((2, 256, 256), dtype=bool)
    samples[:] = frame.observed_floor
    samples[0, 10:20, 10:20] = True  # a unobserved block half the samples call floor
    samples[:, 30:40, 10:20] = True  # one all the samples call floor
    completion = completion_from_samples(samples)
    written = write_outputs(tmp_path / "out", frame, completion, None,
                            {"timings": {"depth": 0.5}, "method": "test"})
    out = tmp_path / "out"
    names = {"observed_floor.png", "unobserved.png", "sample_0.png", "sample_1.png",
             "floor_probability.png", "variance.png", "overlay.png", "completion.yaml",
             "completion.pgm", "completion_scale.png", "completion_scale.yaml",
             "occupancy_grid.npz", "summary.json"}
    assert {path.name for path in out.iterdir()} == names
    assert not [path for path in tmp_path.iterdir() if path.name != "out"]  # no staging left
    assert np.array_equal(read_png(out / "observed_floor.png") > 127, frame.observed_floor)
    assert set(np.unique(read_png(out / "unobserved.png")).tolist()) == {0, 255}
    assert np.array_equal(read_png(out / "unobserved.png") > 127, frame.unobserved)
    for k in range(2):
        assert np.array_equal(read_png(out / f"sample_{k}.png") > 127, samples[k])
    probability, variance = read_png(out / "floor_probability.png"), read_png(
        out / "variance.png")
    assert probability[15, 15] == 128 and probability[35, 15] == 255 and probability[0, 0] == 0
    assert variance[15, 15] == 255 and variance[35, 15] == 0
    with Image.open(out / "overlay.png") as image:
        assert image.size[0] > image.size[1] > 100
    summary = json.loads((out / "summary.json").read_text())
    assert summary == written
    assert summary["method"] == "test" and summary["timings"]["depth"] == 0.5
    assert summary["timings"]["writing"] > 0
    assert set(summary["files"]) == names


def test_existing_output_is_refused_unless_overwrite(tmp_path, frame):
    completion = completion_from_samples(frame.observed_floor[None])
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("{}")  # an earlier output
    (out / "old.txt").write_text("old")
    with pytest.raises(FlatLandsDataError, match="already exists"):
        write_outputs(out, frame, completion, None, {})
    assert sorted(path.name for path in out.iterdir()) == ["old.txt", "summary.json"]
    write_outputs(out, frame, completion, None, {}, overwrite=True)
    assert not (out / "old.txt").exists() and (out / "summary.json").stat().st_size > 2
    assert [path.name for path in tmp_path.iterdir()] == ["out"]
    # a folder that is no earlier output is not replaced, even with overwrite
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    with pytest.raises(FlatLandsDataError, match="not a flatlands complete output"):
        write_outputs(tmp_path / "mine", frame, completion, None, {}, overwrite=True)
    assert [path.name for path in (tmp_path / "mine").iterdir()] == ["notes.txt"]


def test_an_error_while_writing_leaves_nothing(tmp_path, frame, monkeypatch):
    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(outputs, "write_ros_map", broken)
    completion = completion_from_samples(frame.observed_floor[None])
    with pytest.raises(OSError, match="disk full"):
        write_outputs(tmp_path / "out", frame, completion, None, {})
    assert list(tmp_path.iterdir()) == []



# ------------------------------------------------------------------ map_server, read back
def read_map_server(yaml_path) -> tuple[np.ndarray, dict]:
    """An independent reader written from the map_server documentation: occupancy
    p = (255 - v) / 255 (negate 0; v / 255 with negate 1); trinary: p > occupied_thresh ->
    100, p < free_thresh -> 0, else -1; scale: alpha below opaque -> -1, else the same
    thresholds with round((p - free) / (occupied - free) * 100) between them (Nav2).
    Returns the OccupancyGrid values as an image (row 0 = top) and the YAML."""
    meta = yaml.safe_load(yaml_path.read_text())
    with Image.open(yaml_path.parent / meta["image"]) as image:
        pixels = np.array(image.convert("LA"), dtype=np.float64)
    grey, alpha = pixels[..., 0], pixels[..., 1]
    occupancy = grey / 255 if meta["negate"] else (255 - grey) / 255
    free, occupied = meta["free_thresh"], meta["occupied_thresh"]
    values = np.full(grey.shape, -1.0)
    values[occupancy > occupied] = 100
    values[occupancy < free] = 0
    between = (occupancy >= free) & (occupancy <= occupied)
    if meta["mode"] == "scale":
        values[between] = np.round((occupancy[between] - free) / (occupied - free) * 100)
        values[alpha < 255] = -1
    return values.astype(np.int64), meta


def test_maps_say_free_occupied_and_unknown_by_the_rule(tmp_path):
    observed_floor = np.zeros((256, 256), dtype=bool)
    observed_floor[180:190, 120:130] = True  # seen floor
    unobserved = np.ones((256, 256), dtype=bool)
    unobserved[175:195, 115:135] = False      # seen: floor inside, non-floor around it
    valid = np.ones((256, 256), dtype=bool)
    valid[:, 250:] = False                    # a range limit on the right edge
    frame = make_frame(observed_floor, unobserved, valid)
    probability = np.full((256, 256), 0.5, dtype=np.float32)   # unknown
    probability[:50] = 0.9                                      # free
    probability[50:100] = 0.1                                   # occupied
    probability[100:120] = 0.85                                 # free by P, samples disagree
    samples = np.zeros((2, 256, 256), dtype=bool)
    samples[:, :50] = True
    samples[0, 100:120] = True
    samples[:, ~unobserved] = observed_floor[~unobserved]
    completion = completion_from_samples(samples, np.where(unobserved, probability,
                                                           observed_floor))
    summary = write_outputs(tmp_path / "out", frame, completion, None, {})
    out = tmp_path / "out"
    trinary, meta = read_map_server(out / "completion.yaml")
    canonical = np.rot90(trinary, k=1)  # back to row 0 = forward
    inside = valid & unobserved
    assert (canonical[:50][inside[:50]] == 0).all()             # free
    assert (canonical[50:100][inside[50:100]] == 100).all()     # occupied
    assert (canonical[100:120][inside[100:120]] == -1).all()    # the samples disagree
    assert (canonical[120:175][inside[120:175]] == -1).all()    # P between thresholds
    assert (canonical[observed_floor] == 0).all()
    assert (canonical[~unobserved & ~observed_floor] == 100).all()
    assert (canonical[:, 250:] == -1).all()                     # outside V
    scale, scale_meta = read_map_server(out / "completion_scale.yaml")
    assert scale_meta["mode"] == "scale"
    scale = np.rot90(scale, k=1)
    expected = np.round(100 * (1 - completion.floor_probability)).astype(np.int64)
    assert np.array_equal(scale[valid], expected[valid])       # the probability itself
    assert (scale[~valid] == -1).all()
    grid = np.load(out / "occupancy_grid.npz")
    assert grid["data"].dtype == np.int8 and list(grid["origin"][:2]) == meta["origin"][:2]
    # nav_msgs rows run bottom-up: flip the image to compare
    assert np.array_equal(grid["data"][::-1].astype(np.int64), np.rot90(
        np.where(valid, expected, -1), k=-1))
    assert "P(floor) >= 0.8" in summary["map_rule"]
    # the summary counts the map's cells as the reader sees them
    assert summary["map_cells"] == {"free": int((trinary == 0).sum()),
                                    "occupied": int((trinary == 100).sum()),
                                    "unknown": int((trinary == -1).sum())}
    assert sum(summary["map_cells"].values()) == 256 * 256
    assert (out / "completion.yaml").read_text().endswith("\n")


def test_a_unet_map_is_unknown_where_its_sigmoid_is_unsure(tmp_path):
    import torch

    from flatlands.training.checkpoint import save_model
    from flatlands.training.objectives.masked_bce import UNetObjective

    torch.manual_seed(0)
    objective = UNetObjective.from_saved(dict(base_channels=4, depth=2, norm_groups=2))
    modules = objective.build_modules()
    with torch.no_grad():  # a spread of sigmoid values around 0.5
        for parameter in modules["generator"].parameters():
            parameter.mul_(3.0)
    folder = save_model(tmp_path / "unet" / "best", objective, modules, resolution=32)
    method = create_method("unet", folder, device="cpu")
    observed = np.zeros((256, 256), dtype=bool)
    observed[180:190, 120:130] = True
    unobserved = np.ones((256, 256), dtype=bool)
    unobserved[175:195, 115:135] = False
    frame = make_frame(observed, unobserved)
    completion = complete_observation(frame, method, samples=1, seed=0)
    p = completion.floor_probability
    unsure = unobserved & (p > 0.2) & (p < 0.8)
    assert unsure.any() and (unobserved & (p >= 0.8)).any() | (unobserved & (p <= 0.2)).any()
    write_outputs(tmp_path / "out", frame, completion, None, {})
    trinary, _ = read_map_server(tmp_path / "out" / "completion.yaml")
    canonical = np.rot90(trinary, k=1)
    assert (canonical[unsure] == -1).all()
    assert (canonical[unobserved & (p >= 0.8)] == 0).all()
    # floor_probability.png shows the same probabilities
    shown = read_png(tmp_path / "out" / "floor_probability.png").astype(np.float64) / 255
    assert np.abs(shown - p).max() <= 0.5 / 255 + 1e-6
