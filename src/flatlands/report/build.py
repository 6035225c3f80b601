"""Assemble the benchmark report: ``REPORT/report.md``, ``REPORT/report.html`` (figures
inlined, one self-contained file), ``REPORT/figures/*.png`` and ``REPORT/report.json``.

The tables are the paper's (:func:`flatlands.evaluation.tables.table_sections`) computed from
the per-observation CSVs; sweeps and multi-solution studies add their own sections. The report
is written into a staging folder and moved into place at the end, so a failed run leaves no
half-written report.
"""

from __future__ import annotations

import base64
import re
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flatlands import metrics
from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.multi_solution import load_case, load_samples, load_study, render_study
from flatlands.evaluation.sweep import render_sweep
from flatlands.evaluation.tables import observation_counts, table_sections
from flatlands.evaluation.trajectory_tables import means_table
from flatlands.files import (
    atomic_write_json,
    atomic_write_text,
    check_replaceable,
    folder_writer,
    nan_to_none,
)
from flatlands.io.data import open_observations
from flatlands.io.release import DEFAULT_OOD_SOURCES
from flatlands.observation import Observation
from flatlands.report import figures
from flatlands.report.config import FIGURES_DIR, HTML_FILE, JSON_FILE, MARKDOWN_FILE, ReportConfig
from flatlands.report.results import Discovered, EvaluationResult, discover


class _Page:
    """The Markdown page under construction, with the figures it references."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.lines: list[str] = []
        self.figures: list[str] = []

    def add(self, *lines: str) -> None:
        self.lines.extend(lines)

    def section(self, title: str, text: str, level: int = 2) -> None:
        self.add(f"{'#' * level} {title}", "", text, "")

    def figure(self, path: Path, caption: str) -> None:
        relative = path.relative_to(self.root).as_posix()
        self.figures.append(relative)
        self.add(f"![{caption}]({relative})", "", f"*{caption}*", "")

    def text(self) -> str:
        return "\n".join(self.lines).rstrip() + "\n"


# --- maps for the figures ---------------------------------------------------------------------


class _MapSource:
    """Observations by id from the data sets the evaluations name (opened once each)."""

    def __init__(self, override: str | None) -> None:
        self.override = override
        self._opened: dict[tuple[str, str | None], tuple[Any, dict[str, int]]] = {}

    def get(self, result: EvaluationResult, obs_id: str) -> Observation | None:
        data = self.override or result.settings.get("data")
        if not data or not Path(data).exists():
            return None
        split = None if self.override else result.settings.get("split")
        key = (str(data), split)
        if key not in self._opened:
            observations = open_observations(data, split=split)
            index = {entry.obs_id: i for i, entry in enumerate(observations.entries)}
            self._opened[key] = (observations, index)
        observations, index = self._opened[key]
        position = index.get(obs_id)
        return None if position is None else observations[position]


def _load_samples(path: Path) -> np.ndarray:
    try:
        with np.load(path, allow_pickle=False) as archive:
            return np.asarray(archive["samples"], dtype=bool)
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as error:
        raise FlatLandsDataError(path, f"not a predictions file with 'samples' "
                                 f"({error or 'empty'})") from error


def _best_sample(samples: np.ndarray, observation: Observation) -> np.ndarray:
    """The oracle best-of-K sample (highest IoU on M_eval), as the paper's figures show."""
    if samples.shape[0] == 1:
        return samples[0]
    scores = metrics.per_sample_fidelity(samples[None], observation.floor[None],
                                         observation.eval_mask[None])["iou"][0]
    return samples[int(np.nanargmax(scores))]


def _gallery_ids(evaluations: Sequence[EvaluationResult], count: int) -> list[str]:
    """Ids kept by every evaluation, in the first one's scoring order."""
    shared = set.intersection(*(set(e.gallery) for e in evaluations))
    ordered = [r["obs_id"] for r in evaluations[0].records if r["obs_id"] in shared]
    return ordered[:count]


# --- the report -------------------------------------------------------------------------------


