"""Tests for ``flatlands pack`` (and pack_release behind it)."""

import importlib.util
import json
import zipfile

import numpy as np
import pytest
from PIL import Image

from flatlands import cli
from flatlands.io.release import Release, write_release
from flatlands.io.store import MANIFEST_NAME, PackedStore
from flatlands.observation import MAP_NAMES, Observation


@pytest.fixture(autouse=True)
def all_subcommands():
    # cli.main imports every command module; skip while one of them is still unwritten
    for name in cli.SUBCOMMANDS:
        if importlib.util.find_spec(f"flatlands.commands.{name}") is None:
            pytest.importorskip(f"flatlands.commands.{name}")


def rect(r0, r1, c0, c1):
    values = np.zeros((256, 256), dtype=bool)
    values[r0:r1, c0:c1] = True
    return values


def room(obs_id, shift, split, source):
    valid = rect(30 + shift, 250, 10, 240 - shift)
    floor = rect(90, 230, 50 + shift, 210)
    observed = valid & rect(100 + shift, 190, 70, 180)
    return Observation(obs_id=obs_id, floor=floor, valid=valid,
                       observed_floor=floor & observed, unobserved=valid & ~observed,
                       metadata={"scene": {"dataset": source, "scene_id": f"s{shift}"}},
                       split=split, source=source)


@pytest.fixture
def release(tmp_path):
    observations = [
        room("t0", 0, "train", "ScanNet"), room("t1", 2, "train", "ZInD"),
        room("v0", 4, "val", "3RScan"), room("x0", 6, "test", "ScanNet++"),
        room("x1", 8, "test", "ScanNet"),
    ]
    write_release(observations, tmp_path / "release")
    return tmp_path / "release"


def test_pack_writes_a_store_equal_to_the_release(release, tmp_path, capsys):
    out = tmp_path / "store"
    assert cli.main(["pack", str(release), str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "packed 5 observations" in printed
    lines = {line.split()[0]: line.split()[1] for line in printed.splitlines()
             if line.startswith("  ")}
    assert lines == {"train": "2", "val": "1", "test": "2"}
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    data_bytes = sum((out / split["file"]).stat().st_size for split in manifest["splits"].values())
    assert f"{data_bytes / 5:.0f} bytes per observation" in printed
    assert "0 invalid observations skipped" in printed
    assert manifest["ood_sources"] == ["ScanNet++"]

    reference = Release(release)
    store = PackedStore(out)
    assert [e.obs_id for e in store.entries] == [e.obs_id for e in reference.entries]
    for expected, read in zip(reference, store, strict=True):
        for name in MAP_NAMES:
            assert np.array_equal(getattr(read, name), getattr(expected, name))
        assert read.metadata == expected.metadata
        assert (read.obs_id, read.split, read.source, read.ood) == (
            expected.obs_id, expected.split, expected.source, expected.ood)
    assert [e.obs_id for e in store.entries if e.ood] == ["x0"]


def test_pack_with_user_ood_source(release, tmp_path, capsys):
    out = tmp_path / "store"
    assert cli.main(["pack", str(release), str(out), "--quiet", "--ood-source", "ZInD",
                     "--ood-source", "3rscan"]) == 0
    assert json.loads((out / MANIFEST_NAME).read_text())["ood_sources"] == ["3RScan", "ZInD"]
    assert sorted(e.obs_id for e in PackedStore(out).entries if e.ood) == ["t1", "v0"]


def break_one_png(release):
    png = next(release.rglob("obs_v0")) / "unobserved.png"
    grey = np.asarray(Image.open(png)).copy()
    grey[0, 0] = 77  # neither 0 nor 255
    Image.fromarray(grey).save(png)
    return png


def test_bad_observation_stops_the_pack_and_writes_nothing(release, tmp_path, capsys):
    png = break_one_png(release)
    out = tmp_path / "store"
    assert cli.main(["pack", str(release), str(out), "--quiet"]) == 2
    error = capsys.readouterr().err
    assert str(png) in error and "non-binary" in error
    assert not out.exists()


def test_skip_invalid_packs_the_rest_and_reports_it(release, tmp_path, capsys):
    png = break_one_png(release)
    out = tmp_path / "store"
    assert cli.main(["pack", str(release), str(out), "--quiet", "--skip-invalid"]) == 0
    captured = capsys.readouterr()
    assert "packed 4 observations" in captured.out
    assert "1 invalid observations skipped" in captured.out
    assert str(png) in captured.err
    assert sorted(e.obs_id for e in PackedStore(out).entries) == ["t0", "t1", "x0", "x1"]


def test_pack_refuses_a_folder_that_is_not_a_store(release, tmp_path, capsys):
    assert cli.main(["pack", str(release), str(release), "--quiet"]) == 2
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "keep.txt").write_text("x")
    assert cli.main(["pack", str(release), str(busy), "--quiet"]) == 2
    assert "not empty" in capsys.readouterr().err
    assert [p.name for p in busy.iterdir()] == ["keep.txt"]


def test_pack_reads_the_zip_archive(release, tmp_path, capsys):
    archive = tmp_path / "release.zip"
    with zipfile.ZipFile(archive, "w") as bundle:
        for path in sorted(release.rglob("*")):
            if path.is_file():
                bundle.write(path, f"FlatLands/{path.relative_to(release).as_posix()}")
    out = tmp_path / "store"
    assert cli.main(["pack", str(archive), str(out), "--quiet"]) == 0
    assert "packed 5 observations" in capsys.readouterr().out
    from_zip = [(e.obs_id, e.split, e.source) for e in PackedStore(out).entries]
    assert from_zip == [(o.obs_id, o.split, o.source) for o in Release(release)]
