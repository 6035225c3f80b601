"""A source declared OOD at build time (``--ood-source``) is OOD wherever the release goes:
the folder, its zip and a store packed from it, in ``evaluate`` without the flag."""

from __future__ import annotations

import csv
import json
import zipfile
from pathlib import Path

import pytest

from flatlands.build.runner import BuildConfig, build
from flatlands.cli import main
from flatlands.io.data import open_observations
from flatlands.io.store import MANIFEST_NAME

from .test_build import SYNTHESIS

OOD_SOURCE = "Synthetic"


@pytest.fixture(scope="module")
def releases(tmp_path_factory) -> dict[str, Path]:
    """``parent/id`` (Procedural, nothing declared) and ``parent/ood`` (built with
    ``--ood-source Synthetic``), the parent's zip and a store packed from the parent."""
    parent = tmp_path_factory.mktemp("ood") / "parent"
    build(BuildConfig(kind="procedural", scenes=3, seed=1, synthesis=SYNTHESIS), parent / "id",
          progress=False)
    assert main(["build", "--from", "procedural", "--scenes", "2", "--seed", "2",
                 "--per-scene", "3", "--max-attempts", "60", "--source-name", OOD_SOURCE,
                 "--ood-source", OOD_SOURCE, "--out", str(parent / "ood"), "--quiet"]) == 0
    archive = parent.parent / "parent.zip"
    with zipfile.ZipFile(archive, "w") as bundle:
        for path in sorted(parent.rglob("*")):
            if path.is_file():
                bundle.write(path, path.relative_to(parent.parent).as_posix())
    store = parent.parent / "store"
    assert main(["pack", str(parent), str(store), "--quiet"]) == 0
    return {"parent": parent, "zip": archive, "store": store}


def _evaluate(data: Path, out: Path, *extra: str) -> tuple[list[dict[str, str]], dict]:
    assert main(["evaluate", "--data", str(data), "--split", "all", "--method", "all_floor",
                 "--out", str(out), "--quiet", *extra]) == 0
    with (out / "per_observation.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    return rows, json.loads((out / "summary.json").read_text())


def test_build_records_the_declaration_in_every_observation(releases):
    parent = releases["parent"]
    ood = list(open_observations(parent / "ood"))
    assert ood and all(obs.metadata["provenance"]["ood"] is True for obs in ood)
    assert {obs.split for obs in ood} == {"test"}  # sent wholly to test, as before
    assert all(obs.metadata["provenance"]["ood"] is False
               for obs in open_observations(parent / "id"))


@pytest.mark.parametrize("form", ["parent", "zip", "store"])
def test_declared_source_is_ood_without_the_flag(releases, tmp_path, form, capsys):
    parent = releases["parent"]
    n_id = len(open_observations(parent / "id"))
    n_ood = len(open_observations(parent / "ood"))
    rows, summary = _evaluate(releases[form], tmp_path / "eval")
    assert {row["source"] for row in rows if row["ood"] == "1"} == {OOD_SOURCE}
    assert (summary["n_id"], summary["n_ood"]) == (n_id, n_ood)
    assert f"ID {n_id}, OOD {n_ood}" in capsys.readouterr().out
    run = json.loads((tmp_path / "eval" / "run.json").read_text())
    # ScanNet++ (the default) is not in the data, and the data says nothing about it
    assert run["ood_sources"] == summary["settings"]["ood_sources"] == ["ScanNet++", OOD_SOURCE]
    # a given --ood-source is added to the declared ones
    rows, summary = _evaluate(releases[form], tmp_path / "flag", "--ood-source", "Procedural")
    assert all(row["ood"] == "1" for row in rows) and summary["n_ood"] == n_id + n_ood
    assert summary["settings"]["ood_sources"] == ["Procedural", OOD_SOURCE]


def test_the_ood_only_build_alone_and_the_default(releases, tmp_path):
    parent = releases["parent"]
    _, summary = _evaluate(parent / "ood", tmp_path / "ood")  # the "KTH" case
    assert summary["n_id"] == 0 and summary["n_ood"] == summary["n"] > 0
    # a release that declares nothing OOD keeps the paper's default (ScanNet++)
    _, summary = _evaluate(parent / "id", tmp_path / "id")
    assert summary["n_ood"] == 0 and summary["settings"]["ood_sources"] == ["ScanNet++"]


def test_pack_carries_the_declaration(releases, tmp_path, capsys):
    manifest = json.loads((releases["store"] / MANIFEST_NAME).read_text())
    assert manifest["declared_ood_sources"] == [OOD_SOURCE]
    assert manifest["ood_sources"] == ["ScanNet++", OOD_SOURCE]
    assert main(["pack", str(releases["parent"]), str(tmp_path / "store"), "--quiet",
                 "--ood-source", "Procedural"]) == 0
    manifest = json.loads((tmp_path / "store" / MANIFEST_NAME).read_text())
    assert manifest["ood_sources"] == ["Procedural", OOD_SOURCE]
    capsys.readouterr()
    assert main(["validate", str(releases["parent"]), "--quiet"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert any(line.split()[:3] == ["test", OOD_SOURCE, "1"] for line in table)
    assert all(line.split()[2] == "0" for line in table if line.split()[1:2] == ["Procedural"])
