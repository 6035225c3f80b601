"""The fusion study along trajectories: paths through free space, the truth on the fused
map, odometry drift, and the study end to end on a procedural scene."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from tests.zoo.test_zoo import _entry, _unet_run

from flatlands import zoo
from flatlands.cli import main
from flatlands.evaluation.trajectory_tables import recall_cell
from flatlands.scenes.scene import BEVScene, SceneMetadata
from flatlands.workflows.fuse import marked_free
from flatlands.workflows.trajectory_study import (
    MIN_PATH_M,
    _noisy,
    free_space_scores,
    robot_path,
    truth_on_map,
)


def corridor_scene() -> BEVScene:
    """An L of floor 1 m wide at 0.1 m cells: along the bottom (y in [0, 1]) from x = 0 to
    8 m, then up the right end (x in [7, 8]) to y = 6 m; world origin at the bottom-left."""
    rows, cols = 60, 80
    floor = np.zeros((rows, cols), dtype=bool)
    floor[rows - 10:, :] = True       # y in [0, 1)
    floor[:, cols - 10:] = True       # x in [7, 8)
    return BEVScene(floor=floor, height=np.zeros((rows, cols), dtype=np.float32),
                    valid=np.ones((rows, cols), dtype=bool), resolution_m=0.1,
                    origin_m=(0.0, 0.0), metadata=SceneMetadata("Test", "corridor"))


def test_the_robot_drives_the_length_of_the_free_space_facing_along_it():
    scene = corridor_scene()
    path = robot_path(scene, 12, np.random.default_rng(0))
    assert path is not None and len(path) == 12
    for x, y, _ in path:  # every pose on floor, at least the robot radius from the walls
        col, row = int(x / 0.1), scene.shape[0] - 1 - int(y / 0.1)
        assert scene.floor[row, col]
        assert 0.2 < (y if y < 1 else x - 7) < 0.8
    length = sum(math.dist(a[:2], b[:2]) for a, b in itertools.pairwise(path))
    assert length >= MIN_PATH_M
    # headings follow the corridor: along x on the bottom leg, along y on the right leg
    for x, y, heading in path[1:-2]:  # the ends may turn into the corners
        if x < 6:
            assert min(abs(heading), abs(abs(heading) - 180)) < 30
        elif y > 2:
            assert abs(abs(heading) - 90) < 30


def test_a_scene_without_a_long_path_gives_none():
    scene = corridor_scene()
    floor = np.zeros_like(scene.floor)
    floor[20:30, 20:30] = True  # a 1 m x 1 m room: no path of MIN_PATH_M
    small = BEVScene(floor=floor, height=scene.height, valid=scene.valid,
                     resolution_m=0.1, origin_m=(0.0, 0.0), metadata=scene.metadata)
    assert robot_path(small, 5, np.random.default_rng(0)) is None


def test_the_truth_lands_on_the_map_where_the_first_frame_sees_it():
    scene = corridor_scene()
    # the map's floor frame: origin at world (1, 0.5), forward = world +x, right = world -y
    world_to_floor = np.eye(4)
    world_to_floor[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    world_to_floor[:3, 3] = world_to_floor[:3, :3] @ -np.array([1.0, 0.5, 0.0])
    floor, valid = truth_on_map(scene, world_to_floor, (192.0, 128.0), (256, 256))
    # 3 m forward (world x = 4, y = 0.5) is the corridor; 3 m to the left (world y = 3.5,
    # x = 1) is not floor but inside the scene; 2 m behind (world x = -1) is off the scene
    cells = 25.6 * 3
    assert floor[round(192 - cells), 128]
    assert valid[192, round(128 - cells)] and not floor[192, round(128 - cells)]
    assert not valid[round(192 + 25.6 * 2), 128] and valid[round(192 + 25.6 * 0.5), 128]


def test_odometry_drift_is_a_random_walk_from_the_first_pose():
    poses = [np.eye(4) for _ in range(30)]
    for index, pose in enumerate(poses):
        pose[0, 3] = index * 0.5
    exact = _noisy(poses, 0.0, 0.0, np.random.default_rng(0))
    assert all(np.array_equal(a, b) for a, b in zip(exact, poses, strict=True))
    drifted = _noisy(poses, 0.05, 1.0, np.random.default_rng(0))
    assert np.array_equal(drifted[0], poses[0])
    errors = [float(np.hypot(*(d[:2, 3] - p[:2, 3]))) for d, p in zip(drifted, poses,
                                                                     strict=True)]
    assert errors[-1] > errors[1] > 0
    for moved in drifted:  # still rigid
        np.testing.assert_allclose(moved[:3, :3] @ moved[:3, :3].T, np.eye(3), atol=1e-12)


def test_free_space_scores_count_the_never_observed_cells_a_planner_would_use():
    nan = math.nan
    probability = np.array([[nan, 0.9, 0.5, 1.0],
                            [0.8, 0.79, nan, 0.2],
                            [1.0, 1.0, 1.0, 1.0]])
    observed = np.zeros((3, 4), dtype=bool)
    observed[2] = True                     # seen cells are not scored, whatever their P
    region = np.ones((3, 4), dtype=bool)
    region[1, 3] = False
    floor = np.array([[1, 1, 0, 0], [1, 1, 1, 0], [1, 0, 1, 1]], dtype=bool)
    scores = free_space_scores(probability, observed, floor, region)
    # marked free (P >= 0.8): (0, 1) floor, (0, 3) not, (1, 0) floor; the truly floor
    # never observed cells: (0, 0), (0, 1), (1, 0), (1, 1), (1, 2) -- NaN is never free
    assert scores["free_precision"] == pytest.approx(2 / 3)
    assert scores["free_recall"] == pytest.approx(2 / 5)
    cells, floors = scores["pbin"]["cells"], scores["pbin"]["floor"]
    assert sum(cells) == 7 and sum(floors) == 5
    # P = 0 (the two NaN cells), 0.5, 0.79, 0.8, 0.9 and 1 in bins 0, 5, 7, 8, 9 and 12
    assert [i for i, n in enumerate(cells) if n] == [0, 5, 7, 8, 9, 12]
    assert floors[0] == 2 and floors[12] == 0 and floors[8] == 1
    # K > 1: a sample said non-floor at (0, 3) (agreement 0), so only the two floor cells
    # stay free; NaN agreement (one sample) sets no condition
    agree = np.full((3, 4), nan)
    agree[0, 3] = 0.0
    agreed = free_space_scores(probability, observed, floor, region, agree=agree)
    assert agreed["free_precision"] == 1.0 and agreed["free_recall"] == pytest.approx(2 / 5)
    # the free cells a planner gets: never NaN, P >= 0.8, and no sample against
    assert marked_free(np.array([[nan, 0.9, 0.9, 0.5, 1.0]]),
                       np.array([[nan, 0.0, nan, 1.0, 1.0]])).tolist() == [
        [False, False, True, False, True]]
    nothing = free_space_scores(np.full((3, 4), 0.5), observed, floor, region)
    assert math.isnan(nothing["free_precision"]) and nothing["free_recall"] == 0
    assert recall_cell(nan, nan) == "–" and recall_cell(0.25, 0.99) == "0.250 (t = 0.99)"


def test_the_study_runs_end_to_end_and_repeats_under_its_seed(tmp_path, capsys):
    command = ["e2e", "--from", "procedural", "--scenes", "1", "--trajectory", "--frames",
               "4", "--seed", "3", "--methods", "all_floor", "--goals", "10", "--quiet"]
    assert main([*command, "--out", str(tmp_path / "a")]) == 0
    assert main([*command, "--out", str(tmp_path / "b")]) == 0
    first = json.loads((tmp_path / "a" / "trajectory_study.json").read_text())
    second = json.loads((tmp_path / "b" / "trajectory_study.json").read_text())
    assert first == second
    (entry,) = first["methods"]
    (row,) = entry["scenes"]
    assert len(row["iou"]) == len(row["iou_completed"]) == 4
    assert all(0 <= value <= 1 for value in row["iou"] + row["iou_completed"])
    assert 1 <= row["frames_to_final_iou"] <= 4 and 0 <= row["frames_saved"] < 1
    assert row["paths_observed"]["goals"] == row["paths_completed"]["goals"] <= 10
    # everything the robot observed stays in the completed map, so completion can only add
    # floor: with All-Floor every truly free goal near the path is reachable
    assert row["paths_completed"]["found"] >= row["paths_observed"]["found"]
    # its completed P is 1, so its free cells are its completed ones: the same plans
    assert row["paths_free"] == row["paths_completed"]
    # All-Floor completes every never observed cell in a window with P = 1: its free
    # precision is the floor share of its P = 1 bin, and it marks no cell below that
    assert row["pbin"]["cells"][1:-1] == [0] * (len(row["pbin"]["cells"]) - 2)
    assert row["free_precision"] == pytest.approx(
        row["pbin"]["floor"][-1] / row["pbin"]["cells"][-1])
    assert 0 < row["free_recall"] <= 1
    # above t = 0 its pooled curve is that one point: it reaches precision 0.98 only if
    # its map does (this scene's unseen cells are not 98 % floor, so t = 0 does not either)
    assert math.isnan(entry["means"]["recall_at_098"]) == (row["free_precision"] < 0.98)
    assert "all_floor: final IoU" in capsys.readouterr().out
    assert "| all_floor | 1 | 1 |" in (tmp_path / "a" / "trajectory_study.md").read_text()
    assert not math.isnan(entry["means"]["final_iou"])
    # the report gets the table and the curves
    report = tmp_path / "report"
    assert main(["report", str(tmp_path / "a"), "--out", str(report)]) == 0
    text = (report / "report.md").read_text()
    # the same means row as the study's own table (one formatter)
    (study_row,) = [line for line in (tmp_path / "a" / "trajectory_study.md").read_text()
                    .splitlines() if line.startswith("| all_floor | 1 | 1 |")]
    assert "## Fusion along trajectories" in text and study_row in text.splitlines()
    assert (report / "figures" / "trajectories_00.png").is_file()


def test_the_study_completes_with_the_fusion_variant_and_names_it(tmp_path, empty_zoo):
    run = _unet_run(tmp_path)
    zoo.ship_model(run, _entry("unet-one-view"))
    zoo.ship_model(run, _entry("unet-multi-view", default=False), fusion_default=True)
    assert main(["e2e", "--from", "procedural", "--scenes", "1", "--trajectory", "--frames",
                 "2", "--seed", "3", "--methods", "unet", "unet=unet-one-view", "--goals",
                 "5", "--quiet", "--out", str(tmp_path / "study")]) == 0
    study = json.loads((tmp_path / "study" / "trajectory_study.json").read_text())
    assert [entry["method"] for entry in study["methods"]] == [
        "unet (unet-multi-view)", "unet (unet-one-view)"]


def test_trajectory_needs_procedural_scenes(tmp_path):
    with pytest.raises(SystemExit):
        main(["e2e", "--from", "procedural", "--trajectory", "--out", str(tmp_path)])


def test_the_report_reads_studies_written_before_the_free_space_scores():
    from flatlands.report.build import trajectory_table

    means = {"final_iou": 0.4, "final_iou_completed": 0.8, "frames_saved": 0.5,
             "feasible_observed": 0.25, "feasible_completed": 0.5,
             "length_ratio_completed": 1.25}
    new = {**means, "free_precision": 0.9, "free_recall": 0.75, "found_free": 0.5,
           "feasible_free": 0.4}
    study = {"config": {"scenes": 2, "seed": 1, "frames": 4, "odometry_noise_m": 0.0,
                        "odometry_noise_deg": 0.0},
             "methods": [{"method": "old", "samples": 1, "scenes": [{}], "means": means},
                         {"method": "new", "samples": 4, "scenes": [{}, {}], "means": {
                             **new, "recall_at_098": 0.5, "threshold_at_098": 0.99}},
                         {"method": "never", "samples": 4, "scenes": [{}, {}], "means": {
                             **new, "recall_at_098": math.nan, "threshold_at_098": math.nan}}]}
    rows = trajectory_table(study).splitlines()[-3:]
    assert rows == [
        "| old | 1 | 1 | 0.400 | 0.800 | 50% | 25% | 50% | 1.250 | – | – | – |",
        "| new | 4 | 2 | 0.400 | 0.800 | 50% | 25% | 50% | 1.250 | 50% / 40% | 0.900 / 0.750 "
        "| 0.500 (t = 0.99) |",
        "| never | 4 | 2 | 0.400 | 0.800 | 50% | 25% | 50% | 1.250 | 50% / 40% | 0.900 / "
        "0.750 | – |"]
