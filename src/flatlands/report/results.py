"""Read what ``flatlands evaluate`` (and its sweeps) and ``flatlands multisolution`` wrote.

A report input is any folder; :func:`discover` sorts what it finds:

- an evaluation output (``per_observation.csv`` + ``summary.json`` + ``run.json``): one method row;
- a sweep folder (``sweep.json``, with one evaluation output per value): one sweep table;
- a multi-solution study (``multi_solution.json``): the study table and figure;
- a fusion study along trajectories (``trajectory_study.json``, ``flatlands e2e
  --trajectory``): its table and the IoU-against-frames curves;
- any other folder: its subfolders are searched (so a ``flatlands benchmark`` output works);
  the evaluations found under one folder come in the paper's row order (the registry's).

The tables are recomputed from the per-observation CSV (not copied from ``summary.json``), so
the report shows exactly what the CSV holds.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.calibration import HISTOGRAM_KEYS, PROBABILITY_EDGES
from flatlands.evaluation.runner import CSV_FILE, GALLERY_DIR, RUN_FILE, SUMMARY_FILE
from flatlands.evaluation.scoring import (
    ATTRIBUTE_COLUMNS,
    CALIBRATION_COLUMNS,
    METRIC_COLUMNS,
    PATH_COLUMNS,
)
from flatlands.evaluation.sweep import SWEEP_JSON
from flatlands.evaluation.tables import summarize
from flatlands.methods import method_classes

STUDY_FILE = "multi_solution.json"
TRAJECTORY_STUDY_FILE = "trajectory_study.json"
"""What ``flatlands e2e --trajectory`` writes (read here; written by the workflow)."""

_TEXT_COLUMNS = ("obs_id", "split", "source", "tier")
_INT_COLUMNS = ("ood", "hard")


@dataclass
class EvaluationResult:
    """One finished ``flatlands evaluate`` output.

    Attributes:
        folder: the output folder.
        label: the row label (the method as ``evaluate`` named it).
        samples: K.
        settings: ``run.json`` (data, split, method, checkpoint, seed, sampler settings).
        records: per-observation dicts parsed from ``per_observation.csv`` (``best_of_k`` a
            list of K floats; empty cells are NaN).
        summary: every table's statistics recomputed from ``records``.
        gallery: obs_id -> ``.npz`` of the samples kept for the figures.
    """

    folder: Path
    label: str
    samples: int
    settings: dict[str, Any]
    records: list[dict[str, Any]]
    summary: dict[str, Any]
    gallery: dict[str, Path] = field(default_factory=dict)

    @property
    def method(self) -> str:
        """The registered method name (``settings["method"]``), else the label."""
        return str(self.settings.get("method") or self.label)


@dataclass
class SweepResult:
    """A guidance-scale or step-count sweep (``flatlands evaluate --guidance a b c``).

    Attributes:
        folder: the sweep folder; parameter: ``guidance`` or ``steps``;
        rows: per value ``{"value", "nfe", "settings", "summary", "folder"}``, the summary
            recomputed from that value's CSV.
    """

    folder: Path
    parameter: str
    rows: list[dict[str, Any]]

    @property
    def label(self) -> str:
        return str(self.rows[0]["summary"]["method"]).split(" [")[0] if self.rows else "?"


@dataclass
class Discovered:
    """Everything found under the report inputs, in input order."""

    evaluations: list[EvaluationResult] = field(default_factory=list)
    sweeps: list[SweepResult] = field(default_factory=list)
    studies: list[Path] = field(default_factory=list)
    trajectories: list[dict[str, Any]] = field(default_factory=list)


def _float(value: str) -> float:
    return float(value) if value != "" else math.nan


def parse_record(row: dict[str, str], where: Path) -> dict[str, Any]:
    """One CSV row -> a record with the types ``score_batch`` gives."""
    short = [column for column, value in row.items() if value is None]
    if short or None in row:  # csv.DictReader: None for a short row's cells, or extra ones
        raise FlatLandsDataError(where, f"row of {row.get('obs_id', '?')} has "
                                 f"{'fewer' if short else 'more'} cells than the header")
    try:
        record: dict[str, Any] = {}
        for column in ATTRIBUTE_COLUMNS:
            value = row[column]
            if column in _TEXT_COLUMNS:
                record[column] = value
            elif column in _INT_COLUMNS:
                record[column] = int(value)
            else:
                record[column] = _float(value)
        for column in METRIC_COLUMNS:
            record[column] = _float(row[column])
        curve = sorted((int(name.removeprefix("best_of_")), value) for name, value in row.items()
                       if name.startswith("best_of_"))
        record["best_of_k"] = [_float(value) for _, value in curve]
        for column in CALIBRATION_COLUMNS:  # absent in evaluations older than issue 16
            if column in row:
                record[column] = _float(row[column])
        for column in PATH_COLUMNS:  # only with evaluate --paths (*_free: since issue 16)
            if column in row:
                record[column] = _float(row[column])
        if "pbin00_cells" in row:
            record["pbin"] = {key: [_float(row[f"pbin{i:02d}_{key}"])
                                    for i in range(len(PROBABILITY_EDGES))]
                              for key in HISTOGRAM_KEYS}
    except KeyError as error:
        raise FlatLandsDataError(where, f"missing column {error.args[0]!r}") from error
    except ValueError as error:
        raise FlatLandsDataError(
            where, f"bad value in row of {row.get('obs_id', '?')}: {error}") from error
    if not record["best_of_k"]:
        raise FlatLandsDataError(where, "no best_of_<k> columns")
    return record


def read_records(path: str | Path) -> list[dict[str, Any]]:
    """Parse a ``per_observation.csv``."""
    path = Path(path)
    if not path.is_file():
        raise FlatLandsDataError(path, "no per_observation.csv: not a finished evaluate output")
    with path.open(newline="") as stream:
        records = [parse_record(row, path) for row in csv.DictReader(stream)]
    if not records:
        raise FlatLandsDataError(path, "no observation rows")
    return records


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as error:
        raise FlatLandsDataError(path, f"cannot read JSON: {error}") from error


def load_evaluation(folder: str | Path) -> EvaluationResult:
    """Read one evaluate output folder (tables recomputed from its CSV)."""
    folder = Path(folder)
    records = read_records(folder / CSV_FILE)
    saved = _read_json(folder / SUMMARY_FILE) if (folder / SUMMARY_FILE).is_file() else {}
    settings = _read_json(folder / RUN_FILE) if (folder / RUN_FILE).is_file() else {}
    label = str(saved.get("method") or settings.get("method") or folder.name)
    samples = len(records[0]["best_of_k"])
    if any(len(r["best_of_k"]) != samples for r in records):
        raise FlatLandsDataError(folder / CSV_FILE, "rows disagree on K")
    gallery_dir = folder / GALLERY_DIR
    gallery = ({path.stem: path for path in sorted(gallery_dir.glob("*.npz"))}
               if gallery_dir.is_dir() else {})
    return EvaluationResult(folder=folder, label=label, samples=samples, settings=settings,
                            records=records, summary=summarize(records, label, samples),
                            gallery=gallery)


def load_sweep(folder: str | Path) -> SweepResult:
    """Read a sweep folder: ``sweep.json`` and each value's evaluate output."""
    folder = Path(folder)
    saved = _read_json(folder / SWEEP_JSON)
    rows = []
    for row in saved.get("rows", []):
        value_folder = Path(row["folder"])
        if not value_folder.is_dir():  # the sweep folder was moved: look beside sweep.json
            value_folder = folder / value_folder.name
        result = load_evaluation(value_folder)
        rows.append({"value": row["value"], "nfe": row.get("nfe"),
                     "settings": row.get("settings", {}), "summary": result.summary,
                     "folder": value_folder})
    if not rows:
        raise FlatLandsDataError(folder / SWEEP_JSON, "no sweep rows")
    return SweepResult(folder=folder, parameter=str(saved["parameter"]), rows=rows)


