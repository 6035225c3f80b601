"""Model folders: ``config.json`` + ``model.safetensors``, checked and loaded in one call.

A model folder holds::

    config.json          {"format", "method", "model", "resolution", "train", "step",
                          "weights_sha256", ...}
    model.safetensors    every module's state, keys "<module name>.<state key>"
    training_state.pt    (``last/`` only; training's) optimizers, schedulers, RNG states

A training run folder holds ``best/`` (peak validation micro-IoU) and ``last/`` (latest),
each a model folder; :func:`load_model` accepts either. Training writes them
(:func:`flatlands.training.checkpoint.save_model`).

Loading checks what it reads and names the file on any failure (a
:class:`~flatlands.errors.FlatLandsDataError`): ``config.json`` must be a JSON object of
this format with a known method, ``model.safetensors`` must be readable, its SHA-256 must
equal ``weights_sha256`` when the folder records one (folders from before the checksum
load unchecked), and its tensors must fill the family's modules exactly.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors
from torch import nn

from flatlands.errors import FlatLandsDataError
from flatlands.files import recover_folder
from flatlands.inference.family import (
    ModelFamily,
    get_family,
    model_config_from_dict,
    split_model_fields,
)

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
TRAINING_STATE_FILE = "training_state.pt"
FORMAT = "flatlands-model/1"
CHECKSUM_KEY = "weights_sha256"
"""``config.json`` key of the hex SHA-256 of ``model.safetensors``."""


def sha256_of(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclass
class LoadedModel:
    """A model loaded by :func:`load_model`.

    Attributes:
        family: the method's :class:`~flatlands.inference.family.ModelFamily`, built from
            the saved model config.
        modules: name -> module (the family's; ``"generator"`` always), weights loaded, in
            eval mode.
        resolution: training resolution r; inputs are pooled to r x r.
        train: the training settings it was trained with, as saved (None if not saved).
        metadata: the whole ``config.json`` (step, validation micro-IoU, ...).
        folder: the model folder it came from.
    """

    family: ModelFamily
    modules: dict[str, nn.Module]
    resolution: int
    train: dict[str, Any] | None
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

def load_module_state(modules: Mapping[str, nn.Module], state: Mapping[str, torch.Tensor],
                      *, ignore: tuple[str, ...] = ()) -> None:
    """Load :func:`module_state` output into ``modules`` (strict: every key must match).

    ``ignore``: module names whose weights may be in ``state`` without being loaded (at
    inference, training's modules such as a discriminator)."""
    names = set(modules)
    grouped: dict[str, dict[str, torch.Tensor]] = {name: {} for name in modules}
    for key, tensor in state.items():
        name, _, inner = key.partition(".")
        if name in ignore and name not in names:
            continue
        if name not in names:
            raise KeyError(f"weights for unknown module {name!r} (modules: {sorted(names)})")
        grouped[name][inner] = tensor
    for name, module in modules.items():
        getattr(module, "module", module).load_state_dict(grouped[name], strict=True)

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

def _read_json(path: Path) -> dict[str, Any]:
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as error:
        raise FlatLandsDataError(path, "missing") from error
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise FlatLandsDataError(path, f"not readable JSON: {error}") from error
    if not isinstance(value, dict):
        raise FlatLandsDataError(path, f"must hold a JSON object, got {type(value).__name__}")
    return value


def read_config(path: str | Path) -> dict[str, Any]:
    """``config.json`` of the model folder of ``path`` (see :func:`resolve_model_folder`).

    Raises:
        FlatLandsDataError: no model folder, or the file is missing or not a JSON object.
    """
    try:
        folder = resolve_model_folder(path)
    except FileNotFoundError as error:
        raise FlatLandsDataError(path, str(error).removeprefix(f"{path} ")) from error
    return _read_json(folder / CONFIG_FILE)


def read_weights(folder: str | Path, expected_sha256: str | None = None
                 ) -> dict[str, torch.Tensor]:
    """The tensors of ``folder/model.safetensors``, checked against ``expected_sha256``.

    Raises:
        FlatLandsDataError: the file is missing, truncated or not safetensors, or its
            checksum differs (named with both digests).
    """
    path = Path(folder) / WEIGHTS_FILE
    try:
        data = path.read_bytes()
    except FileNotFoundError as error:
        raise FlatLandsDataError(path, "missing") from error
    except OSError as error:
        raise FlatLandsDataError(path, f"not readable: {error}") from error
    if expected_sha256 is not None:
        actual = hashlib.sha256(data).hexdigest()
        if actual != expected_sha256:
            raise FlatLandsDataError(path, f"SHA-256 {actual} differs from the {CHECKSUM_KEY} "
                                     f"{expected_sha256} in {CONFIG_FILE}: the weights are "
                                     "damaged or were replaced")
    try:
        return load_safetensors(data)
    except (SafetensorError, ValueError, RuntimeError) as error:
        raise FlatLandsDataError(path, f"not a readable safetensors file: {error}") from error


def build_family(metadata: Mapping[str, Any], where: str | Path) -> ModelFamily:
    """The family of a ``config.json`` (``metadata``), built from its model config.

    Raises:
        FlatLandsDataError: another format, an unknown method or a bad model config
            (``where`` names the file).
    """
    if metadata.get("format") != FORMAT:
        raise FlatLandsDataError(where, f"format {metadata.get('format')!r} is not {FORMAT!r}")
    method = metadata.get("method")
    try:
        family_class = get_family(str(method))
    except KeyError as error:
        raise FlatLandsDataError(where, str(error.args[0])) from error
    model = metadata.get("model")
    resolution = metadata.get("resolution")
    if not isinstance(model, dict) or not isinstance(resolution, int) or resolution < 1:
        raise FlatLandsDataError(where, "needs a 'model' object and a positive integer "
                                 "'resolution'")
    # the other fields are the training recipe's (loss weights, EMA, ...): not read here
    network, _recipe = split_model_fields(family_class.config_class, model)
    try:
        return family_class(model_config_from_dict(family_class.config_class, network))
    except (TypeError, ValueError) as error:
        raise FlatLandsDataError(where, f"bad {method} model config: {error}") from error


def load_model(path: str | Path, device: str | torch.device = "cpu") -> LoadedModel:
    """Load a model folder, or a run folder's ``best/`` (else ``last/``), in one call.

    Args:
        path: model folder or training run folder.
        device: where the modules go.

    Returns:
        :class:`LoadedModel` with the family's modules in eval mode.

    Raises:
        FlatLandsDataError: no model folder, or a damaged or inconsistent one (module doc).
    """
    try:
        folder = resolve_model_folder(path)
    except FileNotFoundError as error:
        raise FlatLandsDataError(path, str(error).removeprefix(f"{path} ")) from error
    config_path = folder / CONFIG_FILE
    metadata = _read_json(config_path)
    family = build_family(metadata, config_path)
    expected = metadata.get(CHECKSUM_KEY)
    state = read_weights(folder, None if expected is None else str(expected))
    modules = family.build_modules()
    try:
        training_only = {key.partition(".")[0] for key in state} - set(modules)
        load_module_state(modules, state, ignore=tuple(sorted(training_only)))
    except (KeyError, RuntimeError) as error:
        raise FlatLandsDataError(folder / WEIGHTS_FILE, "does not fit the "
                                 f"{metadata['method']} model of {CONFIG_FILE}: "
                                 f"{str(error).splitlines()[0]}") from error
    # on a CPU the convolutions run in channels-last order (oneDNN's native layout: no
    # reorder around each convolution), 1.1-1.4x faster for every shipped network
    # (benchmarks/bench_latency.py); the outputs agree to float32 rounding
    layout = (torch.channels_last if torch.device(device).type == "cpu"
              else torch.preserve_format)
    for module in modules.values():
        module.to(device, memory_format=layout).eval()
    train = metadata.get("train")
    return LoadedModel(family=family, modules=modules, resolution=int(metadata["resolution"]),
                       train=train if isinstance(train, dict) else None, metadata=metadata,
                       folder=folder)