def _figures_of_evaluations(page: _Page, found: Discovered, config: ReportConfig,
                            notes: list[str]) -> dict[str, Path]:
    """Qualitative grid and sample strips (need the gallery samples and the data)."""
    evaluations = found.evaluations
    folder = page.root / FIGURES_DIR
    written: dict[str, Path] = {}
    if not all(e.gallery for e in evaluations):
        missing = ", ".join(e.label for e in evaluations if not e.gallery)
        notes.append(f"No gallery samples in the outputs of {missing} (evaluated before "
                     "`--gallery` existed, or with `--gallery 0`): no qualitative figures.")
        return written
    maps = _MapSource(config.data)
    ids = _gallery_ids(evaluations, max(config.gallery, config.strip_rows))
    observations = {obs_id: maps.get(evaluations[0], obs_id) for obs_id in ids}
    ids = [obs_id for obs_id in ids if observations[obs_id] is not None]
    if not ids:
        notes.append("The data the evaluations name cannot be opened (moved? pass --data): "
                     "no qualitative figures." if config.data is None else
                     f"The data set {config.data} (--data) holds none of the evaluations' "
                     "gallery observations: no qualitative figures.")
        return written
    rows = []
    for obs_id in ids[:config.gallery]:
        obs = observations[obs_id]
        outputs = {e.label: _best_sample(_load_samples(e.gallery[obs_id]), obs)
                   for e in evaluations}
        rows.append(figures.GalleryRow(obs_id=obs_id, observed_floor=obs.observed_floor,
                                       unobserved=obs.unobserved, floor=obs.floor,
                                       valid=obs.valid, outputs=outputs))
    written["qualitative"] = figures.qualitative_grid(
        folder / "qualitative.png", rows, [e.label for e in evaluations], dpi=config.dpi)
    for number, result in enumerate(e for e in evaluations if e.samples > 1):
        strip = [(obs_id, _load_samples(result.gallery[obs_id]),
                  observations[obs_id].unobserved, observations[obs_id].valid)
                 for obs_id in ids[:config.strip_rows]]
        written[f"samples:{result.label}"] = figures.sample_strip(
            folder / f"samples_{number:02d}.png", result.label, strip, dpi=config.dpi)
    return written


_RUN_KEYS = ("data", "split", "every", "limit", "batch_size", "ood_sources", "skip_invalid",
             "method", "checkpoint", "samples", "seed", "predictions", "scored")


def runs_table(evaluations: Sequence[EvaluationResult]) -> str:
    """What produced each row: checkpoint, K, seed, sampler settings (steps, guidance, NFE
    per sample) and the scored subset (with its OOD sources when they are not the default
    ScanNet++, e.g. declared by the release), from each ``run.json``."""
    lines = ["| Method | K | seed | checkpoint | settings | observations |",
             "|---|---|---|---|---|---|"]
    for result in evaluations:
        settings = result.settings
        extra = ", ".join(f"{key} {value}" for key, value in settings.items()
                          if key not in _RUN_KEYS) or "–"
        subset = f"{settings.get('split') or 'all'} split"
        if settings.get("every", 1) != 1:
            subset += f", every {settings['every']}th"
        if settings.get("limit") is not None:
            subset += f", first {settings['limit']}"
        ood = settings.get("ood_sources")
        if ood is not None and list(ood) != list(DEFAULT_OOD_SOURCES):
            subset += f", OOD {', '.join(ood) or 'none'}"
        checkpoint = settings.get("checkpoint") or settings.get("predictions")
        checkpoint = f"`{checkpoint}`" if checkpoint else "–"
        lines.append(f"| {result.label} | {result.samples} | {settings.get('seed', '–')} | "
                     f"{checkpoint} | {extra} | {subset} (N = {len(result.records)}) |")
    return "\n".join(lines)


def _mismatched_observations(evaluations: Sequence[EvaluationResult]) -> list[str]:
    """A note when the rows were not scored on the same observations (their means are then
    not comparable)."""
    reference = {r["obs_id"] for r in evaluations[0].records}
    differing = [e.label for e in evaluations[1:]
                 if {r["obs_id"] for r in e.records} != reference]
    if not differing:
        return []
    return [f"Rows scored on other observations than {evaluations[0].label}: "
            f"{', '.join(differing)}. Their means are not directly comparable."]


