"""Run a sample source over a data set and write the evaluation outputs.

``OUT/`` receives:

- ``run.json``: the settings of the run (a rerun with other settings is refused);
- ``parts/part_<start>.json``: per-batch records, written atomically — a rerun skips
  finished batches, so a killed evaluation resumes where it stopped;
- ``per_observation.csv``, ``summary.json``, ``tables.md``: the results;
- ``gallery/<obs_id>.npz``: the K samples of the first ``gallery`` scored observations
  (predictions format), for the report's qualitative figures.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.scoring import ATTRIBUTE_COLUMNS, METRIC_COLUMNS, score_batch
from flatlands.evaluation.sources import MethodSamples, PredictionSamples
from flatlands.evaluation.tables import render_tables, summarize
from flatlands.files import (
    atomic_write_json,
    atomic_write_text,
    csv_text,
    nan_to_none,
    none_to_nan,
)
from flatlands.io.data import open_observations
from flatlands.io.release import DEFAULT_OOD_SOURCES
from flatlands.predictions import write_prediction

RUN_FILE = "run.json"
SUMMARY_FILE = "summary.json"
CSV_FILE = "per_observation.csv"
TABLES_FILE = "tables.md"
GALLERY_DIR = "gallery"
GALLERY_SIZE = 8
"""Observations whose samples ``evaluate`` keeps (the first of the scored subset)."""

SampleSource = MethodSamples | PredictionSamples


def load_summary(out: str | Path) -> dict[str, Any]:
    """Read ``OUT/summary.json`` (missing values come back as NaN)."""
    path = Path(out) / SUMMARY_FILE
    if not path.exists():
        raise FlatLandsDataError(
            path, "no summary.json: not a finished `flatlands evaluate` output"
        )
    try:
        return none_to_nan(json.loads(path.read_text()))
    except json.JSONDecodeError as error:
        raise FlatLandsDataError(path, f"broken JSON: {error}") from error


def _check_run(out: Path, settings: dict[str, Any], overwrite: bool) -> None:
    """Refuse to resume into ``out`` when an earlier run there used other settings."""
    path = out / RUN_FILE
    if path.exists() and not overwrite:
        previous = json.loads(path.read_text())
        if previous != settings:
            changed = sorted(k for k in settings.keys() | previous.keys()
                             if settings.get(k) != previous.get(k))
            raise FlatLandsDataError(
                path, f"written by a run with other settings ({', '.join(changed)}); "
                "use another --out or --overwrite",
            )
    if overwrite and (out / "parts").is_dir():
        for part in (out / "parts").glob("part_*.json"):
            part.unlink()
    atomic_write_json(path, settings)


def _csv_text(records: Sequence[dict[str, Any]], samples: int) -> str:
    columns = [*ATTRIBUTE_COLUMNS, *METRIC_COLUMNS, *[f"best_of_{k + 1}" for k in range(samples)]]
    rows = ({**record, **{f"best_of_{k + 1}": v for k, v in enumerate(record["best_of_k"])}}
            for record in records)
    return csv_text(columns, rows)


def subset_indices(total: int, limit: int | None, every: int) -> list[int]:
    """Positions scored: every ``every``-th of ``total``, then the first ``limit`` of those."""
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    if limit is not None and limit < 0:
        raise ValueError(f"limit must be >= 0, got {limit}")
    return list(range(0, total, every))[:limit]


def evaluate(
    data: str | Path,
    source: SampleSource,
    out: str | Path,
    *,
    split: str | None = "test",
    batch_size: int = 16,
    limit: int | None = None,
    every: int = 1,
    ood_sources: Sequence[str] = DEFAULT_OOD_SOURCES,
    skip_invalid: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    gallery: int = GALLERY_SIZE,
) -> dict[str, Any]:
    """Score ``source`` on the observations of ``data`` and write ``OUT`` (see module doc).

    Args:
        data: release folder, release zip or packed store.
        source: a method (:class:`MethodSamples`) or a predictions folder.
        out: output folder (created).
        split: which split to score (``None``: every observation).
        batch_size: observations per batch (also the resumption unit).
        limit: score only the first ``limit`` observations (of the ``every`` subset).
        every: score every ``every``-th observation (an evenly spread subset; 1 = all).
        ood_sources: source names marked out-of-distribution.
        skip_invalid: skip (and count) invalid observations instead of stopping.
        overwrite: discard an earlier run in ``out`` instead of resuming it.
        gallery: keep the samples of the first ``gallery`` scored observations in
            ``OUT/gallery`` (they do not change the scores, so not part of ``run.json``).

    Returns:
        The summary dict (also written to ``OUT/summary.json``).
    """
    out = Path(out)
    observations = open_observations(
        data, split=split, ood_sources=tuple(ood_sources), skip_invalid=skip_invalid
    )
    indices = subset_indices(len(observations), limit, every)
    count = len(indices)
    if count == 0:
        raise FlatLandsDataError(data, f"no observations to evaluate (split {split!r})")
    settings = {"data": str(Path(data).resolve()), "split": split, "limit": limit,
                "batch_size": batch_size, "ood_sources": list(ood_sources),
                "skip_invalid": skip_invalid, **source.describe()}
    if every != 1:  # recorded only when used, so earlier run.json files still match
        settings["every"] = every
    out.mkdir(parents=True, exist_ok=True)
    _check_run(out, settings, overwrite)

    records: list[dict[str, Any]] = []
    skipped: list[str] = []
    starts = range(0, count, batch_size)
    bar = tqdm(total=count, desc=f"evaluate {source.label}", unit="obs", disable=not progress)
    for start in starts:
        part = out / "parts" / f"part_{start:09d}.json"
        if part.exists():
            saved = json.loads(part.read_text())
            batch_records, batch_skipped = saved["records"], saved["skipped"]
        else:
            batch, batch_skipped = [], []
            for index in indices[start:start + batch_size]:
                try:
                    batch.append(observations[index])
                except FlatLandsDataError as error:
                    if not skip_invalid:
                        raise
                    batch_skipped.append(str(error))
            samples = source(batch) if batch else None
            batch_records = score_batch(batch, samples) if batch else []
            for i, obs in enumerate(batch):
                if start + i < gallery:  # skipped invalid ones only shift the gallery
                    write_prediction(out / GALLERY_DIR, obs.obs_id, samples[i])
            atomic_write_json(part, nan_to_none(
                {"records": batch_records, "skipped": batch_skipped}))
        records.extend(none_to_nan(batch_records))
        skipped.extend(batch_skipped)
        bar.update(min(start + batch_size, count) - start)
    bar.close()
    if not records:
        raise FlatLandsDataError(data, "every observation was invalid; nothing scored")

    samples = len(records[0]["best_of_k"])
    summary = summarize(records, source.label, samples)
    summary["skipped_invalid"] = len(skipped)
    summary["settings"] = settings
    atomic_write_text(out / CSV_FILE, _csv_text(records, samples))
    atomic_write_json(out / SUMMARY_FILE, nan_to_none(summary))
    atomic_write_text(out / TABLES_FILE, render_tables([summary]))
    return summary


def compare(outputs: Sequence[str | Path], out: str | Path | None = None) -> str:
    """One comparison document (rows = methods) from several ``evaluate`` outputs.

    Writes ``OUT/tables.md`` and ``OUT/summary.json`` (a list) when ``out`` is given and
    returns the Markdown.
    """
    summaries = [load_summary(path) for path in outputs]
    text = render_tables(summaries)
    if out is not None:
        out = Path(out)
        atomic_write_text(out / TABLES_FILE, text)
        atomic_write_json(out / SUMMARY_FILE, nan_to_none(summaries))
    return text
