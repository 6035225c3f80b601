"""End-to-end evaluation of the front end (paper Table S1): render, observe, complete, score.

For every observation the synthesis pipeline makes (exactly as ``flatlands build`` does:
same scene loaders, scene seeds, pose stream, ids and splits), the scene is rendered at
the observation's camera pose (:mod:`flatlands.frontend.render`: a perfect z-depth map and
perfect floor labels) and the RGB-D front end
(:func:`~flatlands.frontend.pipeline.observe_frame`) turns the rendering into its own
evidence ``(F_obs', U')``. Two things are then measured:

1. **agreement** of the front end's evidence with the pipeline's ``(F_obs, U)``, on the
   pipeline's valid region V: ``IoU(F_obs' & V, F_obs & V)``, the IoU of the observed
   footprints ``O' = V & ~U'`` and ``O = V & ~U``, the precision and recall of ``F_obs'``
   against ``F_obs``, and the cell counts ``|F_obs & V|``, ``|U & V|`` of both;
2. **completion through the whole chain**: each method completes the front end's
   ``(F_obs', U')`` and is scored against the pipeline's ground truth F* on
   ``M_eval' = U' & V`` (the cells the front end left for the method that the scene
   defines), next to the same method on the pipeline's own ``(F_obs, U)`` scored on
   ``M_eval = U & V`` (the normal protocol, :func:`~flatlands.evaluation.scoring.score_batch`).

A frame the front end's validity filter rejects
(:class:`~flatlands.frontend.validity.FrontEndError`) is counted with its reason and
skipped; both columns of the methods table are computed on the same accepted observations.
Everything written is deterministic for a given seed except the JSON's ``timings``.

``OUT/`` receives ``end_to_end.md`` (the agreement table and the methods table),
``end_to_end.json`` (settings, counts, rejections, summaries, timings) and
``per_observation.csv`` (one row per accepted observation and method).
"""

from __future__ import annotations

import dataclasses
import re
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from flatlands.build.plan import assign_splits, enumerate_scenes
from flatlands.build.runner import BuildConfig, load_scenes, scene_seed, source_config
from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.scoring import score_batch
from flatlands.evaluation.sources import MethodSamples, method_source
from flatlands.evaluation.tables import summarize
from flatlands.files import (
    atomic_write_json,
    atomic_write_text,
    csv_text,
    format_stat,
    nan_to_none,
)
from flatlands.frontend.pipeline import FrameObservation, FrontEndConfig, observe_frame
from flatlands.frontend.render import LabelSegmenter, render_view, scene_mesh
from flatlands.frontend.validity import FrontEndError
from flatlands.metrics import mean_std
from flatlands.observation import Observation
from flatlands.scenes.scene import BEVScene
from flatlands.synthesis.observe import assign_split, observe_scene

FLOOR_SOURCES: tuple[str, ...] = ("labels", "geometric")
"""How the front end finds the floor pixels: the rendered face labels (a perfect
segmenter) or its geometric segmenter on the rendered depth."""

DEFAULT_PER_SCENE: int = 4
"""Accepted poses per scene by default (``SynthesisConfig.per_scene``; kept <= this)."""

AGREEMENT_COLUMNS: tuple[str, ...] = (
    "iou_observed_floor", "iou_footprint", "observed_floor_precision",
    "observed_floor_recall", "observed_floor_cells_frontend", "observed_floor_cells_pipeline",
    "unobserved_cells_frontend", "unobserved_cells_pipeline",
)
"""Per-observation agreement figures, all on the pipeline's valid region V."""

FRAME_COLUMNS: tuple[str, ...] = ("camera_height_m", "pitch_deg", "roll_deg", "inlier_ratio")
"""The front end's own estimates for the frame (truth: 1.25 m, the pose's pitch, 0)."""

SCORE_COLUMNS: tuple[str, ...] = (
    "eval_cells", "umr", "iou", "f1", "umr_best", "iou_best", "f1_best", "iou_mean", "mes",
)
"""Per-observation completion metrics, once for the chain and once for the pipeline."""

