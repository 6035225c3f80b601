"""Running the multi-solution study: every case completed by every method, scored, written."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.multi_solution.case import MultiSolutionCase, case_summary
from flatlands.evaluation.multi_solution.outputs import method_summary, write_study
from flatlands.evaluation.multi_solution.storage import case_samples, safe_label, store_case
from flatlands.methods import CompletionMethod
from flatlands.metrics import (
    COVERAGE_THRESHOLD,
    multi_solution,
)


def method_samples(method: CompletionMethod, samples: int) -> int:
    """K used for a method: ``samples`` for a stochastic one, 1 for a deterministic one."""
    return samples if type(method).stochastic else 1


def _check_methods(methods: Sequence[tuple[str, CompletionMethod]]) -> None:
    if not methods:
        raise ValueError("give at least one method")
    folders: dict[str, str] = {}
    for label, _ in methods:
        folder = safe_label(label)
        if folder in folders:
            raise FlatLandsDataError(f"method {label}", f"its samples folder {folder!r} is also "
                                     f"that of {folders[folder]!r}: give distinct labels")
        folders[folder] = label


def run_study(cases: Sequence[MultiSolutionCase],
              methods: Sequence[tuple[str, CompletionMethod]], out: str | Path,
              samples: int = 4, seed: int = 0, progress: bool = True) -> dict[str, Any]:
    """Complete every case with every method, score it and write ``OUT`` (module doc).

    Args:
        cases: the cases (distinct names).
        methods: ``(label, method)`` pairs; a method whose class is not ``stochastic``
            draws K = 1 sample, the others K = ``samples``. Case ``c`` is sampled with seed
            ``observation_seed(seed, c.name)``.
        out: output folder.
        samples: K of the stochastic methods, >= 1.
        seed: run seed.
        progress: show a progress bar.

    Returns:
        the summary written to ``OUT/multi_solution.json``: ``cases`` (:func:`case_summary`
        each), ``methods`` (per label: ``samples`` K and ``[mean, std]`` over cases of each
        metric), ``rows`` (the CSV rows), ``samples``, ``seed``, ``threshold``.

    Raises:
        FlatLandsDataError: ``OUT`` holds another case or other samples under the same
            names, or two labels share a samples folder.
    """
    if samples < 1:
        raise ValueError(f"samples (K) must be >= 1, got {samples}")
    names = [case.name for case in cases]
    if not cases or len(set(names)) != len(names):
        raise ValueError(f"give at least one case, with distinct names; got {names}")
    _check_methods(methods)
    out = Path(out)
    for case in cases:
        store_case(out, case)
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(cases) * len(methods), desc="multi-solution", unit="run",
               disable=not progress)
    for case in cases:
        for label, method in methods:
            k = method_samples(method, samples)
            drawn = case_samples(out, label, method, case, k, seed)
            scores = multi_solution(drawn, case.solutions, case.eval_mask, COVERAGE_THRESHOLD)
            rows.append({"case": case.name, "method": label, "K": k, **scores})
            bar.update(1)
    bar.close()
    summary = {
        "samples": samples, "seed": seed, "threshold": COVERAGE_THRESHOLD,
        "cases": [case_summary(case) for case in cases],
        "methods": [method_summary(label, method_samples(method, samples),
                                    [r for r in rows if r["method"] == label])
                    for label, method in methods],
        "rows": rows,
    }
    write_study(out, summary)
    return summary

