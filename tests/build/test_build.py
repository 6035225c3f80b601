"""``flatlands build``: a valid, evaluable release; determinism; resume; bad scenes."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from flatlands.build import runner
from flatlands.build.runner import BuildConfig, build
from flatlands.cli import main
from flatlands.errors import FlatLandsDataError
from flatlands.io.data import open_observations
from flatlands.synthesis.config import SynthesisConfig

SYNTHESIS = dataclasses.replace(SynthesisConfig(), per_scene=3, max_attempts=60)
CONFIG = BuildConfig(kind="procedural", scenes=5, seed=1, synthesis=SYNTHESIS)


def _tree(root: Path) -> dict[str, str]:
    """Digest of every file under ``root`` except the build's own bookkeeping."""
    return {str(path.relative_to(root)): hashlib.sha1(path.read_bytes()).hexdigest()
            for path in sorted(root.rglob("*"))
            if path.is_file() and ".build" not in path.parts}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reference")
    result = build(CONFIG, out, progress=False)
    assert result["complete"] and result["failed"] == 0
    return out


def test_build_writes_a_valid_release_split_by_scene(reference):
    observations = open_observations(reference)
    assert len(observations) > 0
    split_of_scene: dict[str, set[str]] = {}
    for obs in observations:  # reading checks every SPEC §2 invariant
        scene = obs.obs_id.rsplit("_", 1)[0]
        split_of_scene.setdefault(scene, set()).add(obs.split)
        assert obs.source == "Procedural"
        assert obs.observed_floor.sum() / obs.floor.sum() >= 0.10  # canonical filter
        meta = obs.metadata["observation"]
        assert len(meta["camera_position_m"]) == 2 and "heading_deg" in meta
        assert "source_path" in obs.metadata["scene"]
    assert all(len(splits) == 1 for splits in split_of_scene.values())
    assert {s for splits in split_of_scene.values() for s in splits} <= {"train", "val", "test"}

    stats = json.loads((reference / "stats.json").read_text())
    assert stats["total_observations"] == len(observations)
    stages = stats["stages"]
    assert stages["attempts"] == stages["accepted"] + stages["rejected.acceptance"]
    assert stages["accepted"] == (stages["kept"] + stages["rejected.curation"]
                                  + stages["rejected.r_cond"])
    assert stages["kept"] == len(observations)
    assert sum(stats["histograms"]["r_cond"]["counts"]) == len(observations)
    assert sum(stats["tiers"].values()) == len(observations)
    assert "# Build statistics" in (reference / "stats.md").read_text()


def test_built_release_is_evaluable(reference, tmp_path):
    assert main(["evaluate", "--data", str(reference), "--split", "all", "--method",
                 "nn_propagation", "--out", str(tmp_path / "eval"), "--quiet"]) == 0
    assert (tmp_path / "eval" / "tables.md").exists()


def test_workers_and_shards_give_identical_output(reference, tmp_path):
    build(CONFIG, tmp_path / "workers", workers=2, progress=False)
    assert _tree(tmp_path / "workers") == _tree(reference)
    first = build(CONFIG, tmp_path / "shards", shard=(0, 2), progress=False)
    assert not first["complete"] and not (tmp_path / "shards" / "stats.json").exists()
    second = build(CONFIG, tmp_path / "shards", shard=(1, 2), progress=False)
    assert second["complete"]
    assert _tree(tmp_path / "shards") == _tree(reference)


def test_resume_after_a_kill_redoes_only_the_unfinished_scene(reference, tmp_path, monkeypatch):
    out = tmp_path / "killed"
    markers = out / ".build" / "scenes"
    written: list[str] = []
    original = runner.write_observation

    def dying(observation, root, **kwargs):
        scene = observation.obs_id.rsplit("_", 1)[0]
        # Killed while writing the second observation of a scene, once one scene is done.
        if any(markers.glob("*.json")) and any(w.startswith(scene) for w in written):
            raise KeyboardInterrupt
        written.append(observation.obs_id)
        return original(observation, root, **kwargs)

    monkeypatch.setattr(runner, "write_observation", dying)
    with pytest.raises(KeyboardInterrupt):
        build(CONFIG, out, progress=False)
    monkeypatch.setattr(runner, "write_observation", original)
    finished = len(list(markers.glob("*.json")))
    assert 1 <= finished < CONFIG.scenes

    calls = []
    original_spec = runner.build_spec
    monkeypatch.setattr(runner, "build_spec",
                        lambda spec, *a: calls.append(spec.key) or original_spec(spec, *a))
    result = build(CONFIG, out, progress=False)
    assert result["complete"] and len(calls) == CONFIG.scenes - finished
    assert _tree(out) == _tree(reference)