def _is_evaluation(folder: Path) -> bool:
    return (folder / CSV_FILE).is_file() and (folder / SUMMARY_FILE).is_file()


def _row_order(result: EvaluationResult) -> tuple[int, str]:
    names = list(method_classes())
    rank = names.index(result.method) if result.method in names else len(names)
    return rank, result.label


def discover(inputs: list[str | Path], max_depth: int = 3) -> Discovered:
    """Sort the report inputs (see module doc). Raises when an input is missing or holds
    nothing a report can use."""
    found = Discovered()

    def visit(folder: Path, depth: int) -> bool:
        if (folder / SWEEP_JSON).is_file():
            found.sweeps.append(load_sweep(folder))
            return True
        if (folder / STUDY_FILE).is_file():
            found.studies.append(folder)
            return True
        if (folder / TRAJECTORY_STUDY_FILE).is_file():
            found.trajectories.append(_read_json(folder / TRAJECTORY_STUDY_FILE))
            return True
        if _is_evaluation(folder):
            found.evaluations.append(load_evaluation(folder))
            return True
        if depth >= max_depth:
            return False
        start = len(found.evaluations)
        hits = [visit(child, depth + 1) for child in sorted(folder.iterdir()) if child.is_dir()]
        # the runs of one folder in the paper's row order (the registry's), then by label
        found.evaluations[start:] = sorted(found.evaluations[start:], key=_row_order)
        return any(hits)

    for item in inputs:
        path = Path(item)
        if not path.is_dir():
            raise FlatLandsDataError(path, "no such results folder")
        if not visit(path, 0):
            raise FlatLandsDataError(
                path, "holds no evaluate output (per_observation.csv + summary.json), sweep "
                "(sweep.json), multi-solution study (multi_solution.json) or trajectory "
                "study (trajectory_study.json)")
    return found
