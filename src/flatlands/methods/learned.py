"""Learned deterministic completers (U-Net, PConv-UNet, LaMa) behind the method interface.

Each registered name loads a model folder or training run with
:func:`flatlands.inference.model_folder.load_model`, pools the canonical evidence to the
model's training resolution with :func:`flatlands.inference.evidence.pool_evidence` (the
function training used), runs the family's inference rule in eval mode without gradients,
batched, and returns the floor probability ``(N, 1, r, r)``; the base class upsamples it
(nearest) to 256 x 256, thresholds at 0.5 and clamps it to the evidence.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from flatlands.inference.evidence import pool_evidence
from flatlands.inference.model_folder import LoadedModel, load_model
from flatlands.inference.onnx_runtime import RUNTIMES, onnx_generator
from flatlands.methods.base import CompletionMethod
from flatlands.methods.registry import register_method


def default_device(runtime: str = "torch") -> torch.device:
    """CUDA when available and the runtime is PyTorch, else the CPU (ONNX Runtime runs
    there)."""
    return torch.device("cuda" if runtime == "torch" and torch.cuda.is_available() else "cpu")


class LearnedMethod(CompletionMethod):
    """A trained network of one model family (subclasses set :attr:`name`).

    Args:
        model: the loaded model (its family must be :attr:`name`).
        batch_size: observations per forward pass.
        device: where the network runs (default: :func:`default_device`).
        runtime: ``"torch"`` runs the network in PyTorch; ``"onnx"`` exports it once
            (cached) and runs it in ONNX Runtime on the CPU
            (:mod:`flatlands.inference.onnx_runtime`); same outputs within 1e-4.
    """

    needs_checkpoint: ClassVar[bool] = True

    def __init__(
        self, model: LoadedModel, batch_size: int = 32,
        device: str | torch.device | None = None, runtime: str = "torch",
    ) -> None:
        if model.family.name != self.name:
            raise ValueError(f"checkpoint {model.folder} holds a {model.family.name!r} model, "
                             f"not {self.name!r}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.model = model
        self.batch_size = batch_size
        self.device = torch.device(device) if device is not None else default_device(runtime)
        for module in model.modules.values():
            module.to(self.device).eval()
        self.runtime = runtime
        self.network = self._network(model, runtime)

    def _network(self, model: LoadedModel, runtime: str) -> Callable[..., torch.Tensor]:
        """The generator in the chosen runtime (the torch module, or its ONNX graph)."""
        if runtime not in RUNTIMES:
            raise ValueError(f"runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
        if runtime == "torch":
            return model.generator
        if self.device.type != "cpu":
            raise ValueError(f"--runtime onnx runs on the CPU, not on {self.device}")
        return onnx_generator(model)

    def settings(self) -> dict[str, Any]:
        """The runtime, when it is not PyTorch (its outputs agree within 1e-4)."""
        return {"runtime": self.runtime} if self.runtime != "torch" else {}

    @classmethod
    def from_checkpoint(cls, path: Path, **options: Any) -> LearnedMethod:
        """Load a model folder, or a run folder's ``best/`` (else ``last/``)."""
        device = options.pop("device", None)
        device = torch.device(device) if device is not None else default_device(
            options.get("runtime", "torch"))
        return cls(load_model(path, device=device), device=device, **options)

    @property
    def resolution(self) -> int:
        """The model's working resolution r."""
        return self.model.resolution

    @torch.no_grad()
    def predict(
        self, observed_floor: np.ndarray, unobserved: np.ndarray, samples: int,
        seeds: np.ndarray,
    ) -> np.ndarray:
        """Floor probability at the model resolution.

        Args:
            observed_floor, unobserved: bool ``(N, H, W)``, ``H`` a multiple of r.
            samples, seeds: unused (deterministic).

        Returns:
            float32 ``(N, 1, r, r)`` in [0, 1].
        """
        height, width = observed_floor.shape[-2:]
        if height != width or height % self.resolution:
            raise ValueError(f"evidence of {height} x {width} does not pool to the model's "
                             f"{self.resolution} x {self.resolution}")
        factor = height // self.resolution
        generator = self.network
        outputs: list[np.ndarray] = []
        for start in range(0, observed_floor.shape[0], self.batch_size):
            chunk = slice(start, start + self.batch_size)
            observed_r, unobserved_r = pool_evidence(
                torch.from_numpy(np.ascontiguousarray(observed_floor[chunk]))[:, None],
                torch.from_numpy(np.ascontiguousarray(unobserved[chunk]))[:, None], factor,
            )
            probability = self.model.family.predict(
                generator, observed_r.float().to(self.device), unobserved_r.float().to(self.device)
            )
            outputs.append(probability.float().cpu().numpy())
        if not outputs:
            return np.zeros((0, 1, self.resolution, self.resolution), dtype=np.float32)
        return np.concatenate(outputs).astype(np.float32, copy=False)


@register_method
class UNetMethod(LearnedMethod):
    """U-Net (GroupNorm) trained with masked BCE; sigmoid, threshold 0.5, clamp."""

    name = "unet"


@register_method
class PConvUNetMethod(LearnedMethod):
    """PConv-UNet (partial convolutions, valid = observed) trained with masked BCE."""

    name = "pconv_unet"


@register_method
class LamaMethod(LearnedMethod):
    """LaMa (Fourier-convolution generator, adversarial training); one completion."""

    name = "lama"
