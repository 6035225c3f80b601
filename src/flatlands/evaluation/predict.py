"""Write a method's K clamped completions per observation to a predictions folder."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.runner import subset_indices
from flatlands.evaluation.sources import MethodSamples
from flatlands.files import check_replaceable
from flatlands.io.data import open_observations
from flatlands.predictions import (
    INFO_FILE,
    prediction_path,
    read_info,
    write_info,
    write_prediction,
)


def predict(
    data: str | Path,
    source: MethodSamples,
    out: str | Path,
    *,
    split: str | None = "test",
    batch_size: int = 16,
    limit: int | None = None,
    every: int = 1,
    ood_sources: Sequence[str] | None = None,
    skip_invalid: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Write ``OUT/<obs_id>.npz`` (bool ``samples`` ``(K, 256, 256)``) for each observation.

    Resumable: observations whose file exists are skipped (files are written atomically,
    so an existing file is complete). A folder written with other settings is refused.

    Returns:
        ``{"written": n, "existing": n, "skipped_invalid": n}``.
    """
    out = Path(out)
    check_replaceable(out, INFO_FILE, "flatlands predict")  # resumes only its own folder
    info = {**source.describe(), "split": split}
    if every != 1:
        info["every"] = every
    previous = read_info(out) if out.exists() else {}
    if previous and previous != info:
        changed = sorted(k for k in info.keys() | previous.keys() if info.get(k) != previous.get(k))
        raise FlatLandsDataError(out / "predictions.json",
                                 f"written with other settings ({', '.join(changed)}); "
                                 "write to another --out, or remove the folder to start "
                                 "again")
    observations = open_observations(
        data, split=split, skip_invalid=skip_invalid,
        ood_sources=None if ood_sources is None else tuple(ood_sources))
    indices = subset_indices(len(observations), limit, every)
    count = len(indices)
    written = existing = 0
    invalid = len(getattr(observations, "errors", []))  # dropped while listing
    bar = tqdm(total=count, desc=f"predict {source.label}", unit="obs", disable=not progress)
    for start in range(0, count, batch_size):
        batch = []
        for index in indices[start:start + batch_size]:
            if prediction_path(out, observations.entries[index].obs_id).exists():
                existing += 1
                continue
            try:
                batch.append(observations[index])
            except FlatLandsDataError:
                if not skip_invalid:
                    raise
                invalid += 1
        if batch:
            if not (out / "predictions.json").exists():  # first write: bad input fails before
                out.mkdir(parents=True, exist_ok=True)
                write_info(out, info)
            for obs, samples in zip(batch, source(batch), strict=True):
                write_prediction(out, obs.obs_id, samples)
                written += 1
        bar.update(min(start + batch_size, count) - start)
    bar.close()
    return {"written": written, "existing": existing, "skipped_invalid": invalid}
