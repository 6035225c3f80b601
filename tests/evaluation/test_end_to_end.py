"""``flatlands e2e``: a tiny run (2 procedural scenes, 2 observations each), checked against
the normal protocol, against its own per-observation CSV, and hand-worked agreement cases."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from flatlands.build.runner import BuildConfig
from flatlands.cli import main
from flatlands.errors import FlatLandsDataError
from flatlands.frontend.validity import FrontEndError
from flatlands.observation import Observation
from flatlands.synthesis.config import SynthesisConfig
from flatlands.workflows import end_to_end
from flatlands.workflows.end_to_end import EndToEndConfig, MethodSpec, agreement

SEED, SCENES, PER_SCENE = "7", "2", "3"  # this seed keeps 2 observations in each scene
METHODS = ("all_floor", "nn_propagation")
LABELS = tuple(f"{method} [open]" for method in METHODS)  # e2e's default conditioning


def e2e(out: Path, *extra: str) -> int:
    return main(["e2e", "--from", "procedural", "--scenes", SCENES, "--seed", SEED,
                 "--per-scene", PER_SCENE, "--methods", *METHODS, "--out", str(out),
                 "--quiet", *extra])


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("e2e")
    assert e2e(out) == 0
    return out


def read_rows(out: Path) -> list[dict[str, str]]:
    with open(out / "per_observation.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def methods_table(out: Path) -> dict[str, dict[str, str]]:
    """The methods table of end_to_end.md: method -> {column header: cell}."""
    lines = (out / "end_to_end.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| method |"))
    header = [cell.strip() for cell in lines[start].strip("|").split("|")]
    table = {}
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        table[cells[0]] = dict(zip(header, cells, strict=True))
    return table


def test_run_writes_its_files_and_agrees_with_the_pipeline(run):
    summary = json.loads((run / "end_to_end.json").read_text())
    counts = summary["counts"]
    assert counts["scenes"] == 2 and counts["failed_scenes"] == 0
    assert counts["observations"] == 4
    assert counts["accepted"] + counts["rejected"] == counts["observations"]
    assert counts["accepted"] >= 2
    rows = read_rows(run)
    assert len(rows) == counts["accepted"] * len(METHODS)
    assert {row["method"] for row in rows} == set(LABELS)
    # perfect rendered depth and labels: the front end's evidence matches the viewshed's
    # (measured: IoU of F_obs 0.83 +- 0.06; the shortfall is the far floor that the
    # statistical outlier removal drops, precision stays above 0.98)
    assert summary["agreement"]["iou_observed_floor"][0] > 0.8
    assert summary["agreement"]["observed_floor_precision"][0] > 0.95
    for row in rows:
        assert abs(float(row["camera_height_m"]) - 1.25) < 0.02
        assert abs(float(row["pitch_deg"])) < 0.5
        assert float(row["iou_observed_floor"]) > 0.7
    text = (run / "end_to_end.md").read_text()
    assert "## Agreement with the pipeline" in text and "## Completion through the chain" in text


def test_methods_table_equals_the_csv_recomputed(run):
    rows = read_rows(run)
    table = methods_table(run)
    summary = json.loads((run / "end_to_end.json").read_text())
    assert set(table) == set(LABELS)
    for method in LABELS:
        mine = [row for row in rows if row["method"] == method]
        for side in ("chain", "pipeline"):
            for metric, label in (("umr", "UMR"), ("iou", "IoU"), ("f1", "F1")):
                values = np.array([float(row[f"{side}_{metric}"]) for row in mine])
                mean, std = values.mean(), values.std()
                assert table[method][f"{side} {label}"] == f"{mean:.3f} ± {std:.3f}"
                stat = next(m for m in summary["methods"] if m["method"] == method)[side]
                assert stat[metric] == pytest.approx([mean, std])
    # all_floor predicts floor on every cell of the region, so UMR = 1 - IoU (FN = 0)
    for row in rows:
        if row["method"] == "all_floor [open]":
            for side in ("chain", "pipeline"):
                assert float(row[f"{side}_umr"]) == pytest.approx(1 - float(row[f"{side}_iou"]))


def test_pipeline_columns_are_the_normal_protocol_on_the_built_release(run, tmp_path):
    release, scored = tmp_path / "release", tmp_path / "evaluate"
    assert main(["build", "--from", "procedural", "--scenes", SCENES, "--seed", SEED,
                 "--per-scene", PER_SCENE, "--out", str(release), "--quiet"]) == 0
    assert main(["evaluate", "--data", str(release), "--split", "all", "--method",
                 "nn_propagation", "--seed", SEED, "--conditioning", "open", "--out",
                 str(scored), "--quiet"]) == 0
    with open(scored / "per_observation.csv", newline="") as handle:
        protocol = {row["obs_id"]: row for row in csv.DictReader(handle)}
    rows = [row for row in read_rows(run) if row["method"] == "nn_propagation [open]"]
    assert rows and {row["obs_id"] for row in rows} <= set(protocol)
    for row in rows:
        reference = protocol[row["obs_id"]]
        assert row["split"] == reference["split"]
        for metric in ("umr", "iou", "f1"):
            assert float(row[f"pipeline_{metric}"]) == pytest.approx(float(reference[metric]))


def test_run_is_deterministic(run, tmp_path):
    assert e2e(tmp_path) == 0
    for name in ("per_observation.csv", "end_to_end.md"):
        assert (tmp_path / name).read_text() == (run / name).read_text()


def test_geometric_floor_runs(tmp_path):
    assert e2e(tmp_path, "--floor", "geometric") == 0
    summary = json.loads((tmp_path / "end_to_end.json").read_text())
    assert summary["settings"]["floor"] == "geometric"
    assert summary["counts"]["accepted"] >= 1
    assert summary["agreement"]["iou_observed_floor"][0] > 0.7
    assert "Floor pixels from: geometric" in (tmp_path / "end_to_end.md").read_text()


def test_a_looser_outlier_rule_keeps_the_far_floor(run, tmp_path):
    """Statistical outlier removal drops sparse far floor points; a large ratio keeps them:
    the front end's F_obs gains cells and agrees better with the pipeline's."""
    assert e2e(tmp_path, "--outlier-std-ratio", "1000") == 0
    default = json.loads((run / "end_to_end.json").read_text())
    loose = json.loads((tmp_path / "end_to_end.json").read_text())
    assert default["settings"]["frontend"]["outlier_std_ratio"] == 1.5
    assert loose["settings"]["frontend"]["outlier_std_ratio"] == 1000
    cells = {name: sum(int(r["observed_floor_cells_frontend"]) for r in read_rows(out))
             for name, out in (("default", run), ("loose", tmp_path))}
    assert cells["loose"] > cells["default"]
    assert (loose["agreement"]["iou_observed_floor"][0]
            > default["agreement"]["iou_observed_floor"][0])


def test_a_bad_outlier_ratio_names_the_flag(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:  # refused as it is parsed
        e2e(tmp_path / "out", "--outlier-std-ratio", "0")
    assert exit_.value.code == 2
    assert "--outlier-std-ratio: must be a number > 0, got '0'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_unknown_method_is_a_clean_error(tmp_path, capsys):
    assert main(["e2e", "--from", "procedural", "--scenes", "1", "--methods", "nope",
                 "--out", str(tmp_path), "--quiet"]) == 2
    assert "unknown method" in capsys.readouterr().err


def _observation(floor, valid, observed_floor, unobserved) -> Observation:
    return Observation(obs_id="hand", floor=floor, valid=valid, observed_floor=observed_floor,
                       unobserved=unobserved)


def test_agreement_by_hand():
    shape = (4, 6)
    valid = np.zeros(shape, dtype=bool)
    valid[:, :5] = True  # column 5 is outside the scene: it never counts
    floor = valid.copy()
    pipe_seen = np.zeros(shape, dtype=bool)
    pipe_seen[:2, :4] = True  # 8 cells seen, all floor
    obs = _observation(floor, valid, pipe_seen & floor, valid & ~pipe_seen)
    front_floor = np.zeros(shape, dtype=bool)
    front_floor[:2, 1:6] = True  # 10 cells, 2 of them outside V; 6 shared with the pipeline
    front_seen = front_floor.copy()
    front_seen[2, 1] = True  # one more cell seen (an obstacle)
    figures = agreement(front_floor, ~front_seen, obs)
    assert figures["observed_floor_cells_frontend"] == 8
    assert figures["observed_floor_cells_pipeline"] == 8
    assert figures["iou_observed_floor"] == pytest.approx(6 / 10)
    assert figures["observed_floor_precision"] == pytest.approx(6 / 8)
    assert figures["observed_floor_recall"] == pytest.approx(6 / 8)
    assert figures["iou_footprint"] == pytest.approx(6 / 11)  # O' = 9 cells in V, O = 8
    assert figures["unobserved_cells_frontend"] == 20 - 9
    assert figures["unobserved_cells_pipeline"] == 20 - 8


def test_method_spec_parses_name_and_checkpoint():
    assert MethodSpec.parse("all_floor") == MethodSpec("all_floor", None)
    assert MethodSpec.parse("unet=runs/a=b") == MethodSpec("unet", "runs/a=b")
    with pytest.raises(ValueError):
        MethodSpec.parse("=runs/unet")


def test_rejected_frames_are_counted_and_skipped(tmp_path, monkeypatch):
    calls = []
    observe = end_to_end.observe_rendering

    def reject_the_first(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise FrontEndError("only 42 floor pixels (need >= 100)")
        return observe(*args, **kwargs)

    monkeypatch.setattr(end_to_end, "observe_rendering", reject_the_first)
    build = BuildConfig(kind="procedural", scenes=1, seed=int(SEED),
                        synthesis=SynthesisConfig(per_scene=int(PER_SCENE)))
    config = EndToEndConfig(build=build, methods=(MethodSpec("all_floor"),))
    summary = end_to_end.run_end_to_end(config, tmp_path, progress=False)
    assert summary["counts"]["rejected"] == 1
    assert summary["counts"]["accepted"] == summary["counts"]["observations"] - 1 >= 1
    assert summary["rejection_reasons"] == {"only # floor pixels (need >= #)": 1}
    rejected = summary["rejected"][0]["obs_id"]
    assert rejected not in {row["obs_id"] for row in read_rows(tmp_path)}
    assert "- only # floor pixels (need >= #): 1" in (tmp_path / "end_to_end.md").read_text()

    def reject_all(*args, **kwargs):
        raise FrontEndError("no floor")

    monkeypatch.setattr(end_to_end, "observe_rendering", reject_all)
    with pytest.raises(FlatLandsDataError, match="rejected all of them"):
        end_to_end.run_end_to_end(config, tmp_path / "none", progress=False)


def test_without_methods_all_floor_and_the_shipped_models_are_scored(tmp_path):
    from flatlands import zoo
    from flatlands.commands.e2e import default_methods

    assert main(["e2e", "--from", "procedural", "--scenes", "1", "--seed", SEED,
                 "--per-scene", "2", "--out", str(tmp_path), "--quiet"]) == 0
    methods = {row["method"].split(" ")[0] for row in read_rows(tmp_path)}
    shipped = {m.method for m in zoo.shipped_models() if m.default and m.conditioning == "open"}
    assert methods == {"all_floor", *shipped} == set(default_methods("open"))