CSV_FILE = "per_observation.csv"
JSON_FILE = "end_to_end.json"
MARKDOWN_FILE = "end_to_end.md"


@dataclass(frozen=True)
class MethodSpec:
    """A method of the run: registry name and optional checkpoint (``NAME[=CHECKPOINT]``)."""

    name: str
    checkpoint: str | None = None

    @classmethod
    def parse(cls, text: str) -> MethodSpec:
        """``"nn_propagation"`` or ``"unet=runs/unet"`` -> :class:`MethodSpec`."""
        name, equals, checkpoint = text.partition("=")
        if not name or (equals and not checkpoint):
            raise ValueError(f"method {text!r}: expected NAME or NAME=CHECKPOINT")
        return cls(name, checkpoint or None)


@dataclass(frozen=True)
class EndToEndConfig:
    """Everything that determines an end-to-end run's output.

    Attributes:
        build: the scenes and the synthesis settings (as ``flatlands build``); its seed
            also seeds the methods (per observation id, as ``flatlands evaluate``).
        methods: the completion methods to score.
        samples: K samples per observation.
        floor: one of :data:`FLOOR_SOURCES`.
        frontend: the front end's settings.
        batch_size: observations per method call.
        conditioning: what the methods are told is unobserved on both sides (``open``, the
            default: ~O, as a robot has it; ``paper``: U = V & ~O).
    """

    build: BuildConfig
    methods: tuple[MethodSpec, ...] = (MethodSpec("nn_propagation"),)
    samples: int = 1
    floor: str = "labels"
    frontend: FrontEndConfig = field(default_factory=FrontEndConfig)
    batch_size: int = 16
    conditioning: str = "open"

    def __post_init__(self) -> None:
        if self.floor not in FLOOR_SOURCES:
            raise ValueError(f"floor must be one of {FLOOR_SOURCES}, got {self.floor!r}")
        if self.samples < 1 or self.batch_size < 1:
            raise ValueError("samples and batch_size must be >= 1")
        if not self.methods:
            raise ValueError("give at least one method")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready settings."""
        return {"build": self.build.to_dict(),
                "methods": [dataclasses.asdict(m) for m in self.methods],
                "samples": self.samples, "floor": self.floor,
                "frontend": self.frontend.to_dict(), "batch_size": self.batch_size,
                "conditioning": self.conditioning}


# --------------------------------------------------------------------------- the pipeline


@dataclass
class SceneObservations:
    """One scene and the pipeline's observations of it (``error`` when it failed)."""

    key: str
    scene: BEVScene | None
    observations: list[Observation]
    error: str | None = None


def pipeline_observations(config: BuildConfig) -> Iterator[SceneObservations]:
    """The scenes of a build and their observations, one scene at a time, made as
    :func:`flatlands.build.runner.build_spec` makes them (same ids, seeds and splits).

    A scene that cannot be loaded or has no camera candidate yields ``error`` (the build
    records it in its marker and goes on; so does this).
    """
    specs = enumerate_scenes(config.kind, config.path, scenes=config.scenes, seed=config.seed,
                             source=config.source)
    splits = assign_splits(specs, seed=config.seed, ood_sources=config.ood_sources,
                           fixed=config.fixed_splits)
    source_config(config, specs[0].source)  # a bad option fails here, not once per scene
    for spec in specs:
        try:
            scenes = load_scenes(spec, config)
        except FlatLandsDataError as error:
            yield SceneObservations(spec.key, None, [], str(error))
            continue
        except (OSError, ValueError) as error:
            yield SceneObservations(spec.key, None, [],
                                    f"{spec.path or spec.key}: {type(error).__name__}: {error}")
            continue
        for scene in scenes:
            scene_id = scene.metadata.scene_id
            prefix = spec.key if len(scenes) == 1 else f"{spec.key}_{scene_id}"

            def make_id(number: int, prefix: str = prefix) -> str:
                return f"{prefix}_{number:03d}"

            try:
                observations, _ = observe_scene(scene, config.synthesis,
                                                scene_seed(config.seed, scene_id),
                                                make_id=make_id)
            except FlatLandsDataError as error:
                yield SceneObservations(prefix, scene, [], str(error))
                continue
            for observation in observations:
                assign_split(observation, splits[spec.group])
            yield SceneObservations(prefix, scene, observations)


