"""ONNX Runtime as the networks' runtime (``--runtime onnx``).

A loaded model's networks are exported once with :func:`torch.onnx.export` (the dynamo
exporter, a dynamic batch axis, opset :data:`ONNX_OPSET`) into a cache folder, keyed by a
hash of the weights, the part, the resolution and the torch version, and run by an
``onnxruntime.InferenceSession`` on the CPU. The wrappers are callables with the torch
modules' signatures (``generator(input)`` for the deterministic families,
``generator(x_t, t, c)`` for the samplers, and for ``fm_residual`` also ``mean_signal``), so
each family's inference rule (its ``predict``, :meth:`SamplerFamily.sample`) runs unchanged
and only the network evaluations move to ONNX Runtime.

``onnxruntime``, ``onnx`` and ``onnxscript`` are the ``onnx`` extra
(``pip install 'flatlands[onnx]'``); a missing one gives :class:`RuntimeUnavailableError`.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import os
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from flatlands.errors import FlatLandsDataError
from flatlands.files import temporary_file
from flatlands.inference import RUNTIMES
from flatlands.inference.deterministic import SigmoidFamily
from flatlands.inference.generative import SamplerFamily
from flatlands.inference.model_folder import LoadedModel
from flatlands.inference.residual import ResidualDenoiser, mean_signal_of

__all__ = ["RUNTIMES", "OnnxNetwork", "OnnxResidual", "RuntimeUnavailableError",
           "cache_folder", "export_network", "onnx_generator", "onnx_logit_network",
           "weights_digest"]

ONNX_OPSET = 18
"""The ONNX opset of the exported graphs (18 has DFT for LaMa's Fourier units)."""

CACHE_ENV = "FLATLANDS_CACHE"
"""Environment variable naming the cache folder (default ``$XDG_CACHE_HOME/flatlands`` or
``~/.cache/flatlands``); exported graphs go to its ``onnx/`` subfolder."""

EXPORT_BATCH = 2
"""Batch of the example inputs the graphs are traced with (the batch axis stays dynamic)."""


class RuntimeUnavailableError(FlatLandsDataError):
    """The ONNX runtime was asked for, but its packages are not installed."""


def _onnxruntime() -> Any:
    try:
        import onnxruntime
    except ImportError as error:
        raise RuntimeUnavailableError(
            "--runtime onnx", "needs onnxruntime, onnx and onnxscript: "
            "pip install 'flatlands[onnx]'") from error
    return onnxruntime


def cache_folder() -> Path:
    """Where exported graphs are kept: ``$FLATLANDS_CACHE/onnx``, else
    ``$XDG_CACHE_HOME/flatlands/onnx``, else ``~/.cache/flatlands/onnx``."""
    root = os.environ.get(CACHE_ENV)
    if not root:
        base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        root = str(Path(base) / "flatlands")
    return Path(root) / "onnx"


def weights_digest(module: nn.Module) -> str:
    """Hex SHA-256 over ``module``'s state dict (names, dtypes, shapes and bytes)."""
    digest = hashlib.sha256()
    for name, tensor in module.state_dict().items():
        value = tensor.detach().to("cpu").contiguous().reshape(-1)  # 0-d counters too
        digest.update(f"{name}:{value.dtype}:{tuple(tensor.shape)};".encode())
        digest.update(value.view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def export_network(module: nn.Module, example: Sequence[Tensor], input_names: Sequence[str],
                   path: str | Path) -> Path:
    """Export ``module`` (eval mode, CPU, float32) to ``path`` with a dynamic batch axis.

    The file appears whole or not at all (written beside ``path``, then renamed).

    Args:
        module: the network; called as ``module(*example)``.
        example: example inputs, float32, batch :data:`EXPORT_BATCH` first.
        input_names: one graph input name per example input; the output is ``"output"``.
        path: the ``.onnx`` file to write.
    """
    _onnxruntime()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    batch = torch.export.Dim("batch")
    shapes = tuple({0: batch} for _ in example)
    handle, temporary = temporary_file(path.parent, prefix=f".{path.name}.")
    os.close(handle)
    exporter_log = logging.getLogger("torch.onnx")
    level = exporter_log.level
    exporter_log.setLevel(logging.ERROR)  # e.g. "torchvision is not installed" notes
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            program = torch.onnx.export(
                module.eval(), tuple(example), input_names=list(input_names),
                output_names=["output"], dynamic_shapes=shapes, dynamo=True,
                opset_version=ONNX_OPSET, verbose=False, external_data=False)
            program.save(temporary)
        os.replace(temporary, path)
    finally:
        exporter_log.setLevel(level)
        if os.path.exists(temporary):
            os.unlink(temporary)
    return path


class OnnxNetwork:
    """One exported network run by ONNX Runtime, called like the torch module.

    Args:
        path: the ``.onnx`` file.
        input_names: the graph's input names, in the torch module's argument order.
        threads: intra-op threads (default: :func:`torch.get_num_threads`).

    Attributes:
        calls: forward calls made.
    """

    def __init__(self, path: str | Path, input_names: Sequence[str],
                 threads: int | None = None) -> None:
        onnxruntime = _onnxruntime()
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = int(threads or torch.get_num_threads())
        options.inter_op_num_threads = 1
        options.log_severity_level = 3
        self.path = Path(path)
        self.input_names = tuple(input_names)
        self.session = onnxruntime.InferenceSession(
            str(self.path), options, providers=["CPUExecutionProvider"])
        self.calls = 0

    def __call__(self, *inputs: Tensor) -> Tensor:
        """The network's output, float32 on the CPU, for float inputs of the export's
        shapes (any batch)."""
        if len(inputs) != len(self.input_names):
            raise TypeError(f"{self.path.name} takes {len(self.input_names)} inputs "
                            f"({', '.join(self.input_names)}), got {len(inputs)}")
        feeds = {name: np.ascontiguousarray(value.detach().to("cpu", torch.float32).numpy())
                 for name, value in zip(self.input_names, inputs, strict=True)}
        self.calls += 1
        (output,) = self.session.run(None, feeds)
        return torch.from_numpy(output)

    def eval(self) -> OnnxNetwork:
        """No-op (a graph has no training mode); kept so callers may treat it as a module."""
        return self


class OnnxResidual(OnnxNetwork):
    """``fm_residual``'s two networks: calls run the denoiser, :meth:`mean_signal` the U-Net
    (as :class:`~flatlands.inference.residual.ResidualDenoiser` does)."""

    def __init__(self, denoiser: OnnxNetwork, mean: OnnxNetwork) -> None:
        self.__dict__.update(denoiser.__dict__)
        self.mean = mean

    def mean_signal(self, observed_floor: Tensor, unobserved: Tensor) -> Tensor:
        """``m = 2 sigmoid(U-Net) - 1``, float32 ``(N, 1, h, w)``."""
        return mean_signal_of(self.mean, observed_floor, unobserved)


def _cached(module: nn.Module, part: str, example: Sequence[Tensor],
            input_names: Sequence[str], resolution: int, threads: int | None,
            cache: Path | None) -> OnnxNetwork:
    key = hashlib.sha256(
        f"{weights_digest(module)}:{part}:{resolution}:{ONNX_OPSET}:{torch.__version__}"
        .encode()).hexdigest()[:24]
    path = (cache or cache_folder()) / f"{part}-{resolution}-{key}.onnx"
    if not path.is_file():
        export_network(module.to("cpu").float(), example, input_names, path)
    return OnnxNetwork(path, input_names, threads)


def onnx_logit_network(module: nn.Module, name: str, resolution: int,
                       threads: int | None = None, cache: str | Path | None = None
                       ) -> OnnxNetwork:
    """A network ``[F_obs, U] (N, 2, r, r) -> logits (N, 1, r, r)`` (U-Net, PConv-UNet, a
    LaMa generator or ensemble member) as an :class:`OnnxNetwork`, exported on first use.

    Args:
        module: the network; ``name``: its family (part of the cache key); ``resolution``: r.
        threads, cache: as in :func:`onnx_generator`.
    """
    pair = torch.zeros(EXPORT_BATCH, 2, resolution, resolution)
    folder = Path(cache) if cache is not None else None
    return _cached(module, name, (pair,), ("evidence",), resolution, threads, folder)


def onnx_generator(model: LoadedModel, threads: int | None = None,
                   cache: str | Path | None = None) -> Callable[..., Tensor]:
    """``model``'s generator as ONNX Runtime callables (exported on first use, then cached).

    Args:
        model: a loaded deterministic or sampler model (any family but the LaMa ensemble,
            which is several models).
        threads: ONNX Runtime intra-op threads (default: torch's).
        cache: the cache folder (default :func:`cache_folder`).

    Returns:
        an :class:`OnnxNetwork` (``input -> logits`` or ``(x_t, t, c) -> output``), or for
        ``fm_residual`` an :class:`OnnxResidual`.

    Raises:
        RuntimeUnavailableError: onnxruntime, onnx or onnxscript is missing.
        ValueError: a family with no ONNX rule.
    """
    family, generator, side = model.family, model.generator, model.resolution
    folder = Path(cache) if cache is not None else None
    if isinstance(family, SigmoidFamily):
        return onnx_logit_network(generator, family.name, side, threads, folder)
    if not isinstance(family, SamplerFamily):
        raise ValueError(f"no ONNX rule for the {family.name!r} family")
    network = generator.denoiser if isinstance(generator, ResidualDenoiser) else generator
    channels = family.network_config.condition_channels
    example = (torch.randn(EXPORT_BATCH, 1, side, side), torch.full((EXPORT_BATCH,), 0.5),
               torch.zeros(EXPORT_BATCH, channels, side, side))
    denoiser = _cached(network, family.name, example, ("signal", "time", "condition"), side,
                       threads, folder)
    if not isinstance(generator, ResidualDenoiser):
        return denoiser
    mean = onnx_logit_network(generator.mean, f"{family.name}-mean", side, threads, folder)
    return OnnxResidual(denoiser, mean)
