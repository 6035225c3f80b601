"""Multi-view evidence: earlier poses behind the camera and their views united into O."""

from __future__ import annotations

import numpy as np
from tests.synthesis.test_camera import room_scene
from tests.synthesis.test_observe import two_rooms

from flatlands.synthesis.camera import CameraPose
from flatlands.synthesis.config import SynthesisConfig
from flatlands.synthesis.multiview import (
    canvas_world,
    earlier_poses,
    extra_observed,
    world_to_canvas,
)
from flatlands.synthesis.observe import egocentric_layers, observe_scene, synthesize
from flatlands.synthesis.visibility import viewshed

CONFIG = SynthesisConfig(supersampling=2)


def test_canvas_cells_map_back_to_themselves():
    pose = CameraPose(1.3, 3.1, 57.0)
    x, y = canvas_world(pose, CONFIG)
    row, col = world_to_canvas(x, y, pose, CONFIG)
    n = CONFIG.canvas_size
    assert np.array_equal(row, np.broadcast_to(np.arange(n)[:, None], (n, n)))
    assert np.array_equal(col, np.broadcast_to(np.arange(n)[None, :], (n, n)))
    # one metre ahead of the camera is 25.6 * s canvas cells up from it
    ahead = world_to_canvas(np.array([pose.x_m + np.cos(np.radians(57.0))]),
                            np.array([pose.y_m + np.sin(np.radians(57.0))]), pose, CONFIG)
    cam_row, cam_col = CONFIG.canvas_camera_rc
    assert (ahead[0][0], ahead[1][0]) == (int(np.floor(cam_row - 51.2)), int(cam_col))


def test_an_extra_view_from_the_same_pose_adds_nothing():
    scene = room_scene()
    pose = CameraPose(2.0, 4.0, 0.0)
    _, height, valid = egocentric_layers(scene, pose, CONFIG)
    own = viewshed(height, valid, CONFIG.canvas_cell_m, CONFIG.canvas_camera_rc,
                   CONFIG.camera)
    assert np.array_equal(extra_observed(scene, pose, [pose], CONFIG), own)


def test_a_view_from_behind_sees_the_floor_below_the_cameras_image():
    """At pitch 0 the floor nearer than nearest_floor_m (1.67 m) is below the image: a
    camera 2 m behind sees it, so the union observes it and the single view does not."""
    scene = room_scene()
    pose = CameraPose(2.5, 3.2, 0.0)
    behind = CameraPose(0.5, 3.2, 0.0)
    one = synthesize(scene, pose, CONFIG, obs_id="one")
    two = synthesize(scene, pose, CONFIG, obs_id="two", extra_poses=[behind])
    observed_one, observed_two = ~one.unobserved & one.valid, ~two.unobserved & two.valid
    assert (observed_one & ~observed_two).sum() == 0  # the union holds the single view
    row, col = CONFIG.camera_cell
    near = round(0.5 * CONFIG.cells_per_metre)   # 0.5 m ahead, nearer than the image's floor
    assert CONFIG.camera.nearest_floor_m > 0.5
    assert not observed_one[row - near, col] and observed_two[row - near, col]
    assert np.array_equal(two.floor, one.floor) and np.array_equal(two.valid, one.valid)
    assert two.metadata["observation"]["extra_views"] == [
        {"camera_floor_position_m": [0.5, 3.2], "heading_deg": 0.0}]


def test_earlier_poses_lie_behind_on_the_floor_and_repeat_under_a_seed():
    scene = two_rooms()
    pose = CameraPose(*_a_floor_point(scene), 30.0)
    poses = earlier_poses(scene, pose, 5, np.random.default_rng(4))
    assert poses == earlier_poses(scene, pose, 5, np.random.default_rng(4))
    heading = np.array([np.cos(np.radians(30.0)), np.sin(np.radians(30.0))])
    for other in poses:
        offset = np.array([other.x_m - pose.x_m, other.y_m - pose.y_m])
        assert 0.5 <= np.hypot(*offset) <= 2.0
        assert offset @ heading <= -0.5 * np.cos(np.radians(30.0)) + 1e-9  # behind
        assert abs(other.heading_deg - 30.0) <= 30.0
        assert scene.lookup(np.array([other.x_m]), np.array([other.y_m]))[0][0]


def test_a_multi_view_build_unites_views_and_a_one_view_build_is_unchanged():
    scene = two_rooms()
    one = SynthesisConfig(per_scene=3, max_attempts=40)
    multi = SynthesisConfig(per_scene=3, max_attempts=40, extra_views=2)
    single, _ = observe_scene(scene, one, seed=5, make_id=str)
    united, _ = observe_scene(scene, multi, seed=5, make_id=str)
    assert len(single) == len(united) > 0  # the same pose stream
    grew = 0
    for a, b in zip(single, united, strict=True):
        assert (a.metadata["observation"]["camera_position_m"]
                == b.metadata["observation"]["camera_position_m"])
        assert "extra_views" not in a.metadata["observation"]
        observed_a, observed_b = ~a.unobserved & a.valid, ~b.unobserved & b.valid
        assert not (observed_a & ~observed_b).any()
        grew += int((observed_b & ~observed_a).sum())
        b.check()
    assert grew > 0


def _a_floor_point(scene) -> tuple[float, float]:
    rows, cols = np.nonzero(scene.floor)
    middle = len(rows) // 2
    x = scene.origin_m[0] + (cols[middle] + 0.5) * scene.resolution_m
    y = scene.origin_m[1] + (scene.shape[0] - rows[middle] - 0.5) * scene.resolution_m
    return float(x), float(y)


def test_the_build_command_makes_multi_view_evidence(tmp_path):
    import json

    from flatlands.cli import main

    out = tmp_path / "multi"
    assert main(["build", "--from", "procedural", "--scenes", "1", "--per-scene", "2",
                 "--seed", "3", "--extra-views", "1", "--out", str(out), "--quiet"]) == 0
    config = json.loads((out / ".build" / "config.json").read_text())
    assert config["synthesis"]["extra_views"] == 1
    metadata = [json.loads(path.read_text()) for path in out.rglob("metadata.json")]
    assert metadata and all(len(m["observation"].get("extra_views", [])) <= 1
                            for m in metadata)
    assert any(m["observation"].get("extra_views") for m in metadata)
    one = tmp_path / "one"
    assert main(["build", "--from", "procedural", "--scenes", "1", "--per-scene", "2",
                 "--seed", "3", "--out", str(one), "--quiet"]) == 0
    assert "extra_views" not in json.loads((one / ".build" / "config.json").read_text())[
        "synthesis"]
