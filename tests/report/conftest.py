"""A small release for the report tests: five views of one room (a multi-solution group)
and two other rooms, one of them from an OOD source; evaluate outputs of three methods."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flatlands.evaluation.runner import evaluate
from flatlands.evaluation.sources import method_source
from flatlands.io.release import write_release
from flatlands.observation import Observation

SIZE = 256

# (obs_id, source, scene, room rows, room cols, seen rows, seen cols)
VIEWS = [
    ("r0", "ScanNet", "room0", (40, 230), (30, 220), (110, 192), (70, 190)),
    ("r1", "ScanNet", "room0", (40, 230), (30, 226), (115, 192), (75, 185)),
    ("r2", "ScanNet", "room0", (36, 230), (30, 220), (112, 192), (72, 180)),
    ("r3", "ScanNet", "room0", (40, 230), (24, 220), (108, 192), (80, 188)),
    ("r4", "ScanNet", "room0", (44, 230), (30, 214), (118, 192), (70, 182)),
    ("b0", "ZInD", "room1", (90, 200), (30, 140), (150, 200), (60, 200)),
    ("c0", "ScanNet++", "room2", (30, 256), (0, 200), (100, 192), (60, 230)),
]


def rect(rows: tuple[int, int], cols: tuple[int, int]) -> np.ndarray:
    mask = np.zeros((SIZE, SIZE), dtype=bool)
    mask[rows[0]:rows[1], cols[0]:cols[1]] = True
    return mask


def make_view(view) -> Observation:
    obs_id, source, scene, room_rows, room_cols, seen_rows, seen_cols = view
    floor, seen = rect(room_rows, room_cols), rect(seen_rows, seen_cols)
    valid = np.ones((SIZE, SIZE), dtype=bool)
    return Observation(obs_id=obs_id, floor=floor, valid=valid, observed_floor=floor & seen,
                       unobserved=valid & ~seen, split="test", source=source,
                       ood=source == "ScanNet++", metadata={"scene": {"scene_id": scene}})


@pytest.fixture(scope="session")
def report_release(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("report_release")
    write_release([make_view(view) for view in VIEWS], root)
    return root


@pytest.fixture(scope="session")
def evaluations(report_release, tmp_path_factory) -> dict[str, Path]:
    """Evaluate outputs of all_floor (K = 1), nn_propagation (K = 1), uniform_random (K = 3)."""
    root = tmp_path_factory.mktemp("report_evals")
    outputs = {}
    for name, samples in (("all_floor", 1), ("nn_propagation", 1), ("uniform_random", 3)):
        outputs[name] = root / name
        evaluate(report_release, method_source(name, None, samples, 0), outputs[name],
                 batch_size=4, progress=False)
    return outputs
