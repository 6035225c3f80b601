"""LaMa-Ensemble: independently trained LaMa members, one completion per member.

The paper trains four LaMa models that differ only in their seed (41-44) and returns one
output from each (K = 4): seed-level (epistemic) diversity, not posterior sampling. An
ensemble run folder holds one LaMa training run per member::

    RUN/member_41/   (a ``flatlands train --method lama --seed 41`` run: best/, last/)
    RUN/member_42/
    ...

Sample ``k`` of an observation is member ``k mod M``'s prediction, so K = M gives one
completion per member and larger K repeats them; the per-observation seeds play no part.

Inference runs the members batched rather than one after another: their parameters and
buffers are stacked along a new leading axis (:func:`torch.func.stack_module_state`) and
one generator forward is vectorised over that axis with :func:`torch.vmap` of
:func:`torch.func.functional_call` (the FFT, reflect padding, BatchNorm in eval mode and
transposed convolutions all have batching rules).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import Tensor, nn
from torch.func import functional_call, stack_module_state

from flatlands.inference.evidence import model_input, pool_evidence
from flatlands.inference.model_folder import load_model
from flatlands.inference.onnx_runtime import RUNTIMES, onnx_logit_network
from flatlands.methods.base import CompletionMethod
from flatlands.methods.learned import default_device
from flatlands.methods.registry import register_method

MEMBER_SEEDS: tuple[int, ...] = (41, 42, 43, 44)
"""The paper's member seeds."""

MEMBER_PREFIX = "member_"
"""Member folders inside an ensemble run are ``member_<seed>``."""

MEMBER_METHOD = "lama"
"""The training method of every member."""


def member_folder(run: str | Path, seed: int) -> Path:
    """Where the member trained with ``seed`` lives in the ensemble run ``run``."""
    return Path(run) / f"{MEMBER_PREFIX}{int(seed)}"


def member_folders(run: str | Path) -> list[Path]:
    """The member folders of ``run`` (``member_*`` directories), sorted by name.

    Raises:
        FileNotFoundError: ``run`` has no member folder.
    """
    run = Path(run)
    folders = sorted(path for path in run.glob(f"{MEMBER_PREFIX}*") if path.is_dir())
    if not folders:
        raise FileNotFoundError(
            f"{run} holds no {MEMBER_PREFIX}* folders (one LaMa training run per member)"
        )
    return folders