def test_rerun_with_other_settings_is_refused(reference):
    with pytest.raises(FlatLandsDataError, match="other settings"):
        build(dataclasses.replace(CONFIG, seed=2), reference, progress=False)


def _rosmap(folder: Path, name: str, *, resolution: bool = True) -> None:
    """A 10 m x 8 m room at 0.05 m/px with a wall across it and a doorway."""
    pixels = np.full((160, 200), 254, dtype=np.uint8)
    pixels[:, :4] = pixels[:, -4:] = pixels[:4, :] = pixels[-4:, :] = 0
    pixels[:, 96:100] = 0
    pixels[70:90, 96:100] = 254  # a 1 m doorway
    Image.fromarray(pixels).save(folder / f"{name}.png")
    lines = [f"image: {name}.png", "origin: [0.0, 0.0, 0.0]", "negate: 0",
             "occupied_thresh: 0.65", "free_thresh: 0.196"]
    if resolution:
        lines.insert(1, "resolution: 0.05")
    (folder / f"{name}.yaml").write_text("\n".join(lines) + "\n")


def test_broken_scene_is_reported_and_skipped(tmp_path, capsys):
    maps = tmp_path / "maps"
    maps.mkdir()
    for name in ("a", "b", "c"):
        _rosmap(maps, name)
    _rosmap(maps, "broken", resolution=False)
    out = tmp_path / "out"
    assert main(["build", "--from", "rosmap", str(maps), "--out", str(out), "--per-scene", "2",
                 "--max-attempts", "40", "--source-name", "Toy", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "broken" in captured.err and "resolution" in captured.err
    stats = json.loads((out / "stats.json").read_text())
    assert [item["key"] for item in stats["failed"]] == ["broken"]
    observations = open_observations(out)
    assert len(observations) > 0
    assert {obs.source for obs in observations} == {"Toy"}


def test_an_option_the_source_does_not_take_fails_before_building(tmp_path, capsys):
    maps = tmp_path / "maps"
    maps.mkdir()
    _rosmap(maps, "a")
    status = main(["build", "--from", "rosmap", str(maps), "--out", str(tmp_path / "out"),
                   "--resolution", "0.05", "--quiet"])
    assert status == 2
    assert "does not take the option(s) resolution_m" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def _room_mesh() -> trimesh.Trimesh:
    """An 8 m x 6 m room: a finely tessellated floor, 2.5 m walls and a 0.75 m table."""
    xs, ys = np.meshgrid(np.linspace(0, 8, 41), np.linspace(0, 6, 31))
    vertices = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    index = np.arange(xs.size).reshape(xs.shape)
    a, b, c, d = index[:-1, :-1], index[:-1, 1:], index[1:, :-1], index[1:, 1:]
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3),
                            np.stack([a, d, c], -1).reshape(-1, 3)])
    parts = [trimesh.Trimesh(vertices, faces, process=False)]
    for extents, centre in (((8.2, 0.1, 2.5), (4, -0.05, 1.25)), ((8.2, 0.1, 2.5), (4, 6.05, 1.25)),
                            ((0.1, 6.2, 2.5), (-0.05, 3, 1.25)), ((0.1, 6.2, 2.5), (8.05, 3, 1.25)),
                            ((1.6, 0.9, 0.75), (5.0, 3.0, 0.375))):
        box = trimesh.creation.box(extents=extents)
        box.apply_translation(centre)
        parts.append(box)
    return trimesh.util.concatenate(parts)


@pytest.mark.parametrize("kind", ["mesh", "pointcloud"])
def test_build_from_a_mesh_or_point_cloud(tmp_path, kind):
    scans = tmp_path / "scans"
    scans.mkdir()
    mesh = _room_mesh()
    if kind == "mesh":
        mesh.export(scans / "room.ply")
    else:
        points = trimesh.sample.sample_surface_even(mesh, 120_000, seed=0)[0]
        trimesh.PointCloud(points).export(scans / "room.ply")
    config = BuildConfig(kind=kind, path=str(scans), seed=0, source="Scans",
                         source_options={"resolution_m": 0.05},
                         synthesis=dataclasses.replace(SYNTHESIS, per_scene=4))
    result = build(config, tmp_path / "out", progress=False)
    assert result["complete"] and result["failed"] == 0
    observations = open_observations(tmp_path / "out")
    assert len(observations) > 0
    for obs in observations:
        assert obs.source == "Scans"
        assert obs.metadata["scene"]["source_path"].endswith("room.ply")
