"""Single-view path feasibility in ``flatlands evaluate --paths``: a hand-made observation
whose answers are known."""

from __future__ import annotations

import csv
import json

import numpy as np

from flatlands.cli import main
from flatlands.evaluation.scoring import path_records
from flatlands.io.release import write_release
from flatlands.observation import Observation


def room_behind_a_wall(obs_id: str = "wall") -> Observation:
    """Floor everywhere but a wall across the map 60 cells ahead of the camera (row 132)
    with a door at columns 20-39; the camera sees the 40 rows right ahead of it."""
    floor = np.ones((256, 256), dtype=bool)
    floor[130:134, :] = False
    floor[130:134, 20:40] = True
    seen = np.zeros((256, 256), dtype=bool)
    seen[150:192, 100:156] = True
    return Observation(obs_id=obs_id, floor=floor, valid=np.ones((256, 256), dtype=bool),
                       observed_floor=floor & seen, unobserved=~seen, split="test",
                       source="ScanNet")


def test_all_floor_finds_every_path_but_only_some_hold_in_the_truth():
    obs = room_behind_a_wall()
    everything = np.ones((1, 1, 256, 256), dtype=bool)
    (record,) = path_records([obs], everything, goals=200)
    assert record["path_goals"] == 200 and record["path_found"] == 1.0
    # a straight line to a goal beyond the wall crosses it unless it passes the door; goals
    # this side of the wall are all fine
    assert 0.3 < record["path_feasible"] < 1.0
    truth = obs.floor[None, None].copy()
    (exact,) = path_records([obs], truth, goals=200)
    assert exact["path_feasible"] == 1.0 and exact["path_length_ratio"] == 1.0
    nothing = np.zeros((1, 1, 256, 256), dtype=bool)
    (blind,) = path_records([obs], nothing, goals=200)
    # only the robot's own footprint is free: no goal in U is reachable
    assert blind["path_found"] == 0.0 and blind["path_feasible"] == 0.0


def test_the_free_cells_plan_only_where_the_map_is_sure():
    obs = room_behind_a_wall()
    # two samples: one all floor, one the truth; they agree (the map's free cells) on the
    # truth's floor only, so the first sample's plans cross the wall and the free cells'
    # plans do not
    samples = np.stack([np.ones((256, 256), dtype=bool), obs.floor])[None]
    (record,) = path_records([obs], samples, goals=200)
    assert record["path_found"] == 1.0 and 0.3 < record["path_feasible"] < 1.0
    assert record["path_found_free"] == record["path_feasible_free"] == 1.0
    assert record["path_length_ratio_free"] == 1.0
    # a deterministic method's own probability: 0.9 but 0.5 on the wall, so P >= 0.8 marks
    # the truth's floor free although its one sample says floor everywhere
    probability = np.where(obs.floor, 0.9, 0.5)[None].astype(np.float32)
    (own,) = path_records([obs], samples[:, :1], goals=200, probability=probability)
    assert own["path_feasible"] == record["path_feasible"]
    assert own["path_found_free"] == own["path_feasible_free"] == 1.0
    # nothing sure: only the footprint is free
    (unsure,) = path_records([obs], samples[:, :1], goals=200,
                             probability=np.full((1, 256, 256), 0.7, dtype=np.float32))
    assert unsure["path_found_free"] == 0.0 and unsure["path_feasible_free"] == 0.0


def test_the_table_reads_evaluations_without_the_free_cell_plans():
    from flatlands.evaluation.tables import _path_cells

    old = {"paths": {"path_goals": [50.0, 0.0], "path_found": [1.0, 0.0],
                     "path_feasible": [0.5, 0.1], "path_length_ratio": [1.1, 0.0]}}
    cells = _path_cells(old)
    assert cells[4:] == ["–", "–", "–", "–"]
    new = {"paths": {**old["paths"], "path_found_free": [0.8, 0.0],
                     "path_feasible_free": [0.6, 0.0], "path_length_ratio_free": [1.2, 0.0]}}
    assert _path_cells(new)[-1] == "0.750"


def test_evaluate_paths_writes_the_columns_and_the_table(tmp_path):
    data = tmp_path / "release"
    write_release([room_behind_a_wall(f"o{i}") for i in range(2)], data)
    out = tmp_path / "evaluation"
    assert main(["evaluate", "--data", str(data), "--method", "all_floor", "--paths", "50",
                 "--out", str(out), "--quiet"]) == 0
    with open(out / "per_observation.csv") as stream:
        rows = list(csv.DictReader(stream))
    assert all(float(row["path_found"]) == 1.0 for row in rows)
    assert all(0 < float(row["path_feasible"]) < 1 for row in rows)
    # All-Floor is sure of every cell: its free cells are its sample
    assert all(row["path_feasible_free"] == row["path_feasible"] for row in rows)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["paths"]["path_goals"][0] == 50
    assert json.loads((out / "run.json").read_text())["paths"] == 50
    tables = (out / "tables.md").read_text()
    assert "## Path feasibility" in tables and "feasible / found" in tables
    # the report recomputes the table from the CSV
    report = tmp_path / "report"
    assert main(["report", str(out), "--out", str(report)]) == 0
    section = (report / "report.md").read_text().split("## Path feasibility")[1]
    assert "| all_floor | 1 | 50.000 ± 0.000 | 1.000 ± 0.000 |" in section
    plain = tmp_path / "plain"
    assert main(["evaluate", "--data", str(data), "--method", "all_floor", "--out",
                 str(plain), "--quiet"]) == 0
    assert "path_found" not in (plain / "per_observation.csv").read_text().splitlines()[0]