@register_method
class LamaEnsemble(CompletionMethod):
    """M LaMa generators of one architecture, evaluated in one vectorised forward.

    Args:
        members: the M >= 1 generators (:class:`~flatlands.networks.lama.LamaGenerator`
            or any modules of one architecture mapping ``[F_obs, U]`` to floor logits).
        resolution: the members' working side r; evidence is pooled to r x r with
            :func:`~flatlands.inference.evidence.pool_evidence` (as in training).
        batch_size: observations per vectorised forward (each runs all needed members).
        device: where the members run (default: CUDA when available, else the CPU).
        runtime: ``"torch"`` (the vectorised forward) or ``"onnx"``: each member exported
            once (cached) and run by ONNX Runtime on the CPU, one after another.
    """

    name: ClassVar[str] = "lama_ensemble"
    stochastic: ClassVar[bool] = True
    needs_checkpoint: ClassVar[bool] = True

    def __init__(
        self, members: Sequence[nn.Module], resolution: int, batch_size: int = 32,
        device: str | torch.device | None = None, runtime: str = "torch",
    ) -> None:
        if not members:
            raise ValueError("an ensemble needs at least one member")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        configs = {repr(getattr(member, "config", None)) for member in members}
        if len(configs) > 1:
            raise ValueError(f"ensemble members differ in architecture: {sorted(configs)}")
        self.device = torch.device(device) if device is not None else default_device(runtime)
        self.resolution = int(resolution)
        self.batch_size = int(batch_size)
        members = [member.to(self.device).eval() for member in members]
        with torch.no_grad():
            parameters, buffers = stack_module_state(members)
        self.parameters = {key: value.detach() for key, value in parameters.items()}
        self.buffers = buffers
        # a weightless copy whose forward runs on the stacked weights
        self._template = copy.deepcopy(members[0]).to("meta")
        if runtime not in RUNTIMES:
            raise ValueError(f"runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
        if runtime == "onnx" and self.device.type != "cpu":
            raise ValueError(f"--runtime onnx runs on the CPU, not on {self.device}")
        self.runtime = runtime
        self._onnx_members = [onnx_logit_network(member, MEMBER_METHOD, self.resolution)
                              for member in members] if runtime == "onnx" else []

    def settings(self) -> dict[str, Any]:
        """The runtime, when it is not PyTorch (its outputs agree within 1e-4)."""
        return {"runtime": self.runtime} if self.runtime != "torch" else {}

    @property
    def size(self) -> int:
        """M, the number of members."""
        return next(iter(self.parameters.values())).shape[0]

    @classmethod
    def from_checkpoint(cls, path: str | Path, **options: Any) -> LamaEnsemble:
        """Load every ``path/member_*`` (a LaMa run or model folder) with
        :func:`~flatlands.inference.model_folder.load_model`; ``options`` are ``batch_size``,
        ``device`` and ``runtime``.

        Raises:
            FileNotFoundError: no member folder.
            ValueError: a member is not a LaMa model, or the members' resolutions differ.
        """
        device = options.pop("device", None)
        device = torch.device(device) if device is not None else default_device(
            options.get("runtime", "torch"))
        loaded = [load_model(folder, device=device) for folder in member_folders(path)]
        for model in loaded:
            if model.family.name != MEMBER_METHOD:
                raise ValueError(
                    f"{model.folder} holds a {model.family.name!r} model, not {MEMBER_METHOD!r}"
                )
        resolutions = {model.resolution for model in loaded}
        if len(resolutions) > 1:
            raise ValueError(f"ensemble members were trained at different resolutions "
                             f"{sorted(resolutions)}")
        return cls([model.generator for model in loaded], resolutions.pop(), device=device,
                   **options)

    def _forward(self, parameters: dict[str, Tensor], buffers: dict[str, Tensor],
                 network_input: Tensor) -> Tensor:
        return functional_call(self._template, (parameters, buffers), (network_input,))

    def member_probabilities(
        self, observed_floor: Tensor, unobserved: Tensor, members: int | None = None
    ) -> Tensor:
        """Floor probabilities of the first ``members`` members (all by default).

        Args:
            observed_floor, unobserved: evidence at the members' resolution, bool or float
                in {0, 1}, ``(N, 1, r, r)`` or ``(N, r, r)``.
            members: how many members to run (1 <= members <= M).

        Returns:
            float32 ``(members, N, 1, r, r)``: member ``m``'s ``sigmoid(logits)``.
        """
        count = self.size if members is None else int(members)
        if not 1 <= count <= self.size:
            raise ValueError(f"members must lie in [1, {self.size}], got {count}")
        parameters = {key: value[:count] for key, value in self.parameters.items()}
        buffers = {key: value[:count] for key, value in self.buffers.items()}
        network_input = model_input(observed_floor, unobserved).to(self.device)
        if self._onnx_members:
            logits = torch.stack([member(network_input)
                                  for member in self._onnx_members[:count]])
            return torch.sigmoid(logits.float())
        with torch.no_grad():
            logits = torch.vmap(self._forward, in_dims=(0, 0, None))(
                parameters, buffers, network_input
            )
        return torch.sigmoid(logits.float())

    def predict(
        self,
        observed_floor: np.ndarray,
        unobserved: np.ndarray,
        samples: int,
        seeds: np.ndarray,
    ) -> np.ndarray:
        """Sample ``k`` is member ``k mod M``'s floor probability at the members' resolution.

        Args:
            observed_floor, unobserved: bool ``(N, H, W)``, ``H`` and ``W`` multiples of r.
            samples: K.
            seeds: unused (the members, not the seeds, make the samples differ).

        Returns:
            float32 ``(N, K, r, r)`` floor probabilities (thresholded and clamped by the base
            class).
        """
        height, width = observed_floor.shape[-2:]
        if height != width or height % self.resolution:
            raise ValueError(
                f"evidence of size {height} x {width} is not a square multiple of the "
                f"members' resolution {self.resolution}"
            )
        observed_r, unobserved_r = pool_evidence(
            torch.from_numpy(np.ascontiguousarray(observed_floor)),
            torch.from_numpy(np.ascontiguousarray(unobserved)),
            height // self.resolution,
        )
        used = min(samples, self.size)
        member_of_sample = torch.arange(samples) % self.size
        outputs = [np.zeros((0, samples, self.resolution, self.resolution), np.float32)]
        for start in range(0, observed_r.shape[0], self.batch_size):
            chunk = slice(start, start + self.batch_size)
            probabilities = self.member_probabilities(observed_r[chunk], unobserved_r[chunk], used)
            outputs.append(probabilities[member_of_sample, :, 0].transpose(0, 1).cpu().numpy())
        return np.concatenate(outputs)


__all__ = [
    "MEMBER_METHOD",
    "MEMBER_SEEDS",
    "LamaEnsemble",
    "member_folder",
    "member_folders",
]
