"""Predictions on disk: ``PRED/<obs_id>.npz`` holding a bool array ``samples`` ``(K, 256, 256)``.

Methods outside this toolkit write such a folder and ``flatlands evaluate --predictions``
scores it with the same protocol; ``flatlands predict`` writes one for any registered
method. ``PRED/predictions.json`` (optional) records what produced the folder.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from flatlands.errors import FlatLandsDataError
from flatlands.files import atomic_write, atomic_write_json
from flatlands.observation import Observation, model_unobserved

INFO_FILE = "predictions.json"


def prediction_path(folder: str | Path, obs_id: str) -> Path:
    """Where the samples of observation ``obs_id`` live."""
    return Path(folder) / f"{obs_id}.npz"


def write_prediction(folder: str | Path, obs_id: str, samples: np.ndarray) -> Path:
    """Write one observation's samples, bool ``(K, H, W)``, atomically (compressed npz)."""
    samples = np.asarray(samples)
    if samples.dtype != np.bool_ or samples.ndim != 3:
        raise ValueError(f"samples of {obs_id} must be bool (K, H, W), got {samples.dtype} "
                         f"{samples.shape}")
    buffer = io.BytesIO()
    np.savez_compressed(buffer, samples=samples)
    return atomic_write(prediction_path(folder, obs_id), lambda s: s.write(buffer.getvalue()))


def write_info(folder: str | Path, info: dict[str, Any]) -> Path:
    """Record what produced the predictions (method, checkpoint, K, seed)."""
    return atomic_write_json(Path(folder) / INFO_FILE, info)


def read_info(folder: str | Path) -> dict[str, Any]:
    """The folder's ``predictions.json``, or an empty dict when there is none."""
    path = Path(folder) / INFO_FILE
    if not path.exists():
        return {}
    try:
        value = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise FlatLandsDataError(path, f"broken JSON: {error}") from error
    if not isinstance(value, dict):
        raise FlatLandsDataError(path, "broken JSON: expected an object")
    return value


def read_prediction(folder: str | Path, observation: Observation,
                    conditioning: str = "paper") -> np.ndarray:
    """Load and check the samples of one observation.

    ``conditioning`` is the one the samples were made under
    (:func:`~flatlands.observation.model_unobserved`): they must equal F_obs on the cells
    the model was given as observed (outside U for ``paper``, on O = V & ~U for ``open``).

    Returns:
        bool ``(K, H, W)`` with ``(H, W)`` the observation's map size.

    Raises:
        FlatLandsDataError: naming the file and observation when the file is missing or
            unreadable, ``samples`` is missing, not bool, of the wrong shape, or differs from
            the observed evidence (F_obs) outside U.
    """
    path = prediction_path(folder, observation.obs_id)
    where = f"{path} (observation {observation.obs_id})"
    if not path.exists():
        raise FlatLandsDataError(where, "missing prediction file")
    try:
        with np.load(path, allow_pickle=False) as archive:
            if "samples" not in archive.files:
                raise FlatLandsDataError(where, "npz has no array named 'samples'")
            samples = archive["samples"]
    except FlatLandsDataError:  # a ValueError too: not to be wrapped in a second "where"
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:  # EOF: empty file
        raise FlatLandsDataError(where, f"unreadable npz: {error or 'empty file'}") from error
    height, width = observation.floor.shape
    if samples.dtype != np.bool_:
        raise FlatLandsDataError(where, f"samples must be bool, got {samples.dtype}")
    if samples.ndim != 3 or samples.shape[1:] != (height, width) or samples.shape[0] < 1:
        raise FlatLandsDataError(
            where, f"samples must have shape (K, {height}, {width}), got {samples.shape}"
        )
    outside = ~model_unobserved(observation.unobserved, observation.valid, conditioning)
    broken = (samples[:, outside] != observation.observed_floor[outside]).sum()
    if broken:
        raise FlatLandsDataError(
            where, f"samples break the observed evidence: {int(broken)} cells the model was "
            f"given as observed ({conditioning} conditioning) differ from F_obs (completions "
            "must be clamped)"
        )
    return samples
