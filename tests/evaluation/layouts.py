"""Hand-built rectangle observations for the evaluation tests."""

from __future__ import annotations

import numpy as np

from flatlands.observation import Observation

SIZE = 256

# (obs_id, split, source, room rows, room cols, observed rows, observed cols)
LAYOUTS = [
    ("a1", "test", "ScanNet", (20, 236), (10, 246), (120, 192), (80, 176)),
    ("a2", "test", "ARKitScenes", (100, 220), (60, 200), (130, 192), (90, 170)),
    ("a3", "test", "3RScan", (60, 200), (40, 220), (150, 230), (20, 120)),
    ("a4", "test", "ScanNet++", (30, 256), (0, 200), (100, 192), (60, 230)),
    ("a5", "test", "ScanNet++", (0, 180), (50, 256), (140, 200), (100, 180)),
    ("a6", "test", "ZInD", (90, 200), (30, 140), (150, 200), (60, 200)),
    ("t1", "train", "ScanNet", (20, 200), (20, 200), (120, 192), (80, 176)),
]


def rect(rows: tuple[int, int], cols: tuple[int, int]) -> np.ndarray:
    mask = np.zeros((SIZE, SIZE), dtype=bool)
    mask[rows[0]:rows[1], cols[0]:cols[1]] = True
    return mask


def make_observation(layout) -> Observation:
    obs_id, split, source, room_rows, room_cols, seen_rows, seen_cols = layout
    floor, observed = rect(room_rows, room_cols), rect(seen_rows, seen_cols)
    valid = np.ones((SIZE, SIZE), dtype=bool)
    return Observation(obs_id=obs_id, floor=floor, valid=valid, observed_floor=floor & observed,
                       unobserved=valid & ~observed, split=split, source=source,
                       ood=source == "ScanNet++")