def camera_pose(observation: Observation) -> tuple[tuple[float, float], float]:
    """World ``(x, y)`` floor position (metres) and heading (degrees CCW from +x) from an
    observation's metadata."""
    meta = observation.metadata.get("observation") or {}
    position = meta.get("camera_position_m", meta.get("camera_floor_position_m"))
    if position is None or "heading_deg" not in meta:
        raise FlatLandsDataError(observation.obs_id, "metadata has no camera pose")
    return (float(position[0]), float(position[1])), float(meta["heading_deg"])


# --------------------------------------------------------------------------- one frame


def observe_rendering(depth_m: np.ndarray, floor_label: np.ndarray, intrinsics: Any,
                      floor: str, config: FrontEndConfig) -> FrameObservation:
    """Run the front end on a rendering: the given depth and intrinsics, the floor from the
    rendered labels (``floor="labels"``) or from the geometric segmenter.

    Raises:
        FrontEndError: the frame is rejected.
    """
    if floor == "labels":
        blank = np.zeros((*depth_m.shape, 3), dtype=np.uint8)  # the labels need no image
        return observe_frame(blank, depth_m, intrinsics, floor="segformer",
                             segmenter=LabelSegmenter(floor_label), config=config)
    return observe_frame(None, depth_m, intrinsics, floor="geometric", config=config)


def _iou(first: np.ndarray, second: np.ndarray) -> float:
    union = int(np.count_nonzero(first | second))
    return 1.0 if union == 0 else int(np.count_nonzero(first & second)) / union


def _ratio(numerator: int, denominator: int) -> float:
    return float("nan") if denominator == 0 else numerator / denominator


def agreement(observed_floor: np.ndarray, unobserved: np.ndarray,
              observation: Observation) -> dict[str, float | int]:
    """The front end's evidence against the pipeline's, on the pipeline's V.

    Args:
        observed_floor, unobserved: the front end's F_obs', U', bool ``(256, 256)``.
        observation: the pipeline's observation of the same pose.

    Returns:
        :data:`AGREEMENT_COLUMNS`: IoU of F_obs (1 when both are empty), IoU of the
        observed footprint O = V & ~U, precision ``|F_obs' & F_obs| / |F_obs'|`` and recall
        ``|F_obs' & F_obs| / |F_obs|`` (NaN for an empty denominator), and the counts.
    """
    valid = observation.valid
    front_floor, pipe_floor = observed_floor & valid, observation.observed_floor & valid
    front_seen, pipe_seen = valid & ~unobserved, valid & ~observation.unobserved
    common = int(np.count_nonzero(front_floor & pipe_floor))
    return {
        "iou_observed_floor": _iou(front_floor, pipe_floor),
        "iou_footprint": _iou(front_seen, pipe_seen),
        "observed_floor_precision": _ratio(common, int(np.count_nonzero(front_floor))),
        "observed_floor_recall": _ratio(common, int(np.count_nonzero(pipe_floor))),
        "observed_floor_cells_frontend": int(np.count_nonzero(front_floor)),
        "observed_floor_cells_pipeline": int(np.count_nonzero(pipe_floor)),
        "unobserved_cells_frontend": int(np.count_nonzero(unobserved & valid)),
        "unobserved_cells_pipeline": int(np.count_nonzero(observation.unobserved & valid)),
    }


