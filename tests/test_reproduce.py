"""The results' reproduce scripts: every README results table names one that exists, each
answers ``--help`` and refuses an unknown option, and the table printer and the unseen
non-floor statistics are right on hand-made cases."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from flatlands.observation import Observation

ROOT = Path(__file__).resolve().parents[1]
REPRODUCE = ROOT / "benchmarks" / "reproduce"
SCRIPTS = sorted(path for path in REPRODUCE.glob("*.sh") if path.name != "common.sh")


def _results_sections() -> list[tuple[str, str]]:
    text = (ROOT / "README.md").read_text()
    results = text.split("\n## Results\n", 1)[1].split("\n## ", 1)[0]
    parts = re.split(r"^### (.+)$", results, flags=re.MULTILINE)
    return list(zip(parts[1::2], parts[2::2], strict=True))


SECTIONS = _results_sections()


def test_the_results_have_sections() -> None:
    assert len(SECTIONS) >= 8


@pytest.mark.parametrize("title, body", SECTIONS, ids=[title for title, _ in SECTIONS])
def test_every_results_table_names_its_script(title: str, body: str) -> None:
    named = re.findall(r"benchmarks/reproduce/([a-z_]+\.sh)", body)
    assert named, f"README results section {title!r} names no benchmarks/reproduce script"
    for name in named:
        script = REPRODUCE / name
        assert script.is_file() and os.access(script, os.X_OK), f"{script} is not executable"


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda path: path.name)
def test_a_script_answers_help_and_refuses_unknown_options(script: Path,
                                                           tmp_path: Path) -> None:
    shown = subprocess.run(["bash", str(script), "--help"], capture_output=True, text=True,
                           cwd=tmp_path, timeout=60)
    assert shown.returncode == 0 and f"benchmarks/reproduce/{script.name}" in shown.stdout
    refused = subprocess.run(["bash", str(script), "--fast"], capture_output=True, text=True,
                             cwd=tmp_path, timeout=60)
    assert refused.returncode == 2 and "unknown option --fast" in refused.stderr
    assert not any(tmp_path.iterdir()), "the refused run wrote something"


def _module(name: str):
    spec = importlib.util.spec_from_file_location(f"reproduce_{name}", REPRODUCE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _summary(folder: Path, iou: float, id_n: int, ood_n: int, best: tuple[float, float]):
    folder.mkdir(parents=True)
    stochastic = {"ID": {"n": id_n, "iou_best": [best[0], 0.0], "mes": [None, None],
                         "var": [0.0, 0.0]},
                  "OOD": {"n": ood_n, "iou_best": [best[1], 0.0], "mes": [None, None],
                          "var": [0.0, 0.0]}}
    (folder / "summary.json").write_text(json.dumps({
        "n": id_n + ood_n, "first_sample": {"iou": [iou, 0.1], "umr": [0.1, 0.0],
                                            "f1": [0.9, 0.0]},
        "stochastic": stochastic, "calibration": {"free_precision": [0.9, 0.0],
                                                  "free_recall": [0.5, 0.0]}}))


def test_the_table_on_hand_made_evaluations(tmp_path: Path) -> None:
    table = _module("table")
    _summary(tmp_path / "all_floor" / "a", 0.8, 3, 1, (0.8, 0.8))
    _summary(tmp_path / "unet" / "a", 0.85, 3, 1, (0.9, 0.5))
    pattern = str(tmp_path / "{method}" / "a")
    # 0.85 against 0.80 removes (0.85 - 0.80) / (1 - 0.80) = 25 % of the error
    assert table.table(["all_floor", "unet", "lama"], [("set", pattern)], "iou",
                       "all_floor").splitlines() == [
        "| method | set |", "|---|---|", "| all_floor | 0.800 |", "| unet | 0.850 (25 %) |",
        "| lama | – |"]
    # best of K pools ID and OOD by their counts: (3 x 0.9 + 1 x 0.5) / 4 = 0.8
    assert table.table(["unet"], [("set", pattern)], "iou_best").splitlines()[-1] == \
        "| unet | 0.800 |"
    assert table.table(["unet"], [("set", pattern)], "n").splitlines()[-1] == "| unet | 4 |"


def test_the_unseen_non_floor_statistics_on_a_hand_made_observation() -> None:
    stats = _module("unseen_nonfloor").statistics
    # 20 x 40 cells, all valid; floor but for a wall at column 20 and a block at 30-39;
    # the camera saw columns 0-4 (all floor), the rest is M_eval (700 cells, 220 not floor)
    floor = np.ones((20, 40), dtype=bool)
    floor[:, 20] = floor[:, 30:] = False
    observed_floor = np.zeros_like(floor)
    observed_floor[:, :5] = True
    obs = Observation("hand", floor, np.ones_like(floor), observed_floor, ~observed_floor)
    result = stats([obs])
    assert result["observed"] == pytest.approx(5 / 40) and result["nonfloor"] == 220
    # cells from true floor: the wall 1, the block's columns 1 .. 10
    assert list(result["near"]) == [20 + 20, 20 + 60, 20 + 160]
    # column c lies c - 4 cells (of 25.6 per m) from F_obs: 5-16 within 0.5 m, 17-29 (with
    # the wall) within 1 m, the block 1-2 m away
    assert list(result["band_cells"]) == [240, 260, 200, 0, 0, 0]
    assert list(result["band_floor"]) == [240, 240, 0, 0, 0, 0]
