"""What ``evaluate`` leaves behind: unmatched prediction files are reported, a failed first
run removes what it wrote (an earlier run's files are kept), a resume clears stale
temporary files."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flatlands.cli import main
from flatlands.evaluation.runner import evaluate
from flatlands.evaluation.sources import method_source
from flatlands.io.release import write_release

from .layouts import LAYOUTS, make_observation


def _run(*args: str) -> int:
    return main([*args, "--quiet"])


class Failing:
    """A method source that raises ``error`` on its ``fail_on``-th call (1-based)."""

    def __init__(self, fail_on: int, error: BaseException) -> None:
        self.inner = method_source("all_floor", None, samples=1, seed=0)
        self.label, self.fail_on, self.error, self.calls = self.inner.label, fail_on, error, 0

    def describe(self) -> dict:
        return self.inner.describe()

    def __call__(self, batch):
        self.calls += 1
        if self.calls == self.fail_on:
            raise self.error
        return self.inner(batch)


@pytest.fixture
def broken_release(tmp_path) -> Path:
    """The layouts with one non-binary PNG in test observation a3."""
    root = tmp_path / "broken"
    write_release([make_observation(layout) for layout in LAYOUTS], root)
    png = next(root.rglob("obs_a3")) / "unobserved.png"
    pixels = np.array(Image.open(png))
    pixels[0, 0] = 128
    Image.fromarray(pixels).save(png)
    return root


def test_prediction_files_of_no_observation_are_reported(release, tmp_path, capsys):
    pred = tmp_path / "pred"
    assert _run("predict", "--data", str(release), "--split", "all", "--method", "all_floor",
                "--out", str(pred)) == 0  # t1 (train) matches an observation of another split
    capsys.readouterr()
    assert _run("evaluate", "--data", str(release), "--predictions", str(pred),
                "--out", str(tmp_path / "clean")) == 0
    assert "warning" not in capsys.readouterr().err
    for name in ("ghost", "obs_a1"):
        shutil.copy(pred / "a1.npz", pred / f"{name}.npz")
    assert _run("evaluate", "--data", str(release), "--predictions", str(pred),
                "--out", str(tmp_path / "extra")) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(warnings) == 1
    assert "2 prediction files" in warnings[0] and "match no observation" in warnings[0]


def test_failed_first_run_leaves_nothing_and_the_retry_is_accepted(broken_release, tmp_path,
                                                                    capsys):
    fresh, empty = tmp_path / "fresh", tmp_path / "empty"
    empty.mkdir()
    for out in (fresh, empty):
        assert _run("evaluate", "--data", str(broken_release), "--method", "all_floor",
                    "--batch-size", "2", "--out", str(out)) == 2
        assert "non-binary" in capsys.readouterr().err
    assert not fresh.exists()  # created by the failed run: removed
    assert list(empty.iterdir()) == []  # there before: kept, emptied of what the run wrote
    for out in (fresh, empty):  # the natural retry is not "written by other settings"
        assert _run("evaluate", "--data", str(broken_release), "--method", "all_floor",
                    "--skip-invalid", "--out", str(out)) == 0
        assert (out / "summary.json").exists()


def test_failing_method_removes_its_outputs(release, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(ValueError, match="bad option"):
        evaluate(release, Failing(2, ValueError("bad option")), out, batch_size=2,
                 progress=False)
    assert not out.exists()  # the first batch's part and gallery went too


def test_earlier_runs_are_never_removed(release, tmp_path, capsys):
    out = tmp_path / "out"
    assert _run("evaluate", "--data", str(release), "--method", "all_floor",
                "--out", str(out)) == 0
    before = {path.name: path.read_bytes() for path in out.iterdir() if path.is_file()}
    assert {"run.json", "summary.json", "per_observation.csv", "tables.md"} <= set(before)
    assert _run("evaluate", "--data", str(release), "--method", "all_floor", "--skip-invalid",
                "--out", str(out)) == 2
    assert "other settings" in capsys.readouterr().err
    assert {path.name: path.read_bytes() for path in out.iterdir() if path.is_file()} == before

    # an interrupted run stays resumable; a failure of its resumption keeps its parts
    partial = tmp_path / "partial"
    with pytest.raises(KeyboardInterrupt):
        evaluate(release, Failing(2, KeyboardInterrupt()), partial, batch_size=2,
                 progress=False)
    parts = sorted(path.name for path in (partial / "parts").iterdir())
    assert (partial / "run.json").exists() and len(parts) == 1
    with pytest.raises(ValueError):
        evaluate(release, Failing(1, ValueError("again")), partial, batch_size=2,
                 progress=False)
    assert (partial / "run.json").exists()
    assert sorted(path.name for path in (partial / "parts").iterdir()) == parts


def test_resume_removes_stale_temporary_files(release, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        evaluate(release, Failing(2, KeyboardInterrupt()), out, batch_size=2, progress=False)
    stale = [out / "parts" / ".part_000000002.json.k1ll3d00.tmp",
             out / ".summary.json.k1ll3d00.tmp", out / "gallery" / ".a3.npz.k1ll3d00.tmp"]
    for path in stale:
        path.write_bytes(b"half a file")
    summary = evaluate(release, Failing(0, ValueError()), out, batch_size=2, progress=False)
    assert summary["n"] == 6
    assert not any(path.exists() for path in stale)
    assert sorted(path.name for path in (out / "parts").iterdir()) == [
        "part_000000000.json", "part_000000002.json", "part_000000004.json"]
    assert json.loads((out / "run.json").read_text())["method"] == "all_floor"