def chain_observation(observation: Observation, frame: FrameObservation) -> Observation:
    """The scoring view of the chain: the front end's evidence ``(F_obs', U')`` with the
    pipeline's F* and V, so that :func:`score_batch` scores on ``U' & V``.

    Not a SPEC §2 observation (F_obs' need not lie within F*, nor U' within V): it is
    only completed and scored, never written.
    """
    return Observation(obs_id=observation.obs_id, floor=observation.floor,
                       valid=observation.valid, observed_floor=frame.observed_floor,
                       unobserved=frame.unobserved, metadata=observation.metadata,
                       split=observation.split, source=observation.source, ood=observation.ood)


_NUMBER = re.compile(r"\d+(\.\d+)?")


def reason_kind(reason: str) -> str:
    """A rejection reason with its numbers replaced by ``#``, to count reasons by kind."""
    return _NUMBER.sub("#", reason)


# --------------------------------------------------------------------------- the run


@dataclass
class _Accepted:
    observation: Observation
    chain: Observation
    figures: dict[str, Any]


def _score(source: MethodSamples, observations: Sequence[Observation],
           batch_size: int) -> list[dict[str, Any]]:
    records: list[dict[str, Any]] = []
    for start in range(0, len(observations), batch_size):
        batch = observations[start:start + batch_size]
        records.extend(score_batch(batch, source(batch)))
    for record, observation in zip(records, observations, strict=True):
        record["eval_cells"] = int(np.count_nonzero(observation.unobserved & observation.valid))
    return records