def _write_page(root: Path, found: Discovered, config: ReportConfig) -> dict[str, Any]:
    page = _Page(root)
    folder = root / FIGURES_DIR
    notes: list[str] = []
    page.add(f"# {config.title}", "")
    evaluations = found.evaluations
    summaries = [e.summary for e in evaluations]
    inputs = [*(str(e.folder) for e in evaluations), *(str(s.folder) for s in found.sweeps),
              *(str(s) for s in found.studies)]
    page.add("Built by `flatlands report` from:", "",
             *[f"- `{path}`" for path in inputs], "")
    if evaluations:
        page.add(observation_counts(summaries), "")
        notes.extend(_mismatched_observations(evaluations))
        page.section("Runs", runs_table(evaluations))
        records = evaluations[0].records
        page.section("Data", f"Properties of the {len(records)} observations scored for "
                     f"{evaluations[0].label}: floor prevalence of M_eval and difficulty "
                     "D = (1 - r_cond) / r_cond, ID and OOD.")
        page.figure(figures.data_histograms(folder / "data_histograms.png", records,
                                            dpi=config.dpi),
                    "Floor-prevalence and difficulty histograms.")
        made = _figures_of_evaluations(page, found, config, notes)
        sections = dict(table_sections(summaries))
        page.section("Fidelity", sections.pop("Fidelity"))
        if "qualitative" in made:
            page.figure(made["qualitative"], "Qualitative grid: F_obs, U, F* and each "
                        "method's completion (oracle best-of-K sample for K > 1); the triangle "
                        "is the camera.")
        page.figure(figures.reliability_curve(
            folder / "reliability.png", {e.label: e.records for e in evaluations},
            dpi=config.dpi), "UMR (best-of-K sample) against r_cond: reliability curve.")
        page.section("Stochastic calibration", sections.pop("Stochastic calibration"))
        for key, path in made.items():
            if key.startswith("samples:"):
                page.figure(path, f"{key.removeprefix('samples:')}: the K samples of "
                            "observations from the gallery and their per-cell variance on U.")
        for title in ("First-sample fidelity", "Per tier: fidelity",
                      "Per tier: stochastic calibration"):
            page.section(title, sections.pop(title))
        page.figure(figures.tier_proportions(folder / "tiers.png", records, dpi=config.dpi),
                    "Share of observations per benchmark tier, ID and OOD.")
        for title in ("Per source data set", "Hard subset", "K-sensitivity"):
            page.section(title, sections.pop(title))
        page.figure(figures.k_sensitivity(folder / "k_sensitivity.png", summaries,
                                          dpi=config.dpi),
                    "Best-of-k IoU against k.")
        page.section("Boundary variance", sections.pop("Boundary variance"))
        page.figure(figures.boundary_variance(folder / "boundary_variance.png", summaries,
                                              dpi=config.dpi),
                    "Mean per-cell variance near floor edges and in the interior of U.")
        for title in ("Free-space calibration", "Free-space curve"):
            if title in sections:
                page.section(title, sections.pop(title))
        if any(s.get("probability") for s in summaries):
            page.figure(figures.probability_calibration(
                folder / "probability_calibration.png", summaries, dpi=config.dpi),
                "P(floor) on M_eval: reliability diagram (left) and the free-space "
                "precision/recall curve of marking P >= t free (right).")
        for title, text in sections.items():  # anything added to the tables later
            page.section(title, text)
    for number, sweep in enumerate(found.sweeps):
        name = "Guidance sweep" if sweep.parameter == "guidance" else "Steps sweep"
        table = render_sweep(sweep.rows, sweep.parameter).split("\n", 2)[2]
        page.section(f"{name}: {sweep.label}", table)
        page.figure(figures.guidance_curve(
            folder / f"sweep_{number:02d}.png",
            [{"value": row["value"], "stochastic": row["summary"]["stochastic"]}
             for row in sweep.rows], parameter=sweep.parameter, label=sweep.label,
            dpi=config.dpi),
            f"{sweep.label}: IoU_b, MES and Var against the {sweep.parameter} value.")
    for number, study_folder in enumerate(found.studies):
        study = load_study(study_folder)
        page.section("Multi-solution study", render_study(study).split("\n", 1)[1].strip())
        case_name = study["cases"][0]["name"]
        case = load_case(study_folder, case_name)
        samples = {entry["method"]: load_samples(study_folder, entry["method"], case_name)
                   for entry in study["methods"]}
        page.figure(figures.multi_solution_panel(
            folder / f"multi_solution_{number:02d}.png", case.observed_floor, case.unobserved,
            case.valid, case.solutions, samples, dpi=config.dpi),
            f"{case_name}: the shared F_obs, the solutions and each method's samples, with "
            "their per-cell variance.")
    for number, study in enumerate(found.trajectories):
        page.section("Fusion along trajectories", trajectory_table(study))
        page.figure(figures.trajectory_curves(folder / f"trajectories_{number:02d}.png",
                                              study["methods"], dpi=config.dpi),
                    "Map IoU near the path against frames fused, mean over scenes: the "
                    "observed map alone (dashed) and completed by each method.")
    if notes:
        page.section("Notes", "\n".join(f"- {note}" for note in notes))
    atomic_write_text(root / MARKDOWN_FILE, page.text())
    atomic_write_text(root / HTML_FILE, to_html(page.text(), root, config.title))
    manifest = {"title": config.title, "inputs": inputs, "figures": page.figures,
                "notes": notes, "methods": [e.label for e in evaluations],
                "summaries": summaries}
    atomic_write_json(root / JSON_FILE, nan_to_none(manifest))
    return manifest


