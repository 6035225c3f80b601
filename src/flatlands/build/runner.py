"""Build a FlatLands-format data set from scenes: plan, make each scene, write, report.

``OUT/`` receives the release (``OUT/<train|validation|test>/obs_<id>/``) and:

- ``OUT/.build/config.json``: the build's settings (a rerun with other settings is refused);
- ``OUT/.build/scenes/<key>.json``: one marker per finished scene spec (its stage counts
  and per-observation figures, or the error that made it skip). A rerun, or another
  shard, skips specs whose marker exists; a killed spec is redone from scratch (its
  observations are rewritten atomically, so none is ever half-written);
- ``OUT/stats.json`` / ``OUT/stats.md``: written once every spec of the plan has a marker.

Every observation records whether its source was declared out-of-distribution
(``--ood-source``) as ``provenance.ood``, so that ``flatlands evaluate`` and ``pack`` of
the release (folder, zip, or a store packed from it) treat it as OOD without the flag.

Each scene's observations depend only on the build seed and the scene id, so the output
is the same whatever ``--workers`` and ``--shard``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import shutil
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from flatlands.build.plan import (
    SceneSpec,
    assign_splits,
    enumerate_scenes,
    shard_of,
)
from flatlands.build.stats import render_stats, summarize_markers
from flatlands.errors import FlatLandsDataError
from flatlands.files import atomic_write_json, atomic_write_text, read_json
from flatlands.io.release import OOD_KEY, SPLIT_FOLDERS, write_observation
from flatlands.scenes.scene import BEVScene
from flatlands.synthesis.config import SynthesisConfig
from flatlands.synthesis.observe import assign_split, observe_scene

BUILD_FOLDER = ".build"


@dataclass(frozen=True)
class BuildConfig:
    """Everything that determines a build's output.

    Attributes:
        kind: ``--from`` value (see :data:`flatlands.build.plan.SOURCE_KINDS`).
        path: input file or folder (``None`` for procedural).
        scenes: number of procedural scenes.
        seed: build seed (procedural layouts, camera poses, split order).
        source: source data set name recorded in the metadata.
        ood_sources: sources sent wholly to the test split.
        source_options: keyword options of the scene loader (e.g. ``axis_transform``).
        synthesis: camera, visibility, acceptance and filter settings.
        fixed_splits: scene group -> split, from a split file (``--split-file``); the
            other groups are split by the seeded 80/10/10 rule.
    """

    kind: str
    path: str | None = None
    scenes: int = 0
    seed: int = 0
    source: str | None = None
    ood_sources: tuple[str, ...] = ()
    source_options: dict[str, Any] = field(default_factory=dict)
    synthesis: SynthesisConfig = field(default_factory=SynthesisConfig)
    fixed_splits: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able settings (saved as ``OUT/.build/config.json``; ``fixed_splits`` only
        when given, so earlier build folders resume)."""
        values = asdict(self)
        values["path"] = str(Path(self.path).resolve()) if self.path else None
        values["ood_sources"] = list(self.ood_sources)
        values["synthesis"] = self.synthesis.to_dict()
        if not self.fixed_splits:
            del values["fixed_splits"]
        return values


