"""Sampler options through `flatlands evaluate` / `predict`, and the guidance/steps sweep."""

from __future__ import annotations

import json

import pytest

from flatlands.cli import main
from flatlands.evaluation.runner import load_summary


@pytest.fixture(scope="module")
def run_folder(sampler_runs):
    """A tiny random flow-matching training run (tests/conftest.py)."""
    return sampler_runs / "flow_matching"


def test_guidance_sweep_writes_one_evaluation_per_scale_and_a_table(release, run_folder,
                                                                    tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["evaluate", "--data", str(release), "--split", "all", "--method",
                 "flow_matching", "--checkpoint", str(run_folder), "--samples", "2",
                 "--steps", "2", "--guidance", "0", "1", "3", "--out", str(out),
                 "--quiet"]) == 0
    printed = capsys.readouterr().out
    table = (out / "sweep.md").read_text()
    assert printed.startswith(table.rstrip("\n").split("\n")[0])
    sweep = json.loads((out / "sweep.json").read_text())
    assert [row["value"] for row in sweep["rows"]] == [0, 1, 3]
    lines = [line for line in table.splitlines() if line.startswith("| ") and
             line[2].isdigit()]
    assert len(lines) == 3
    for value, line in zip(("0", "1", "3"), lines, strict=True):
        summary = load_summary(out / f"guidance_{value}")
        assert summary["settings"]["guidance"] == float(value)
        assert summary["settings"]["steps"] == 2
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        assert cells[0] == value and cells[1] == "4"  # Heun: NFE = 2 x steps
        iou_b = summary["stochastic"]["ID"]["iou_best"]
        assert cells[2] == f"{iou_b[0]:.3f} ± {iou_b[1]:.3f}"
        assert summary["method"] == f"flow_matching ({run_folder.name}) [steps 2" + (
            "]" if value == "2" else f", s {value}]")
    # the samples change with s (same noise, another guidance)
    unguided = load_summary(out / "guidance_0")["stochastic"]["ID"]["var"]
    guided = load_summary(out / "guidance_3")["stochastic"]["ID"]["var"]
    assert unguided != guided


def test_sampler_options_are_recorded_and_refused_for_methods_without_a_sampler(
        release, run_folder, tmp_path, capsys):
    out = tmp_path / "single"
    assert main(["evaluate", "--data", str(release), "--split", "all", "--method",
                 "flow_matching", "--checkpoint", str(run_folder), "--samples", "2",
                 "--steps", "3", "--out", str(out), "--quiet"]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["steps"] == 3 and run["guidance"] == 2.0 and run["nfe"] == 6
    # resuming with another step count is refused, naming the setting
    assert main(["evaluate", "--data", str(release), "--split", "all", "--method",
                 "flow_matching", "--checkpoint", str(run_folder), "--samples", "2",
                 "--steps", "4", "--out", str(out), "--quiet"]) != 0
    assert "other settings (nfe, steps)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--data", str(release), "--method", "all_floor", "--guidance", "2",
              "--out", str(tmp_path / "x"), "--quiet"])
    assert "has no sampler" in capsys.readouterr().err
    assert main(["predict", "--data", str(release), "--method", "all_floor", "--steps", "5",
                 "--out", str(tmp_path / "p")]) == 2
    assert "has no sampler" in capsys.readouterr().err
    assert not (tmp_path / "p").exists() and not (tmp_path / "x").exists()
