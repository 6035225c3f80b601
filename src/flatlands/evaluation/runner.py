"""Run a sample source over a data set and write the evaluation outputs.

``OUT/`` receives:

- ``run.json``: the settings of the run (a rerun with other settings is refused);
- ``parts/part_<start>.json``: per-batch records, written atomically — a rerun skips
  finished batches, so a killed evaluation resumes where it stopped (and removes the
  temporary files the kill left);
- ``per_observation.csv``, ``summary.json``, ``tables.md``: the results;
- ``gallery/<obs_id>.npz``: the K samples of the first ``gallery`` scored observations
  (predictions format), for the report's qualitative figures.

A run that fails with an exception into an ``OUT`` that held no earlier run (no
``run.json``) removes what it wrote (``OUT`` itself when it created it), so that a retry
with other settings is not refused; an earlier run's files are never removed.
"""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.calibration import HISTOGRAM_KEYS, histogram_columns
from flatlands.evaluation.scoring import (
    ATTRIBUTE_COLUMNS,
    CALIBRATION_COLUMNS,
    FREE_THRESHOLD,
    METRIC_COLUMNS,
    PATH_COLUMNS,
    score_batch,
)
from flatlands.evaluation.sources import MethodSamples, PredictionSamples, resolved_checkpoint
from flatlands.evaluation.tables import render_tables, summarize
from flatlands.files import (
    atomic_write_json,
    atomic_write_text,
    check_replaceable,
    csv_text,
    nan_to_none,
    none_to_nan,
    read_json,
    remove_temporary_files,
)
from flatlands.io.data import ReleaseObservations, open_observations
from flatlands.io.store import PackedStore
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


def scored_fingerprint(observations: Any, indices: Sequence[int]) -> str:
    """The first 16 hex digits of the SHA-256 of the scored observations' ids, in order: a
    data set replaced under the same path (``flatlands pack`` again) is not resumed as if
    it were the one scored before."""
    ids = "\n".join(observations.entries[index].obs_id for index in indices)
    return hashlib.sha256(ids.encode("utf-8")).hexdigest()[:16]


def _check_run(out: Path, settings: dict[str, Any], overwrite: bool) -> None:
    """Refuse to resume into ``out`` when an earlier run there used other settings."""
    path = out / RUN_FILE
    if path.exists() and not overwrite:
        try:
            previous = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise FlatLandsDataError(path, f"not readable JSON ({error}): remove the file or "
                                     "use --overwrite") from error
        if isinstance(previous, dict):  # written before the fingerprint: taken on trust
            previous.setdefault("scored", settings.get("scored"))
        if isinstance(previous, dict) and "checkpoint" in previous:
            # earlier runs recorded the folder as typed: resolve it as this run does
            previous["checkpoint"] = resolved_checkpoint(previous["checkpoint"])
        if previous != settings:
            changed = sorted(k for k in settings.keys() | previous.keys()
                             if settings.get(k) != previous.get(k))
            changed = [("scored observations (the data changed)" if key == "scored" else key)
                       for key in changed]
            raise FlatLandsDataError(
                path, f"written by a run with other settings ({', '.join(changed)}); "
                "use another --out or --overwrite",
            )
    if overwrite and (out / "parts").is_dir():
        for part in (out / "parts").glob("part_*.json"):
            part.unlink()
    atomic_write_json(path, settings)


def _csv_text(records: Sequence[dict[str, Any]], samples: int) -> str:
    paths = [c for c in PATH_COLUMNS if c in records[0]]  # *_free: not in older evaluations
    calibration = [c for c in CALIBRATION_COLUMNS if c in records[0]]
    histogram = histogram_columns() if "pbin" in records[0] else []
    columns = [*ATTRIBUTE_COLUMNS, *METRIC_COLUMNS, *calibration, *paths,
               *[f"best_of_{k + 1}" for k in range(samples)], *histogram]

    def row(record: dict[str, Any]) -> dict[str, Any]:
        flat = {f"best_of_{k + 1}": v for k, v in enumerate(record["best_of_k"])}
        if histogram:
            flat.update({f"pbin{i:02d}_{key}": v for key in HISTOGRAM_KEYS
                         for i, v in enumerate(record["pbin"][key])})
        return {**record, **flat}

    return csv_text(columns, (row(record) for record in records))


def subset_indices(total: int, limit: int | None, every: int) -> list[int]:
    """Positions scored: every ``every``-th of ``total``, then the first ``limit`` of those."""
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    if limit is not None and limit < 0:
        raise ValueError(f"limit must be >= 0, got {limit}")
    return list(range(0, total, every))[:limit]