def run_end_to_end(config: EndToEndConfig, out: str | Path, *,
                   progress: bool = True) -> dict[str, Any]:
    """Run the end-to-end evaluation and write ``OUT`` (see the module doc).

    Returns:
        the JSON summary (also written to ``OUT/end_to_end.json``).

    Raises:
        FlatLandsDataError: bad source options, an unknown method or a missing checkpoint,
            or no observation the front end accepts.
    """
    out = Path(out)
    sources = []
    for spec in config.methods:
        try:
            sources.append(method_source(spec.name, spec.checkpoint, config.samples,
                                         config.build.seed, config.conditioning))
        except (KeyError, ValueError) as error:
            raise FlatLandsDataError(f"--methods {spec.name}", str(error).strip("'\"")) from None

    accepted: list[_Accepted] = []
    rejected: list[dict[str, str]] = []
    failed_scenes: list[dict[str, str]] = []
    triangles: list[int] = []
    timings: dict[str, list[float]] = {"synthesis_s": [], "mesh_s": [], "render_s": [],
                                       "frontend_s": []}
    camera = config.build.synthesis.camera
    bar = tqdm(total=None if config.build.kind != "procedural" else config.build.scenes,
               desc="e2e scenes", unit="scene", disable=not progress)
    scenes = pipeline_observations(config.build)
    while True:
        clock = time.perf_counter()
        item = next(scenes, None)
        if item is None:
            break
        timings["synthesis_s"].append(time.perf_counter() - clock)
        bar.update(1)
        if item.error is not None:
            failed_scenes.append({"scene": item.key, "error": item.error})
            continue
        if not item.observations:
            continue
        clock = time.perf_counter()
        mesh = scene_mesh(item.scene)
        timings["mesh_s"].append(time.perf_counter() - clock)
        triangles.append(len(mesh.faces))
        for observation in item.observations:
            position, heading = camera_pose(observation)
            clock = time.perf_counter()
            view = render_view(mesh, None, position, heading, camera)
            timings["render_s"].append(time.perf_counter() - clock)
            clock = time.perf_counter()
            try:
                frame = observe_rendering(view.depth_m, view.floor_label, view.intrinsics,
                                          config.floor, config.frontend)
            except FrontEndError as error:
                rejected.append({"obs_id": observation.obs_id, "reason": error.reason})
                continue
            finally:
                timings["frontend_s"].append(time.perf_counter() - clock)
            if not (frame.unobserved & observation.valid).any():
                rejected.append({"obs_id": observation.obs_id,
                                 "reason": "no unobserved cell inside the scene's valid region"})
                continue
            figures = {
                "obs_id": observation.obs_id,
                "scene_id": (observation.metadata.get("scene") or {}).get("scene_id", ""),
                "split": observation.split or "", "source": observation.source,
                **agreement(frame.observed_floor, frame.unobserved, observation),
                **{name: float(getattr(frame, name)) for name in FRAME_COLUMNS},
            }
            accepted.append(_Accepted(observation, chain_observation(observation, frame),
                                      figures))
        bar.set_postfix(accepted=len(accepted), rejected=len(rejected))
    bar.close()
    if not accepted:
        reasons = Counter(reason_kind(r["reason"]) for r in rejected)
        failures = ""
        if failed_scenes:
            failures = (f"; failed scenes: {len(failed_scenes)}, the first "
                        f"{failed_scenes[0]['scene']}: {failed_scenes[0]['error']}")
        raise FlatLandsDataError(out, "no observation to score: the pipeline made "
                                 f"{len(rejected)} and the front end rejected all of them "
                                 f"({dict(reasons)}){failures}")

    rows: list[dict[str, Any]] = []
    method_summaries = []
    pipeline_side = [a.observation for a in accepted]
    chain_side = [a.chain for a in accepted]
    for source in tqdm(sources, desc="e2e methods", unit="method", disable=not progress):
        chain_records = _score(source, chain_side, config.batch_size)
        pipeline_records = _score(source, pipeline_side, config.batch_size)
        for item, chain, pipe in zip(accepted, chain_records, pipeline_records, strict=True):
            rows.append({**item.figures, "method": source.label,
                         **{f"chain_{c}": chain[c] for c in SCORE_COLUMNS},
                         **{f"pipeline_{c}": pipe[c] for c in SCORE_COLUMNS}})
        method_summaries.append({
            "method": source.label, "samples": config.samples, "n": len(accepted),
            "chain": {c: list(mean_std([r[c] for r in chain_records])) for c in SCORE_COLUMNS},
            "pipeline": {c: list(mean_std([r[c] for r in pipeline_records]))
                         for c in SCORE_COLUMNS},
            "chain_summary": summarize(chain_records, source.label, config.samples),
            "pipeline_summary": summarize(pipeline_records, source.label, config.samples),
        })

    figures = [a.figures for a in accepted]
    observations = len(accepted) + len(rejected)
    summary = {
        "settings": config.to_dict(),
        "counts": {
            "scenes": len(timings["synthesis_s"]),
            "failed_scenes": len(failed_scenes),
            "observations": observations,
            "accepted": len(accepted),
            "rejected": len(rejected),
        },
        "rejection_reasons": dict(sorted(Counter(reason_kind(r["reason"])
                                                 for r in rejected).items())),
        "rejected": rejected,
        "failed_scenes": failed_scenes,
        "agreement": {c: list(mean_std([f[c] for f in figures]))
                      for c in (*AGREEMENT_COLUMNS, *FRAME_COLUMNS)},
        "methods": method_summaries,
        "mesh": {"scenes_meshed": len(triangles),
                 "triangles_mean": float(np.mean(triangles)) if triangles else float("nan"),
                 "triangles_max": int(max(triangles, default=0))},
        "timings": {name: {"mean": float(np.mean(v)) if v else float("nan"),
                           "total": float(np.sum(v)), "count": len(v)}
                    for name, v in timings.items()},
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / CSV_FILE, _csv_text(rows))
    atomic_write_json(out / JSON_FILE, nan_to_none(summary))
    atomic_write_text(out / MARKDOWN_FILE, render_markdown(summary))
    return summary


# --------------------------------------------------------------------------- outputs


def csv_columns() -> list[str]:
    """Columns of ``per_observation.csv``."""
    return ["obs_id", "scene_id", "split", "source", *AGREEMENT_COLUMNS, *FRAME_COLUMNS,
            "method", *(f"chain_{c}" for c in SCORE_COLUMNS),
            *(f"pipeline_{c}" for c in SCORE_COLUMNS)]


def _csv_text(rows: Sequence[dict[str, Any]]) -> str:
    return csv_text(csv_columns(), rows)


