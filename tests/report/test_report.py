"""`flatlands report`: the tables against the per-observation CSVs, every figure written,
the self-contained HTML, and the benchmark command end to end."""

from __future__ import annotations

import csv
import json
import shutil
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flatlands.cli import main
from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.runner import evaluate
from flatlands.evaluation.sources import method_source
from flatlands.io.release import write_release
from flatlands.report.build import ReportConfig, build_report

from .conftest import VIEWS, make_view


def csv_rows(folder: Path) -> list[dict[str, str]]:
    with (folder / "per_observation.csv").open(newline="") as stream:
        return list(csv.DictReader(stream))


def column(rows, name, where=lambda row: True) -> np.ndarray:
    return np.array([float(row[name]) for row in rows if where(row)])


def cell(values: np.ndarray) -> str:
    """The table cell of mean ± population std, computed here from the CSV."""
    return f"{values.mean():.3f} ± {values.std():.3f}"


def section_table(markdown: str, title: str) -> list[dict[str, str]]:
    """The first table under ``## title`` as dicts keyed by header."""
    lines = markdown.split(f"## {title}\n", 1)[1].splitlines()
    table, started = [], False
    for line in lines:
        if line.startswith("|"):
            started = True
            table.append(line)
        elif started:
            break
    assert table, title
    header = [c.strip() for c in table[0].strip("|").split("|")]
    return [dict(zip(header, (c.strip() for c in line.strip("|").split("|")), strict=True))
            for line in table[2:]]


def row_of(table, method_prefix: str, **match) -> dict[str, str]:
    found = [row for row in table if row["Method"].startswith(method_prefix)
             and all(row[key] == value for key, value in match.items())]
    assert len(found) == 1, (method_prefix, table)
    return found[0]


