"""Camera placement (SPEC §3): the 0.4 m floor grid, centre bias, the seeded pose stream."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from flatlands.errors import FlatLandsDataError
from flatlands.scenes.scene import BEVScene, SceneMetadata
from flatlands.synthesis.camera import (
    CameraPose,
    candidate_positions,
    candidate_weights,
    sample_poses,
)
from flatlands.synthesis.config import CameraConfig, SynthesisConfig

CONFIG = SynthesisConfig()


def room_scene(width_m: float = 6.0, depth_m: float = 4.0, resolution: float = 0.05,
               origin: tuple[float, float] = (-1.0, 2.0)) -> BEVScene:
    """A rectangular floor with a 0.5 m invalid margin and a 0.9 m x 0.9 m pillar at its
    middle (cells ``[41, 59] x [61, 79]`` for the defaults)."""
    margin = round(0.5 / resolution)
    cols = round(width_m / resolution) + 2 * margin
    rows = round(depth_m / resolution) + 2 * margin
    valid = np.zeros((rows, cols), bool)
    valid[margin:-margin, margin:-margin] = True
    height = np.zeros((rows, cols), np.float32)
    mid_r, mid_c, half = rows // 2, cols // 2, round(0.5 / resolution)
    height[mid_r - half + 1:mid_r + half, mid_c - half + 1:mid_c + half] = 1.25
    floor = valid & (height == 0)
    scene = BEVScene(floor=floor, height=height, valid=valid, resolution_m=resolution,
                     origin_m=origin, metadata=SceneMetadata("Procedural", "room"))
    scene.check()
    return scene


def test_candidates_lie_on_the_floor_grid():
    scene = room_scene()
    positions = candidate_positions(scene, CONFIG)
    steps = (positions - np.asarray(scene.origin_m) - 0.2) / 0.4
    assert np.allclose(steps, np.round(steps), atol=1e-9)
    on_floor, _, _ = scene.lookup(positions[:, 0], positions[:, 1])
    assert on_floor.all()
    # floor spans x in [-0.5, 5.5), y in [2.5, 6.5), minus the pillar [2.05, 2.95) x
    # [4.05, 4.95); grid x = -0.8 + 0.4 i -> -0.4 .. 5.2 (15 values), y = 2.2 + 0.4 j ->
    # 2.6 .. 6.2 (10); the pillar holds x in {2.4, 2.8} times y in {4.2, 4.6}
    assert len(positions) == 15 * 10 - 2 * 2
    assert not ((np.abs(positions[:, 0] - 2.6) < 0.3) & (np.abs(positions[:, 1] - 4.4) < 0.3)
                ).any()


def test_source_candidates_are_kept_only_on_floor():
    scene = room_scene()
    proposals = np.array([[0.0, 3.0], [2.5, 4.5], [-0.9, 3.0], [5.0, 6.0]])  # pillar, margin
    scene.camera_candidates = proposals
    positions = candidate_positions(scene, CONFIG)
    assert positions.tolist() == [[0.0, 3.0], [5.0, 6.0]]


def test_weights_favour_the_centre_with_the_documented_gaussian():
    scene = room_scene()
    positions = candidate_positions(scene, CONFIG)
    weights = candidate_weights(scene, positions, CONFIG)
    assert weights.sum() == pytest.approx(1.0)
    distance2 = ((positions - positions.mean(axis=0)) ** 2).sum(axis=1)
    order = np.argsort(distance2)
    assert np.all(np.diff(weights[order]) <= 1e-15)          # farther -> lighter
    rho2 = distance2.mean()
    i, j = order[0], order[-1]
    assert weights[j] / weights[i] == pytest.approx(
        math.exp(-(distance2[j] - distance2[i]) / (2 * rho2)))
    uniform = candidate_weights(scene, positions, SynthesisConfig(centre_bias=0.0))
    assert np.allclose(uniform, 1 / len(positions))


def test_same_seed_gives_the_same_poses_and_headings_are_multiples_of_ten():
    scene = room_scene()
    first = list(itertools.islice(sample_poses(scene, CONFIG, np.random.default_rng(5)), 300))
    again = list(itertools.islice(sample_poses(scene, CONFIG, np.random.default_rng(5)), 300))
    other = list(itertools.islice(sample_poses(scene, CONFIG, np.random.default_rng(6)), 300))
    assert first == again
    assert first != other
    assert all(isinstance(p, CameraPose) for p in first)
    headings = np.array([p.heading_deg for p in first])
    assert np.all((headings % 10 == 0) & (headings >= 0) & (headings < 360))
    assert len(set(headings)) == 36


def test_stream_covers_positions_before_repeating_and_never_repeats_a_pose_early():
    scene = room_scene()
    positions = candidate_positions(scene, CONFIG)
    count = len(positions)
    poses = list(itertools.islice(sample_poses(scene, CONFIG, np.random.default_rng(0)),
                                  3 * count))
    first_round = {(p.x_m, p.y_m) for p in poses[:count]}
    assert len(first_round) == count                          # every candidate once
    assert first_round == {tuple(map(float, xy)) for xy in positions}
    assert len(set(poses)) == len(poses)                      # no pose twice


def test_first_pose_is_drawn_by_weight_and_so_nearer_the_centre_than_uniform():
    scene = room_scene(width_m=12.0, depth_m=10.0)
    positions = candidate_positions(scene, CONFIG)
    weights = candidate_weights(scene, positions, CONFIG)
    distance = np.linalg.norm(positions - positions.mean(axis=0), axis=1)
    expected, uniform = float(weights @ distance), float(distance.mean())
    firsts = []
    for seed in range(1500):
        pose = next(sample_poses(scene, CONFIG, np.random.default_rng(seed)))
        firsts.append(math.hypot(*(np.array([pose.x_m, pose.y_m]) - positions.mean(axis=0))))
    standard_error = np.std(firsts) / math.sqrt(len(firsts))
    assert abs(np.mean(firsts) - expected) < 4 * standard_error
    assert expected < uniform - 8 * standard_error


def test_a_scene_without_floor_on_the_grid_is_an_error():
    scene = room_scene()
    scene.camera_candidates = np.array([[-0.9, 3.0]])          # in the invalid margin
    with pytest.raises(FlatLandsDataError, match="no camera candidate"):
        next(sample_poses(scene, CONFIG, np.random.default_rng(0)))


def test_config_round_trips_through_json_and_has_the_spec_values():
    config = SynthesisConfig(camera=CameraConfig(pitch_deg=-10.0), per_scene=12)
    assert SynthesisConfig(**json.loads(json.dumps(config.to_dict()))) == config
    default = SynthesisConfig()
    assert default.canvas_size == 1024 and default.canvas_cell_m == 10 / 1024
    assert default.canvas_camera_rc == (770.0, 514.0)
    assert default.camera.vfov_deg == pytest.approx(2 * math.degrees(math.atan(0.75)))
    assert default.camera.nearest_floor_m == pytest.approx(1.25 / 0.75)
    assert (default.headings, default.per_scene, default.max_attempts) == (36, 24, 500)