def scene_seed(seed: int, scene_id: str) -> int:
    """Seed of one scene's camera poses: a hash of the build seed and the scene id."""
    digest = hashlib.blake2b(f"{seed}:{scene_id}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 1


_LOADERS: dict[str, tuple[str, str, str]] = {
    "procedural": ("flatlands.scenes.procedural", "ProceduralConfig", "generate_scene"),
    "mesh": ("flatlands.scenes.mesh", "MeshSourceConfig", "load_mesh_scene"),
    "pointcloud": ("flatlands.scenes.pointcloud", "PointCloudSourceConfig",
                   "load_pointcloud_scene"),
    "zind": ("flatlands.scenes.zind", "ZindConfig", "load_zind_scenes"),
    "rosmap": ("flatlands.scenes.rosmap", "RosMapConfig", "load_rosmap_scene"),
}
"""Per source kind: module, loader config class, loader function."""


def source_config(config: BuildConfig, source: str) -> Any:
    """The loader config of ``config.kind`` with the build's source options.

    Raises:
        FlatLandsDataError: an option the source kind does not take, or a bad value.
    """
    module_name, class_name, _ = _LOADERS[config.kind]
    cls = getattr(importlib.import_module(module_name), class_name)
    options = dict(config.source_options)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise FlatLandsDataError(f"--from {config.kind}",
                                 f"does not take the option(s) {', '.join(unknown)}")
    if "source" in names and config.kind != "procedural":
        options["source"] = source
    try:
        return cls(**options)
    except (TypeError, ValueError) as error:
        raise FlatLandsDataError(f"--from {config.kind}", f"bad option: {error}") from None


def load_scenes(spec: SceneSpec, config: BuildConfig) -> list[BEVScene]:
    """Load (or generate) the scenes of one spec; ZInD files give one scene per floor."""
    module_name, _, loader_name = _LOADERS[spec.kind]
    loader = getattr(importlib.import_module(module_name), loader_name)
    options = source_config(config, spec.source)
    if spec.kind == "procedural":
        scene = loader(spec.index, config.seed, options)
        if spec.source != scene.metadata.source:
            scene.metadata.source = spec.source
        return [scene]
    scenes = loader(spec.path, options)
    return list(scenes) if isinstance(scenes, list) else [scenes]


def build_spec(spec: SceneSpec, split: str, config: BuildConfig, out: Path) -> dict[str, Any]:
    """Make and write every observation of one spec; return its marker (not yet saved).

    A bad scene (unreadable file, empty floor, ...) is not fatal: the marker records the
    error and the build goes on.
    """
    marker: dict[str, Any] = {"key": spec.key, "group": spec.group, "source": spec.source,
                              "split": split, "path": spec.path, "scenes": [], "error": None}
    try:
        scenes = load_scenes(spec, config)
        for scene in scenes:
            scene.check()
            scene_id = scene.metadata.scene_id
            prefix = f"{spec.key}" if len(scenes) == 1 else f"{spec.key}_{scene_id}"

            def make_id(number: int, prefix: str = prefix) -> str:
                return f"{prefix}_{number:03d}"

            observations, counts = observe_scene(
                scene, config.synthesis, scene_seed(config.seed, scene_id), make_id=make_id)
            figures = []
            for observation in observations:
                assign_split(observation, split)
                _record_ood(observation, spec.source in config.ood_sources)
                write_observation(observation, out, overwrite=True)
                figures.append(_observation_figures(observation))
            marker["scenes"].append({
                "scene_id": scene_id, "floor_area_m2": scene.floor_area_m2,
                "counts": counts, "observations": figures,
            })
    except FlatLandsDataError as error:
        marker["error"] = str(error)
    except (OSError, ValueError) as error:  # a loader's own error on a broken file
        marker["error"] = f"{spec.path or spec.key}: {type(error).__name__}: {error}"
    return marker


def _record_ood(observation: Any, ood: bool) -> None:
    """Record in the metadata (``provenance.ood``) whether the source is declared OOD (the
    rule :func:`~flatlands.build.plan.assign_splits` sends wholly to test by)."""
    metadata = dict(observation.metadata)
    metadata["provenance"] = {**(metadata.get("provenance") or {}), OOD_KEY: bool(ood)}
    observation.metadata = metadata
    observation.ood = bool(ood)


def _observation_figures(observation: Any) -> dict[str, Any]:
    """What the build statistics need from one written observation."""
    from flatlands.quantities import floor_prevalence, r_cond

    cells = observation.floor.size
    region = observation.unobserved & observation.valid
    return {
        "obs_id": observation.obs_id,
        "r_cond": float(r_cond(observation.observed_floor, observation.floor)),
        "floor_prevalence": float(floor_prevalence(observation.floor, region)),
        "valid_coverage": float(observation.valid.sum() / cells),
        "floor_coverage": float(observation.floor.sum() / cells),
        "observed_floor_coverage": float(observation.observed_floor.sum() / cells),
    }


def _marker_path(out: Path, key: str) -> Path:
    return out / BUILD_FOLDER / "scenes" / f"{key}.json"


def _check_config(out: Path, settings: dict[str, Any]) -> None:
    path = out / BUILD_FOLDER / "config.json"
    if path.exists():
        previous = read_json(path, "remove the folder or use another --out")
        if previous != settings:
            changed = sorted(k for k in settings.keys() | previous.keys()
                             if settings.get(k) != previous.get(k))
            raise FlatLandsDataError(path, f"this folder holds a build with other settings "
                                           f"({', '.join(changed)}); use another --out")
    else:
        atomic_write_json(path, settings)


def _remove_partial_folders(out: Path) -> int:
    """Delete the writer's hidden staging folders left by a killed build."""
    removed = 0
    for folder in [out, *(out / name for name in SPLIT_FOLDERS.values())]:
        if folder.is_dir():
            for staging in folder.glob(".obs_*.partial-*"):
                shutil.rmtree(staging, ignore_errors=True)
                removed += 1
    return removed


def _run_one(arguments: tuple[SceneSpec, str, BuildConfig, Path]) -> dict[str, Any]:
    spec, split, config, out = arguments
    marker = build_spec(spec, split, config, out)
    atomic_write_json(_marker_path(out, spec.key), marker)
    return marker


def build(
    config: BuildConfig,
    out: str | Path,
    *,
    workers: int = 1,
    shard: tuple[int, int] = (0, 1),
    progress: bool = True,
    on_marker: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Build (or resume) the data set described by ``config`` into ``out``.

    Args:
        config: the build settings.
        out: output folder (release layout plus ``.build/`` and the statistics).
        workers: processes making scenes in parallel.
        shard: ``(i, N)``: make only every N-th scene spec starting at i.
        progress: show a progress bar.
        on_marker: called with each finished spec's marker (e.g. to report errors).

    Returns:
        ``{"planned", "finished", "made", "failed", "complete", "stats"}`` where ``stats``
        is the statistics dict once the whole plan is finished, else ``None``.
    """
    out = Path(out)
    specs = enumerate_scenes(config.kind, config.path, scenes=config.scenes, seed=config.seed,
                             source=config.source)
    try:
        splits = assign_splits(specs, seed=config.seed, ood_sources=config.ood_sources,
                               fixed=config.fixed_splits)
    except ValueError as error:
        raise FlatLandsDataError("--split-file", str(error)) from error
    source_config(config, specs[0].source)  # a bad option fails here, not once per scene
    out.mkdir(parents=True, exist_ok=True)
    _check_config(out, config.to_dict())
    _remove_partial_folders(out)
    todo = [spec for spec in shard_of(specs, shard)
            if not _marker_path(out, spec.key).exists()]
    jobs = [(spec, splits[spec.group], config, out) for spec in todo]
    made = failed = 0
    bar = tqdm(total=len(jobs), desc=f"build {config.kind}", unit="scene", disable=not progress)
    observations = 0
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            results = pool.map(_run_one, jobs, chunksize=1)
            for marker in results:
                made, failed, observations = _tally(marker, made, failed, observations)
                bar.update(1)
                bar.set_postfix(observations=observations, failed=failed)
                if on_marker:
                    on_marker(marker)
    else:
        for job in jobs:
            marker = _run_one(job)
            made, failed, observations = _tally(marker, made, failed, observations)
            bar.update(1)
            bar.set_postfix(observations=observations, failed=failed)
            if on_marker:
                on_marker(marker)
    bar.close()
    markers = [_marker_path(out, spec.key) for spec in specs]
    finished = [read_json(path, "remove it to make the scene again")
                for path in markers if path.exists()]
    complete = len(finished) == len(specs)
    stats = None
    if complete:
        stats = summarize_markers(finished, config.to_dict())
        atomic_write_json(out / "stats.json", stats)
        atomic_write_text(out / "stats.md", render_stats(stats))
    return {"planned": len(specs), "finished": len(finished), "made": made, "failed": failed,
            "complete": complete, "stats": stats}


def _tally(marker: dict[str, Any], made: int, failed: int, observations: int
           ) -> tuple[int, int, int]:
    if marker["error"]:
        return made, failed + 1, observations
    count = sum(len(scene["observations"]) for scene in marker["scenes"])
    return made + 1, failed, observations + count
