"""Writing model folders (atomically, with the weights' SHA-256) and training states.

The folder layout and loading are :mod:`flatlands.inference.model_folder`'s. Writes are atomic
(:func:`flatlands.files.write_folder_atomic`); a kill between the two renames of a
replacement leaves only the retired copy, which
:func:`~flatlands.inference.model_folder.resolve_model_folder` restores.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import save_file
from torch import nn

from flatlands.errors import FlatLandsDataError
from flatlands.files import json_text, write_folder_atomic
from flatlands.inference.model_folder import (
    CHECKSUM_KEY,
    CONFIG_FILE,
    FORMAT,
    TRAINING_STATE_FILE,
    WEIGHTS_FILE,
    module_state,
    sha256_of,
)
from flatlands.training.config import TrainConfig
from flatlands.training.objective import Objective


def save_model(
    folder: str | Path,
    objective: Objective,
    modules: Mapping[str, nn.Module],
    resolution: int,
    train_config: TrainConfig | None = None,
    *,
    extra: Mapping[str, Any] | None = None,
    training_state: Mapping[str, Any] | None = None,
) -> Path:
    """Write a model folder atomically.

    Args:
        folder: the model folder (replaced if it exists).
        objective: gives the method name and the model config.
        modules: the objective's modules (DDP wrappers are unwrapped).
        resolution: training resolution r.
        train_config: saved under ``"train"``.
        extra: more JSON fields for ``config.json`` (e.g. ``step``, ``val_micro_iou``).
        training_state: if given, ``torch.save``d as ``training_state.pt``.

    Returns:
        the folder.
    """
    config: dict[str, Any] = {
        "format": FORMAT,
        "method": objective.name,
        "model": objective.saved_model(),
        "resolution": int(resolution),
        "train": None if train_config is None else train_config.to_dict(),
    }
    config.update(extra or {})
    weights = module_state(modules)

    def write_config(path: Path) -> None:  # after the weights: it records their checksum
        checksum = {CHECKSUM_KEY: sha256_of(path.parent / WEIGHTS_FILE)}
        path.write_text(json_text({**config, **checksum}), encoding="utf-8")

    files: dict[str, Any] = {
        WEIGHTS_FILE: lambda path: save_file(weights, str(path), metadata={"format": FORMAT}),
        CONFIG_FILE: write_config,
    }
    if training_state is not None:
        files[TRAINING_STATE_FILE] = lambda path: torch.save(dict(training_state), path)
    return write_folder_atomic(Path(folder), files)


def load_training_state(folder: str | Path) -> dict[str, Any]:
    """``training_state.pt`` of a ``last/`` folder (trusted: written by this package).

    Raises:
        FlatLandsDataError: the file is missing, truncated or not a training state.
    """
    path = Path(folder) / TRAINING_STATE_FILE
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except FileNotFoundError as error:
        raise FlatLandsDataError(path, "missing") from error
    except Exception as error:  # torch.load raises many kinds on a damaged pickle
        raise FlatLandsDataError(path, f"not a readable training state: "
                                 f"{type(error).__name__}: {error}") from error
    if not isinstance(state, dict) or "step" not in state:
        raise FlatLandsDataError(path, "not a training state (no 'step')")
    return state