def trajectory_table(study: dict[str, Any]) -> str:
    """The trajectory study's settings and method means as Markdown (from
    ``trajectory_study.json``; the table is the study's own, :func:`means_table`)."""
    config = study["config"]
    return (f"{config['scenes']} procedural scenes (seed {config['seed']}), {config['frames']} "
            f"frames each, odometry noise {config['odometry_noise_m']} m / "
            f"{config['odometry_noise_deg']} deg per step.\n\n{means_table(study)}")


def to_html(markdown_text: str, root: Path, title: str) -> str:
    """The Markdown page as one self-contained HTML file (PNG figures as data URIs)."""
    import markdown

    body = markdown.markdown(markdown_text, extensions=["tables"], output_format="html")

    def inline(match: re.Match[str]) -> str:
        path = root / match.group(2)
        if not path.is_file():
            return match.group(0)
        encoded = base64.b64encode(path.read_bytes()).decode("ascii")
        return f'{match.group(1)}"data:image/png;base64,{encoded}"'

    body = re.sub(r'(<img[^>]*?src=)"([^"]+\.png)"', inline, body)
    style = ("body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse;margin:1em 0;font-size:0.85em}"
             "th,td{border:1px solid #bbb;padding:0.25em 0.5em;text-align:right}"
             "th:first-child,td:first-child{text-align:left}img{max-width:100%}")
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{title}</title>"
            f"<style>{style}</style></head><body>\n{body}\n</body></html>\n")


def build_report(inputs: Sequence[str | Path], out: str | Path,
                 config: ReportConfig | None = None) -> dict[str, Any]:
    """Build the report of ``inputs`` (evaluate outputs, sweeps, studies, or folders holding
    them) into ``out`` (replaced as a whole at the end; a folder holding anything but an
    earlier report is refused, :func:`flatlands.files.check_replaceable`).

    Returns:
        the manifest written to ``OUT/report.json``.
    """
    config = config or ReportConfig()
    check_replaceable(out, JSON_FILE, "flatlands report")
    if config.data is not None and not Path(config.data).exists():
        raise FlatLandsDataError(config.data, "--data not found (the data set of the "
                                 "figures' maps)")
    found = discover(list(inputs))
    if not (found.evaluations or found.sweeps or found.studies or found.trajectories):
        raise FlatLandsDataError(", ".join(map(str, inputs)), "nothing to report")
    with folder_writer(out) as staging:
        (staging / FIGURES_DIR).mkdir()
        manifest = _write_page(staging, found, config)
    return manifest