@pytest.fixture(scope="module")
def report(evaluations, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report") / "report"
    build_report(list(evaluations.values()), out, ReportConfig(dpi=40, gallery=3))
    return out


def test_tables_equal_statistics_of_the_csvs(report, evaluations):
    markdown = (report / "report.md").read_text()
    fidelity = section_table(markdown, "Fidelity")
    stochastic = section_table(markdown, "Stochastic calibration")
    first = section_table(markdown, "First-sample fidelity")
    k_table = section_table(markdown, "K-sensitivity")
    for name, folder in evaluations.items():
        rows = csv_rows(folder)
        is_id, is_ood = (lambda r: r["ood"] == "0"), (lambda r: r["ood"] == "1")
        best = "_best" if name == "uniform_random" else ""
        fid = row_of(fidelity, name)
        assert fid["ID IoU ↑"] == cell(column(rows, "iou" + best, is_id))
        assert fid["OOD UMR ↓"] == cell(column(rows, "umr" + best, is_ood))
        assert fid["ID F1 ↑"] == cell(column(rows, "f1" + best, is_id))
        sto = row_of(stochastic, name)
        assert sto["ID MES ↓"] == cell(column(rows, "mes", is_id))
        assert sto["OOD Var"] == cell(column(rows, "var", is_ood))
        assert row_of(first, name)["IoU ↑"] == f"{column(rows, 'iou').mean():.3f}"
        k = 3 if name == "uniform_random" else 1
        assert row_of(k_table, name, Split="ID")[f"k = {k}"] == cell(
            column(rows, f"best_of_{k}", is_id))
    # the uniform sampler's best-of-3 beats its own first sample on every row of the CSV
    rows = csv_rows(evaluations["uniform_random"])
    assert all(float(r["iou_best"]) >= float(r["iou"]) for r in rows)


def test_per_source_and_hard_subset_rows_come_from_the_csv(report, evaluations):
    markdown = (report / "report.md").read_text()
    sources = section_table(markdown, "Per source data set")
    rows = csv_rows(evaluations["all_floor"])
    for source in {r["source"] for r in rows}:
        subset = [r for r in rows if r["source"] == source]
        label = source + (" (OOD)" if subset[0]["ood"] == "1" else "")
        entry = row_of(sources, "all_floor", Source=label)
        assert entry["N"] == str(len(subset))
        assert entry["IoU ↑"] == cell(column(subset, "iou"))
    hard = [r for r in rows if r["hard"] == "1"]
    assert f"N = {len(hard)} " in markdown.split("## Hard subset", 1)[1]


def test_the_report_follows_an_edited_csv(evaluations, tmp_path):
    """The tables are recomputed from the CSV, not copied from summary.json."""
    copy = tmp_path / "all_floor"
    shutil.copytree(evaluations["all_floor"], copy)
    rows = csv_rows(copy)
    rows[0]["iou"] = "0.0"
    with (copy / "per_observation.csv").open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    out = tmp_path / "report"
    build_report([copy], out, ReportConfig(dpi=40))
    first = section_table((out / "report.md").read_text(), "First-sample fidelity")
    assert row_of(first, "all_floor")["IoU ↑"] == f"{column(rows, 'iou').mean():.3f}"


def test_every_figure_is_written_and_referenced(report):
    manifest = json.loads((report / "report.json").read_text())
    names = {Path(path).name for path in manifest["figures"]}
    assert {"qualitative.png", "reliability.png", "data_histograms.png", "tiers.png",
            "k_sensitivity.png", "boundary_variance.png", "samples_00.png",
            "probability_calibration.png"} <= names
    assert "## Free-space curve" in (report / "report.md").read_text()
    markdown = (report / "report.md").read_text()
    for path in manifest["figures"]:
        file = report / path
        assert file.stat().st_size > 1000
        with Image.open(file) as image:
            assert image.width > 100 and image.height > 100
        assert f"]({path})" in markdown
    assert manifest["notes"] == []


def test_html_is_self_contained_and_holds_the_tables(report):
    html = (report / "report.html").read_text()
    manifest = json.loads((report / "report.json").read_text())
    assert html.count('src="data:image/png;base64,') == len(manifest["figures"])
    assert 'src="figures/' not in html
    assert "<table>" in html
    fidelity = section_table((report / "report.md").read_text(), "Fidelity")
    assert row_of(fidelity, "all_floor")["ID IoU ↑"] in html


def test_outputs_without_gallery_are_reported_with_a_note(evaluations, tmp_path):
    copy = tmp_path / "nn"
    shutil.copytree(evaluations["nn_propagation"], copy)
    shutil.rmtree(copy / "gallery")
    out = tmp_path / "report"
    manifest = build_report([copy], out, ReportConfig(dpi=40))
    assert "qualitative.png" not in {Path(p).name for p in manifest["figures"]}
    assert any("gallery" in note for note in manifest["notes"])
    assert "## Notes" in (out / "report.md").read_text()


def test_a_folder_without_results_is_refused(tmp_path):
    (tmp_path / "empty" / "child").mkdir(parents=True)
    with pytest.raises(FlatLandsDataError, match="holds no evaluate output"):
        build_report([tmp_path / "empty"], tmp_path / "report")
    assert not (tmp_path / "report").exists()
    assert main(["report", str(tmp_path / "missing"), "--out", str(tmp_path / "r")]) == 2


def test_report_command_on_a_parent_folder(evaluations, tmp_path, capsys):
    parent = next(iter(evaluations.values())).parent
    out = tmp_path / "report"
    assert main(["report", str(parent), "--out", str(out), "--dpi", "40"]) == 0
    assert "report of 3 methods" in capsys.readouterr().out
    manifest = json.loads((out / "report.json").read_text())
    assert sorted(m.split(" ")[0] for m in manifest["methods"]) == [
        "all_floor", "nn_propagation", "uniform_random"]


def test_benchmark_runs_every_method_then_the_report_and_resumes(report_release, tmp_path):
    out = tmp_path / "bench"
    command = ["benchmark", "--data", str(report_release), "--methods", "all_floor",
               "uniform_random", "-K", "2", "--multi-solution", "1", "--out", str(out),
               "--quiet"]
    assert main(command) == 0
    assert (out / "evaluate" / "all_floor" / "summary.json").is_file()
    summary = json.loads((out / "evaluate" / "uniform_random" / "summary.json").read_text())
    assert summary["samples"] == 2
    assert json.loads((out / "evaluate" / "all_floor" / "summary.json").read_text())[
        "samples"] == 1  # deterministic methods are scored with K = 1
    markdown = (out / "report" / "report.md").read_text()
    assert "## Multi-solution study" in markdown
    parts = sorted((out / "evaluate" / "uniform_random" / "parts").iterdir())
    stamps = [part.stat().st_mtime_ns for part in parts]
    assert main(command) == 0  # resumes: nothing recomputed
    assert [part.stat().st_mtime_ns for part in parts] == stamps
    # other settings into the same folder are refused
    assert main([value if value != "2" else "3" for value in command]) == 2


def test_benchmark_refuses_a_learned_method_without_checkpoint(report_release, tmp_path,
                                                               empty_zoo):
    assert main(["benchmark", "--data", str(report_release), "--methods", "unet", "--out",
                 str(tmp_path / "b"), "--quiet"]) == 2
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize("argv, rule", [
    (["--methods", "all_floor=runs/x"], "all_floor=runs/x: method 'all_floor' takes no "
                                        "checkpoint"),
    (["--methods", "unet="], "expected NAME or NAME=CHECKPOINT"),
    (["--methods", "all_floor", "--multi-solution", "1", "--multi-solution-size", "1"],
     "argument --multi-solution-size: must be an integer >= 2"),
    (["--methods", "all_floor", "uniform_random", "--guidance", "1", "2"],
     "--guidance: sweeps the samplers' guidance, and none of all_floor, uniform_random has a "
     "sampler"),
])
def test_benchmark_refuses_a_bad_method_or_size_before_writing(argv, rule, report_release,
                                                               tmp_path, capsys):
    out = tmp_path / "b"
    with pytest.raises(SystemExit) if "--multi-solution-size" in argv else nullcontext():
        assert main(["benchmark", "--data", str(report_release), *argv, "--out", str(out),
                     "--quiet"]) == 2
    assert rule in capsys.readouterr().err and not out.exists()


def test_runs_found_in_a_folder_come_in_the_papers_row_order(evaluations, tmp_path):
    shutil.copytree(evaluations["uniform_random"], tmp_path / "runs" / "a")
    shutil.copytree(evaluations["nn_propagation"], tmp_path / "runs" / "b")
    shutil.copytree(evaluations["all_floor"], tmp_path / "runs" / "c")
    manifest = build_report([tmp_path / "runs"], tmp_path / "report", ReportConfig(dpi=40))
    assert manifest["methods"] == ["all_floor", "nn_propagation", "uniform_random"]


def test_runs_table_names_what_produced_each_row(report, evaluations):
    runs = section_table((report / "report.md").read_text(), "Runs")
    entry = row_of(runs, "uniform_random")
    assert entry["K"] == "3" and entry["seed"] == "0"
    assert entry["observations"] == "test split (N = 7)"
    assert row_of(runs, "all_floor")["checkpoint"] == "–"


def test_benchmark_sweeps_the_samplers_guidance_with_the_given_steps(report_release,
                                                                    sampler_runs, tmp_path):
    out = tmp_path / "bench"
    assert main(["benchmark", "--data", str(report_release), "--methods", "all_floor",
                 "flow_matching", "--checkpoints", str(sampler_runs), "-K", "2", "--steps", "2",
                 "--guidance", "0", "3", "--out", str(out), "--quiet"]) == 0
    run = json.loads((out / "evaluate" / "flow_matching" / "run.json").read_text())
    assert run["checkpoint"] == str(sampler_runs / "flow_matching")
    assert run["steps"] == 2 and run["samples"] == 2
    sweep = json.loads((out / "sweeps" / "flow_matching" / "sweep.json").read_text())
    assert [row["value"] for row in sweep["rows"]] == [0, 3]
    assert all(row["settings"]["steps"] == 2 for row in sweep["rows"])
    assert not (out / "sweeps" / "all_floor").exists()  # no sampler, no sweep
    markdown = (out / "report" / "report.md").read_text()
    assert "## Guidance sweep: flow_matching" in markdown
    manifest = json.loads((out / "report" / "report.json").read_text())
    assert "figures/sweep_00.png" in manifest["figures"]


def test_rows_on_different_observations_get_a_note(report_release, evaluations, tmp_path):
    subset = tmp_path / "all_floor_subset"
    evaluate(report_release, method_source("all_floor", None, 1, 0), subset, limit=3,
             progress=False)
    manifest = build_report([evaluations["nn_propagation"], subset], tmp_path / "report",
                            ReportConfig(dpi=40))
    assert any("other observations" in note and "all_floor" in note
               for note in manifest["notes"])


def test_a_missing_or_wrong_data_set_for_the_figures_is_named(evaluations, tmp_path):
    with pytest.raises(FlatLandsDataError, match="nowhere: --data not found"):
        build_report([evaluations["all_floor"]], tmp_path / "r1",
                     ReportConfig(dpi=40, data=str(tmp_path / "nowhere")))
    other = tmp_path / "other_release"  # a data set holding none of the gallery's views
    write_release([make_view(("z0", *VIEWS[0][1:]))], other)
    manifest = build_report([evaluations["all_floor"]], tmp_path / "r2",
                            ReportConfig(dpi=40, data=str(other)))
    assert (f"The data set {other} (--data) holds none of the evaluations' gallery "
            "observations: no qualitative figures.") in manifest["notes"]


def test_a_missing_report_extra_is_named_with_the_install_command(tmp_path, monkeypatch):
    import sys

    from flatlands.commands._common import report_module

    (tmp_path / "needs_markdown.py").write_text("import markdown\n")
    (tmp_path / "needs_other.py").write_text("import no_such_package_xyz\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(sys.modules, "markdown", None)  # as if not installed
    with pytest.raises(FlatLandsDataError, match=r"markdown.*pip install 'flatlands\[report\]'"):
        report_module("needs_markdown")
    with pytest.raises(ModuleNotFoundError, match="no_such_package_xyz"):
        report_module("needs_other")  # not the report extra: the real error