def _nothing_to_evaluate(data: str | Path, split: str | None, skip_invalid: bool) -> str:
    """Why a run has no observations, with the splits the data does have (a small build
    can put every scene in train) and how to score them."""
    rule = f"no observations to evaluate (split {split!r})"
    if split is None:
        return rule
    entries = open_observations(data, split=None, skip_invalid=skip_invalid).entries
    counts = Counter(str(entry.split or "unsplit") for entry in entries)
    if not counts:
        return rule
    held = ", ".join(f"{counts[name]} in {name}" for name in sorted(counts))
    return f"{rule}; it has {held}: --split all scores every split"


def evaluate(
    data: str | Path,
    source: SampleSource,
    out: str | Path,
    *,
    split: str | None = "test",
    batch_size: int = 16,
    limit: int | None = None,
    every: int = 1,
    ood_sources: Sequence[str] | None = None,
    skip_invalid: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    gallery: int = GALLERY_SIZE,
    paths: int = 0,
    free_threshold: float = FREE_THRESHOLD,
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
        ood_sources: source names marked out-of-distribution, added to those the data
            declares (``flatlands build --ood-source``); None: the declared ones, and
            ``ScanNet++`` unless the data says otherwise (a store: those chosen at pack
            time; see :func:`~flatlands.io.release.resolve_ood_sources`). The sources used
            are recorded in ``run.json`` and the summary's settings.
        skip_invalid: skip (and count) invalid observations instead of stopping.
        overwrite: discard an earlier run in ``out`` instead of resuming it.
        gallery: keep the samples of the first ``gallery`` scored observations in
            ``OUT/gallery`` (they do not change the scores, so not part of ``run.json``).
        paths: path-feasibility goals per observation (0: not scored;
            :func:`~flatlands.evaluation.scoring.path_records`).
        free_threshold: the free-space columns mark a cell free from this P(floor) on
            (``0 < t <= 1``; :func:`~flatlands.evaluation.scoring.free_marked`); another
            than the default is recorded in ``run.json`` and named in the row label.

    Returns:
        The summary dict (also written to ``OUT/summary.json``).
    """
    out = Path(out)
    check_replaceable(out, RUN_FILE, "flatlands evaluate")  # resumes or replaces only its own
    if not 0.0 < free_threshold <= 1.0:
        raise FlatLandsDataError("--free-threshold", f"must be in (0, 1], got {free_threshold}")
    observations = open_observations(
        data, split=split, skip_invalid=skip_invalid,
        ood_sources=None if ood_sources is None else tuple(ood_sources),
    )
    indices = subset_indices(len(observations), limit, every)
    count = len(indices)
    if count == 0:
        raise FlatLandsDataError(data, _nothing_to_evaluate(data, split, skip_invalid))
    _warn_unmatched(source, observations, data)
    settings = {"data": str(Path(data).resolve()), "split": split, "limit": limit,
                "batch_size": batch_size, "ood_sources": list(observations.ood_sources),
                "skip_invalid": skip_invalid, **source.describe(),
                "scored": scored_fingerprint(observations, indices)}
    if every != 1:  # recorded only when used, so earlier run.json files still match
        settings["every"] = every
    if paths:
        settings["paths"] = paths
    if free_threshold != FREE_THRESHOLD:  # recorded only when changed, as every is
        settings["free_threshold"] = free_threshold
    fresh = not (out / RUN_FILE).exists()  # no earlier run here: a failure removes its files
    created = [path for path in (out, *(out / name for name in _RUN_OUTPUTS))
               if not path.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
        _check_run(out, settings, overwrite)
        for folder in (out, out / "parts", out / GALLERY_DIR):
            if folder.is_dir():
                remove_temporary_files(folder)  # left by a killed run
        return _score(observations, indices, source, out, data, batch_size=batch_size,
                      skip_invalid=skip_invalid, progress=progress, gallery=gallery,
                      settings=settings, paths=paths, free_threshold=free_threshold)
    except Exception:  # not KeyboardInterrupt: an interrupted run stays resumable
        if fresh:
            _remove_created(out, created)
        raise


_RUN_OUTPUTS: tuple[str, ...] = (RUN_FILE, "parts", GALLERY_DIR, CSV_FILE, SUMMARY_FILE,
                                 TABLES_FILE)
"""What :func:`evaluate` writes into ``OUT``."""


def _remove_created(out: Path, created: Sequence[Path]) -> None:
    """Remove what a failed first run wrote: ``out`` when it created it, else the outputs
    that did not exist before it (and temporary files of its writes)."""
    if out in created:
        shutil.rmtree(out, ignore_errors=True)
        return
    if not out.is_dir():
        return
    for path in created:
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    remove_temporary_files(out)


def _all_obs_ids(observations: Any) -> list[str]:
    """The ids of every observation of the data ``observations`` was opened from (every
    split; listed without reading metadata or maps)."""
    if isinstance(observations, ReleaseObservations):
        return [entry.obs_id for entry in observations.release.entries]
    if isinstance(observations, PackedStore) and observations.split is not None:
        return [entry.obs_id for entry in PackedStore(observations.path).entries]
    return [entry.obs_id for entry in observations.entries]


def _warn_unmatched(source: SampleSource, observations: Any, data: str | Path) -> None:
    """One stderr line when a predictions folder holds files of no observation of the data
    (files of other splits or outside ``--limit`` / ``--every`` are not counted)."""
    if not isinstance(source, PredictionSamples):
        return
    unmatched = source.unmatched(_all_obs_ids(observations))
    if unmatched:
        print(f"warning: {len(unmatched)} prediction files in {source.folder} match no "
              f"observation of {data} and are ignored (e.g. {unmatched[0]})", file=sys.stderr)


def _score(observations: Any, indices: Sequence[int], source: SampleSource, out: Path,
           data: str | Path, *, batch_size: int, skip_invalid: bool, progress: bool,
           gallery: int, settings: dict[str, Any], paths: int = 0,
           free_threshold: float = FREE_THRESHOLD) -> dict[str, Any]:
    """Score the batches of ``indices`` (resuming finished ones) and write the results."""
    count = len(indices)
    records: list[dict[str, Any]] = []
    # observations dropped while listing (a missing file): counted, though their split is
    # unknown, as `validate` and `pack` count them
    skipped: list[str] = [str(error) for error in getattr(observations, "errors", [])]
    starts = range(0, count, batch_size)
    bar = tqdm(total=count, desc=f"evaluate {source.label}", unit="obs", disable=not progress)
    for start in starts:
        part = out / "parts" / f"part_{start:09d}.json"
        if part.exists():
            saved = read_json(part, "remove it to score the batch again")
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
            probability = None
            if not batch:
                samples = None
            elif hasattr(source, "samples_and_probability"):
                samples, probability = source.samples_and_probability(batch)
            else:
                samples = source(batch)
            batch_records = (score_batch(batch, samples, paths, probability, free_threshold)
                             if batch else [])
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
    label = source.label + ("" if free_threshold == FREE_THRESHOLD
                            else f" [free P >= {free_threshold:g}]")
    summary = summarize(records, label, samples)
    summary["skipped_invalid"] = len(skipped)
    summary["conditioning"] = getattr(source, "conditioning", "paper")
    summary["settings"] = settings
    atomic_write_text(out / CSV_FILE, _csv_text(records, samples))
    atomic_write_json(out / SUMMARY_FILE, nan_to_none(summary))
    atomic_write_text(out / TABLES_FILE, render_tables([summary]))
    return summary


def _scored_ids(out: str | Path) -> frozenset[str]:
    """The ``obs_id`` column of ``OUT/per_observation.csv`` (empty when there is none)."""
    path = Path(out) / CSV_FILE
    if not path.is_file():
        return frozenset()
    with path.open(newline="", encoding="utf-8") as stream:
        return frozenset(row.get("obs_id") or "" for row in csv.DictReader(stream))


def compare(outputs: Sequence[str | Path], out: str | Path | None = None) -> str:
    """One comparison document (rows = methods) from several ``evaluate`` outputs.

    Writes ``OUT/tables.md`` and ``OUT/summary.json`` (a list) when ``out`` is given and
    returns the Markdown; a note under its title names the outputs scored on other
    observations than the first (their means are not directly comparable).
    """
    summaries = [load_summary(path) for path in outputs]
    text = render_tables(summaries)
    reference = _scored_ids(outputs[0])
    differing = [f"{summary['method']} ({path})"
                 for path, summary in zip(outputs[1:], summaries[1:], strict=True)
                 if _scored_ids(path) != reference]
    if differing:
        title, rest = text.split("\n", 1)
        text = (f"{title}\n\n> Rows scored on other observations than "
                f"{summaries[0]['method']} ({outputs[0]}): {', '.join(differing)}. Their means "
                f"are not directly comparable.\n{rest}")
    if out is not None:
        out = Path(out)
        atomic_write_text(out / TABLES_FILE, text)
        atomic_write_json(out / SUMMARY_FILE, nan_to_none(summaries))
    return text
