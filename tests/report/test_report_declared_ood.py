"""`flatlands report` of an evaluation of a release that declares a source OOD (as
``flatlands build --ood-source`` writes it) beside observations that say nothing (the
FlatLands release's ScanNet++, OOD by default): OOD rows for both without any flag."""

from __future__ import annotations

import dataclasses

from flatlands.evaluation.runner import evaluate
from flatlands.evaluation.sources import method_source
from flatlands.io.release import write_release
from flatlands.report.build import ReportConfig, build_report

from .conftest import VIEWS, make_view
from .test_report import row_of, section_table


def test_declared_source_is_reported_as_ood(tmp_path):
    observations = []
    for view in VIEWS:
        obs = make_view(view)
        if obs.source == "ZInD":  # declared OOD by its build
            obs = dataclasses.replace(obs, source="KTH", ood=True, metadata={
                **obs.metadata, "provenance": {"ood": True}})
        observations.append(obs)
    release = tmp_path / "release"
    write_release(observations, release)
    out = tmp_path / "eval"
    summary = evaluate(release, method_source("all_floor", None, 1, 0), out, progress=False)
    assert summary["n_ood"] == 2 and summary["settings"]["ood_sources"] == ["KTH", "ScanNet++"]
    build_report([out], tmp_path / "report", ReportConfig(dpi=40))
    markdown = (tmp_path / "report" / "report.md").read_text()
    assert row_of(section_table(markdown, "Per source data set"), "all_floor",
                  Source="KTH (OOD)")["N"] == "1"
    assert row_of(section_table(markdown, "Per source data set"), "all_floor",
                  Source="ScanNet++ (OOD)")["N"] == "1"
    assert row_of(section_table(markdown, "Runs"), "all_floor")["observations"] == (
        f"test split, OOD KTH, ScanNet++ (N = {len(VIEWS)})")