AGREEMENT_LABELS: dict[str, tuple[str, int]] = {
    "iou_observed_floor": ("IoU of F_obs (front end vs pipeline)", 3),
    "iou_footprint": ("IoU of the observed footprint O = V & ~U", 3),
    "observed_floor_precision": ("precision of the front end's F_obs", 3),
    "observed_floor_recall": ("recall of the pipeline's F_obs", 3),
    "observed_floor_cells_frontend": ("F_obs cells, front end", 1),
    "observed_floor_cells_pipeline": ("F_obs cells, pipeline", 1),
    "unobserved_cells_frontend": ("U cells, front end", 1),
    "unobserved_cells_pipeline": ("U cells, pipeline", 1),
    "camera_height_m": ("estimated camera height (m; true 1.25)", 4),
    "pitch_deg": ("estimated pitch (deg)", 3),
    "roll_deg": ("estimated roll (deg)", 3),
    "inlier_ratio": ("RANSAC inlier ratio", 3),
}
"""Row label and decimals of each agreement figure in ``end_to_end.md``."""


def method_columns(samples: int) -> tuple[str, ...]:
    """The metrics of the methods table: UMR, IoU, F1 of the first sample, and with K > 1
    the best-of-K IoU and the MES."""
    return ("umr", "iou", "f1") if samples == 1 else ("umr", "iou", "f1", "iou_best", "mes")


METRIC_LABELS: dict[str, str] = {"umr": "UMR", "iou": "IoU", "f1": "F1", "iou_best": "IoU_b",
                                 "mes": "MES"}


def render_markdown(summary: dict[str, Any]) -> str:
    """``end_to_end.md``: counts, rejections, the agreement table and the methods table."""
    counts = summary["counts"]
    settings = summary["settings"]
    samples = settings["samples"]
    lines = ["# End-to-end evaluation of the front end", "",
             f"Scenes: {counts['scenes']} ({counts['failed_scenes']} failed); pipeline "
             f"observations: {counts['observations']}; accepted by the front end: "
             f"{counts['accepted']}; rejected: {counts['rejected']}. Floor pixels from: "
             f"{settings['floor']}; K = {samples}; seed {settings['build']['seed']}.", ""]
    if summary["rejection_reasons"]:
        lines += ["Rejected frames by reason:", ""]
        lines += [f"- {reason}: {count}" for reason, count in
                  summary["rejection_reasons"].items()]
        lines.append("")
    lines += ["## Agreement with the pipeline", "",
              "Per observation on the pipeline's valid region V, then mean ± std over the "
              "accepted observations.", "",
              "| figure | mean ± std |", "|---|---|"]
    for name, (label, digits) in AGREEMENT_LABELS.items():
        lines.append(f"| {label} | {format_stat(summary['agreement'][name], digits)} |")
    columns = method_columns(samples)
    header = ["method", "K", "N",
              *(f"chain {METRIC_LABELS[c]}" for c in columns),
              *(f"pipeline {METRIC_LABELS[c]}" for c in columns)]
    lines += ["", "## Completion through the chain", "",
              "chain: the method completes the front end's (F_obs', U') and is scored "
              "against F* on M_eval' = U' & V; pipeline: the same method on the pipeline's "
              "(F_obs, U), scored on M_eval = U & V (the normal protocol). Same "
              "observations in both; mean ± std over observations.", "",
              "| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for method in summary["methods"]:
        cells = [method["method"], str(method["samples"]), str(method["n"]),
                 *(format_stat(method["chain"][c]) for c in columns),
                 *(format_stat(method["pipeline"][c]) for c in columns)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


__all__ = [
    "AGREEMENT_COLUMNS",
    "FLOOR_SOURCES",
    "SCORE_COLUMNS",
    "EndToEndConfig",
    "MethodSpec",
    "SceneObservations",
    "agreement",
    "camera_pose",
    "chain_observation",
    "csv_columns",
    "format_stat",
    "method_columns",
    "observe_rendering",
    "pipeline_observations",
    "reason_kind",
    "render_markdown",
    "run_end_to_end",
]
