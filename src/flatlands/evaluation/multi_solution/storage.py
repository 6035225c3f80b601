"""A study folder's stored cases and samples: ``cases/<name>.npz`` and
``samples/<label>/<name>.npz`` (bool ``(K, H, W)`` samples and their seed), so a rerun
reads them back instead of sampling again."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import numpy as np

from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.multi_solution.case import MultiSolutionCase
from flatlands.files import (
    atomic_write,
)
from flatlands.methods import CompletionMethod, observation_seed

CASES_DIR = "cases"


SAMPLES_DIR = "samples"


def safe_label(label: str) -> str:
    """A method label as a folder name: runs of other than ``[A-Za-z0-9_.-]`` become
    ``_`` (``"unet (run1)"`` -> ``"unet_run1"``)."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_.")
    return safe or "method"


def case_path(out: str | Path, name: str) -> Path:
    return Path(out) / CASES_DIR / f"{name}.npz"


def samples_path(out: str | Path, label: str, name: str) -> Path:
    return Path(out) / SAMPLES_DIR / safe_label(label) / f"{name}.npz"


def _write_npz(path: Path, **arrays: np.ndarray) -> None:
    atomic_write(path, lambda stream: np.savez_compressed(stream, **arrays))


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise FlatLandsDataError(path, "no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:  # EOF: empty file
        raise FlatLandsDataError(path, f"cannot read the file ({error or 'empty'})") from error


def save_case(out: str | Path, case: MultiSolutionCase) -> Path:
    """Write ``OUT/cases/<name>.npz`` atomically."""
    path = case_path(out, case.name)
    _write_npz(path, observed_floor=case.observed_floor, valid=case.valid,
               unobserved=case.unobserved, disagreement=case.disagreement,
               solutions=case.solutions, obs_ids=np.array(case.obs_ids, dtype=str))
    return path


def load_case(out: str | Path, name: str) -> MultiSolutionCase:
    """Read ``OUT/cases/<name>.npz`` back.

    Raises:
        FlatLandsDataError: missing or unreadable file, or a key missing.
    """
    path = case_path(out, name)
    data = _read_npz(path)
    try:
        return MultiSolutionCase(
            name=name, obs_ids=tuple(str(v) for v in data["obs_ids"]),
            observed_floor=data["observed_floor"].astype(bool), valid=data["valid"].astype(bool),
            unobserved=data["unobserved"].astype(bool),
            disagreement=data["disagreement"].astype(bool),
            solutions=data["solutions"].astype(bool))
    except KeyError as error:
        raise FlatLandsDataError(path, f"missing array {error}") from None


def load_samples(out: str | Path, label: str, name: str) -> np.ndarray:
    """The samples of method ``label`` on case ``name``, bool ``(K, H, W)``."""
    path = samples_path(out, label, name)
    data = _read_npz(path)
    if "samples" not in data:
        raise FlatLandsDataError(path, "missing array 'samples'")
    return data["samples"].astype(bool)


def _same_case(first: MultiSolutionCase, second: MultiSolutionCase) -> bool:
    return first.obs_ids == second.obs_ids and all(
        np.array_equal(getattr(first, key), getattr(second, key))
        for key in ("observed_floor", "valid", "unobserved", "disagreement", "solutions"))


def store_case(out: Path, case: MultiSolutionCase) -> None:
    """Write the case, or check that the one already in ``OUT`` is the same."""
    if case_path(out, case.name).exists():
        if not _same_case(load_case(out, case.name), case):
            raise FlatLandsDataError(case_path(out, case.name), "holds a different case under "
                                     f"the name {case.name} (from {', '.join(case.obs_ids)}): "
                                     "use another output folder")
        return
    save_case(out, case)


def case_samples(out: Path, label: str, method: CompletionMethod, case: MultiSolutionCase,
                  samples: int, seed: int) -> np.ndarray:
    """The method's bool ``(K, H, W)`` samples on the case: read back when written before
    with the same K and seed, else drawn and written."""
    path = samples_path(out, label, case.name)
    case_seed = observation_seed(seed, case.name)
    if path.exists():
        data = _read_npz(path)
        stored = data.get("samples")
        if stored is None or stored.shape != (samples, *case.valid.shape) or int(
                data.get("seed", -1)) != case_seed:
            raise FlatLandsDataError(path, f"holds samples of another run (expected K = "
                                     f"{samples} and seed {seed}): use another output folder")
        return stored.astype(bool)
    drawn = method.complete(case.observed_floor[None], case.unobserved[None], samples,
                            [case_seed])[0]
    _write_npz(path, samples=np.ascontiguousarray(drawn), seed=np.int64(case_seed))
    return drawn

