"""Running a sampler sweep: one ``flatlands evaluate`` per guidance scale or step count
into ``OUT/<parameter>_<value>/`` (each resumable on its own), then ``OUT/sweep.md`` and
``OUT/sweep.json`` (:mod:`flatlands.evaluation.sweep`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flatlands.evaluation.runner import evaluate
from flatlands.evaluation.sources import method_source
from flatlands.evaluation.sweep import SWEEP_PARAMETERS, value_folder, write_sweep


def sweep(
    data: str | Path,
    method: str,
    checkpoint: str | None,
    parameter: str,
    values: Sequence[float | int],
    out: str | Path,
    *,
    samples: int = 4,
    seed: int = 0,
    fixed: dict[str, Any] | None = None,
    method_options: dict[str, Any] | None = None,
    conditioning: str = "paper",
    **evaluate_options: Any,
) -> list[dict[str, Any]]:
    """Evaluate ``method`` once per value of ``parameter`` and write the sweep table.

    Args:
        data: release folder, zip or packed store.
        method, checkpoint: the sampler and its training run.
        parameter: ``guidance`` (scale s) or ``steps`` (sampler steps).
        values: the values to try (e.g. 0.5 1 2 3 5, or 5 10 25 50).
        out: sweep folder.
        samples, seed: K and the run seed (the same noise for every value).
        fixed: the other sampler option held fixed (e.g. ``{"steps": 50}``; None = default).
        method_options: more constructor options (``device``, ``batch_size``).
        conditioning: what the sampler is told is unobserved (``paper`` or ``open``).
        **evaluate_options: passed to :func:`flatlands.evaluation.runner.evaluate`
            (``split``, ``limit``, ``batch_size``, ``ood_sources``, ``progress``, ...).

    Returns:
        one row per value: ``{"value", "nfe", "summary"}``.
    """
    if parameter not in SWEEP_PARAMETERS:
        raise ValueError(f"cannot sweep {parameter!r}; choose one of {SWEEP_PARAMETERS}")
    if not values:
        raise ValueError("no values to sweep")
    rows: list[dict[str, Any]] = []
    for value in values:
        options = {**(fixed or {}), **(method_options or {}), parameter: value}
        source = method_source(method, checkpoint, samples, seed, conditioning, **options)
        summary = evaluate(data, source, value_folder(out, parameter, value),
                           **evaluate_options)
        rows.append({"value": value, "settings": source.method.settings(),
                     "nfe": getattr(source.method, "nfe", None), "summary": summary})
    write_sweep(rows, parameter, out)
    return rows
