"""Model folders: ``config.json`` + ``model.safetensors``, written atomically, loaded in one call.

A model folder holds::

    config.json          {"format", "method", "model", "resolution", "train", "step", ...}
    model.safetensors    every module's state, keys "<module name>.<state key>"
    training_state.pt    (``last/`` only) optimizers, schedulers, RNG states, step (torch.save)

A training run folder holds ``best/`` (peak validation micro-IoU) and ``last/`` (latest),
each a model folder; :func:`load_model` accepts either a model folder or a run folder.

Writes are atomic (:func:`flatlands.files.write_folder_atomic`); a kill between the two
renames of a replacement leaves only the retired copy, which :func:`resolve_model_folder`
restores (:func:`flatlands.files.recover_folder`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file
from torch import nn

from flatlands.files import recover_folder, write_folder_atomic
from flatlands.training.config import TrainConfig, model_config_from_dict, model_config_to_dict
from flatlands.training.objective import Objective, get_objective

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
TRAINING_STATE_FILE = "training_state.pt"
FORMAT = "flatlands-model/1"


@dataclass
class LoadedModel:
    """A model loaded by :func:`load_model`.

    Attributes:
        objective: the method's :class:`Objective`, built from the saved model config.
        modules: name -> module (``"generator"`` always), weights loaded, in eval mode.
        resolution: training resolution r; inputs are pooled to r x r.
        config: the :class:`TrainConfig` it was trained with (None if not saved).
        metadata: the whole ``config.json`` (step, validation micro-IoU, ...).
        folder: the model folder it came from.
    """

    objective: Objective
    modules: dict[str, nn.Module]
    resolution: int
    config: TrainConfig | None
    metadata: dict[str, Any] = field(default_factory=dict)
    folder: Path | None = None

    @property
    def generator(self) -> nn.Module:
        """The network used at inference."""
        return self.modules["generator"]


def module_state(modules: Mapping[str, nn.Module]) -> dict[str, torch.Tensor]:
    """All modules' state dicts in one flat dict, keys ``"<module>.<key>"``, CPU copies."""
    state: dict[str, torch.Tensor] = {}
    for name, module in modules.items():
        module = getattr(module, "module", module)  # a DDP wrapper's inner module
        for key, tensor in module.state_dict().items():
            state[f"{name}.{key}"] = tensor.detach().to("cpu", copy=True).contiguous()
    return state


def load_module_state(modules: Mapping[str, nn.Module], state: Mapping[str, torch.Tensor]) -> None:
    """Load :func:`module_state` output into ``modules`` (strict: every key must match)."""
    names = set(modules)
    grouped: dict[str, dict[str, torch.Tensor]] = {name: {} for name in modules}
    for key, tensor in state.items():
        name, _, inner = key.partition(".")
        if name not in names:
            raise KeyError(f"weights for unknown module {name!r} (modules: {sorted(names)})")
        grouped[name][inner] = tensor
    for name, module in modules.items():
        getattr(module, "module", module).load_state_dict(grouped[name], strict=True)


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
        "model": model_config_to_dict(objective.model_config),
        "resolution": int(resolution),
        "train": None if train_config is None else train_config.to_dict(),
    }
    config.update(extra or {})
    weights = module_state(modules)
    text = json.dumps(config, indent=2, allow_nan=True) + "\n"
    files: dict[str, Any] = {
        WEIGHTS_FILE: lambda path: save_file(weights, str(path), metadata={"format": FORMAT}),
        CONFIG_FILE: lambda path: path.write_text(text, encoding="utf-8"),
    }
    if training_state is not None:
        files[TRAINING_STATE_FILE] = lambda path: torch.save(dict(training_state), path)
    return write_folder_atomic(Path(folder), files)


def resolve_model_folder(path: str | Path) -> Path:
    """The model folder of ``path``: itself if it holds ``config.json``, else ``path/best``,
    else ``path/last`` (a training run folder).

    Raises:
        FileNotFoundError: none of them is a model folder.
    """
    path = Path(path)
    if (path / CONFIG_FILE).is_file():
        return path
    for name in ("best", "last"):
        recover_folder(path / name)
        if (path / name / CONFIG_FILE).is_file():
            return path / name
    raise FileNotFoundError(
        f"{path} is neither a model folder ({CONFIG_FILE} + {WEIGHTS_FILE}) nor a training run "
        f"with best/ or last/"
    )


def read_config(path: str | Path) -> dict[str, Any]:
    """``config.json`` of the model folder of ``path`` (see :func:`resolve_model_folder`)."""
    folder = resolve_model_folder(path)
    return json.loads((folder / CONFIG_FILE).read_text(encoding="utf-8"))


def load_model(path: str | Path, device: str | torch.device = "cpu") -> LoadedModel:
    """Load a model folder, or a run folder's ``best/`` (else ``last/``), in one call.

    Args:
        path: model folder or training run folder.
        device: where the modules go.

    Returns:
        :class:`LoadedModel` with every module in eval mode.
    """
    folder = resolve_model_folder(path)
    metadata = json.loads((folder / CONFIG_FILE).read_text(encoding="utf-8"))
    objective_class = get_objective(metadata["method"])
    objective = objective_class(model_config_from_dict(objective_class.config_class,
                                                       metadata["model"]))
    modules = objective.build_modules()
    load_module_state(modules, load_file(str(folder / WEIGHTS_FILE)))
    for module in modules.values():
        module.to(device).eval()
    train = metadata.get("train")
    return LoadedModel(
        objective=objective, modules=modules, resolution=int(metadata["resolution"]),
        config=None if train is None else TrainConfig.from_dict(train), metadata=metadata,
        folder=folder,
    )


def load_training_state(folder: str | Path) -> dict[str, Any]:
    """``training_state.pt`` of a ``last/`` folder (trusted: written by this package)."""
    return torch.load(Path(folder) / TRAINING_STATE_FILE, map_location="cpu", weights_only=False)
