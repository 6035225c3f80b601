"""``flatlands benchmark``: evaluate every listed method, optionally sweep the samplers'
guidance and run the multi-solution study, then build the report. Every stage resumes.

``OUT/`` receives ``benchmark.json`` (the plan), ``evaluate/<folder>/`` (one ``flatlands
evaluate`` output per method, :attr:`PlannedMethod.folder_name`), ``sweeps/<folder>/``
(guidance sweeps), ``multi_solution/``
and ``report/``. A rerun with the same command skips finished work: evaluations resume batch
by batch, sweeps value by value, the study method by method.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.multi_solution import (
    ACROSS_MAX_UNOBSERVED,
    build_case,
    select_groups,
)
from flatlands.evaluation.runner import evaluate
from flatlands.evaluation.sources import method_source
from flatlands.files import atomic_write_json, read_json
from flatlands.io.data import open_observations
from flatlands.io.release import DEFAULT_OOD_SOURCES
from flatlands.methods import create_method, method_classes
from flatlands.methods.registry import shipped_checkpoint
from flatlands.report.config import ReportConfig
from flatlands.workflows.end_to_end import MethodSpec
from flatlands.workflows.multi_solution import run_study
from flatlands.workflows.sweep import sweep
from flatlands.zoo import folder_or_shipped

PLAN_FILE = "benchmark.json"


@dataclass(frozen=True)
class BenchmarkConfig:
    """Everything that determines a benchmark's outputs.

    Attributes:
        data: release folder, zip or packed store.
        methods: the methods (``NAME`` or ``NAME=CHECKPOINT``).
        checkpoints: folder of training runs; a method that needs a checkpoint and names
            none uses ``checkpoints/<name>`` (with no folder: the shipped model for the
            conditioning).
        samples: K for stochastic methods (deterministic ones are scored with K = 1).
        seed: run seed.
        split, every, limit, batch_size, ood_sources: the evaluated observations (as
            ``flatlands evaluate``; ``ood_sources`` None: those the data declares, and
            ``ScanNet++`` unless the data says otherwise).
        guidance: guidance scales to sweep for every method with a sampler (empty: none).
        steps: sampler steps of every method with a sampler (None: each method's default).
        conditioning: what the methods are told is unobserved in the evaluations and
            sweeps (``paper`` or ``open``; the multi-solution study keeps its own evidence).
        multi_solution_groups: multi-solution cases to build (0: no study);
            ``multi_solution_size`` observations each, from ``multi_solution_split``; views of
            one scene, or with ``multi_solution_across_scenes`` structurally similar views
            of different scenes (``select_groups(scope="all")``).
    """

    data: str
    methods: tuple[str, ...]
    checkpoints: str | None = None
    samples: int = 4
    seed: int = 0
    split: str | None = "test"
    every: int = 1
    limit: int | None = None
    batch_size: int = 16
    ood_sources: tuple[str, ...] | None = None
    guidance: tuple[float, ...] = ()
    steps: int | None = None
    conditioning: str = "paper"
    multi_solution_groups: int = 0
    multi_solution_size: int = 5
    multi_solution_split: str | None = "test"
    multi_solution_across_scenes: bool = False
    report: ReportConfig = field(default_factory=ReportConfig)


@dataclass(frozen=True)
class PlannedMethod:
    """One method of the benchmark with its checkpoint and K."""

    name: str
    checkpoint: str | None
    samples: int

    @property
    def folder_name(self) -> str:
        """Output folder name: the method, plus the checkpoint's name when it is not the
        method's own (two runs of one method stay apart)."""
        if self.checkpoint is None or Path(self.checkpoint).name == self.name:
            return self.name
        return f"{self.name}-{Path(self.checkpoint).name}"


def plan_methods(config: BenchmarkConfig) -> list[PlannedMethod]:
    """Resolve names, checkpoints and K; raise ``FlatLandsDataError`` on an unknown method
    or a missing checkpoint folder before anything runs."""
    classes = method_classes()
    planned = []
    for text in config.methods:
        try:
            spec = MethodSpec.parse(text)
        except ValueError as error:
            raise FlatLandsDataError(text, str(error)) from error
        cls = classes.get(spec.name)
        if cls is None:
            raise FlatLandsDataError(spec.name, f"unknown method; known: {', '.join(classes)}")
        checkpoint = spec.checkpoint
        if not cls.needs_checkpoint and checkpoint is not None:
            raise FlatLandsDataError(text, f"method {spec.name!r} takes no checkpoint")
        if cls.needs_checkpoint and checkpoint is None:
            if config.checkpoints is not None:
                checkpoint = str(Path(config.checkpoints) / spec.name)
            else:  # the shipped model for the conditioning
                try:
                    checkpoint = str(shipped_checkpoint(spec.name, config.conditioning))
                except ValueError as error:
                    raise FlatLandsDataError(spec.name, f"{error}; or give NAME=FOLDER or "
                                             "--checkpoints RUNS (uses RUNS/NAME)") from error
        if checkpoint is not None and not Path(folder_or_shipped(checkpoint)).exists():
            raise FlatLandsDataError(checkpoint, f"no checkpoint folder for {spec.name}")
        planned.append(PlannedMethod(spec.name, checkpoint,
                                     config.samples if cls.stochastic else 1))
    names = [m.folder_name for m in planned]
    if len(set(names)) != len(names):
        raise FlatLandsDataError(", ".join(config.methods), "a method is listed twice")
    if config.guidance and not any("guidance" in classes[m.name].sampler_options
                                   for m in planned):
        raise FlatLandsDataError("--guidance", "sweeps the samplers' guidance, and none of "
                                 f"{', '.join(config.methods)} has a sampler")
    return planned


def _sampler_steps(method: PlannedMethod, config: BenchmarkConfig) -> dict[str, int]:
    """``{"steps": N}`` for a method with a sampler when the benchmark sets steps."""
    if config.steps is None or "steps" not in method_classes()[method.name].sampler_options:
        return {}
    return {"steps": config.steps}


def _check_plan(out: Path, plan: dict[str, Any]) -> None:
    path = out / PLAN_FILE
    plan = json.loads(json.dumps(plan))  # tuples -> lists, as read back
    if path.exists():
        previous = read_json(path, "remove it or use another --out")
        previous.setdefault("conditioning", "paper")  # written before the option existed
        changed = sorted(key for key in plan.keys() | previous.keys()
                         if key != "report" and plan.get(key) != previous.get(key))
        if changed:
            raise FlatLandsDataError(
                path, f"written by a benchmark with other settings ({', '.join(changed)}); "
                "use another --out")
    atomic_write_json(path, plan)


def run_benchmark(config: BenchmarkConfig, out: str | Path, *,
                  progress: bool = True) -> dict[str, Any]:
    """Run (or resume) the benchmark into ``out``; returns the report manifest.

    The methods and the data are checked before anything is written; a run that fails
    before any result exists leaves no ``benchmark.json`` behind (so a corrected retry
    into the same ``out`` is not refused as "other settings").
    """
    out = Path(out)
    planned = plan_methods(config)
    open_observations(config.data, split=config.split, ood_sources=config.ood_sources)
    created = not out.exists()
    fresh = not (out / PLAN_FILE).exists()
    out.mkdir(parents=True, exist_ok=True)
    plan = {**asdict(config), "methods": [asdict(m) for m in planned]}
    plan["report"] = asdict(config.report)
    if config.ood_sources is None:  # recorded as before, so earlier benchmark folders resume
        plan["ood_sources"] = list(DEFAULT_OOD_SOURCES)
    _check_plan(out, plan)
    try:
        return _run_planned(config, planned, out, progress)
    except BaseException:
        if fresh and not _holds_results(out):
            (out / PLAN_FILE).unlink(missing_ok=True)
            if created:
                shutil.rmtree(out, ignore_errors=True)
        raise


def _holds_results(out: Path) -> bool:
    """Whether ``out`` holds any file besides the plan (a finished or resumable part)."""
    return any(path.is_file() and path != out / PLAN_FILE for path in out.rglob("*"))


def _run_planned(config: BenchmarkConfig, planned: Sequence[PlannedMethod], out: Path,
                 progress: bool) -> dict[str, Any]:
    options = dict(split=config.split, every=config.every, limit=config.limit,
                   batch_size=config.batch_size, ood_sources=config.ood_sources,
                   progress=progress)
    for method in planned:
        source = method_source(method.name, method.checkpoint, method.samples, config.seed,
                               config.conditioning, **_sampler_steps(method, config))
        evaluate(config.data, source, out / "evaluate" / method.folder_name, **options)
    if config.guidance:
        for method in planned:
            if "guidance" not in method_classes()[method.name].sampler_options:
                continue
            sweep(config.data, method.name, method.checkpoint, "guidance", config.guidance,
                  out / "sweeps" / method.folder_name, samples=config.samples,
                  seed=config.seed, fixed=_sampler_steps(method, config),
                  conditioning=config.conditioning, **options)
    if config.multi_solution_groups > 0:
        _multi_solution(config, planned, out / "multi_solution", progress)
    from flatlands.report.build import build_report  # matplotlib: the report extra

    inputs = [out / name for name in ("evaluate", "sweeps", "multi_solution")
              if (out / name).is_dir()]
    return build_report(inputs, out / "report", config.report)


def _multi_solution(config: BenchmarkConfig, planned: Sequence[PlannedMethod], out: Path,
                    progress: bool) -> None:
    observations = open_observations(config.data, split=config.multi_solution_split,
                                     ood_sources=config.ood_sources)
    scope = {"scope": "all", "max_unobserved": ACROSS_MAX_UNOBSERVED} if (
        config.multi_solution_across_scenes) else {}
    groups = select_groups(list(observations), size=config.multi_solution_size,
                           groups=config.multi_solution_groups, **scope)
    if not groups:
        raise FlatLandsDataError(config.data, "no group of observations of one scene "
                                 "qualifies for the multi-solution study")
    index = {entry.obs_id: i for i, entry in enumerate(observations.entries)}
    cases = [build_case([observations[index[obs_id]] for obs_id in group], f"case_{n:03d}")
             for n, group in enumerate(groups)]
    methods = [(m.folder_name, create_method(m.name, m.checkpoint, **_sampler_steps(m, config)))
               for m in planned]
    run_study(cases, methods, out, samples=config.samples, seed=config.seed, progress=progress)
