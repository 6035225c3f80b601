"""Data-parallel training under ``torchrun`` (PyTorch DDP).

``torchrun --nproc_per_node G ...`` sets ``RANK``, ``WORLD_SIZE`` and ``LOCAL_RANK``;
:func:`setup` joins the process group (NCCL on CUDA, gloo on the CPU). Every rank draws the
same seeded global batch per step and keeps its contiguous slice (:func:`rank_slice`), so
world sizes 1 and G see the same global batch; with the per-observation loss
normalisation and equal slices, DDP's gradient averaging equals single-process training
on the global batch. Rank 0 writes checkpoints and logs and runs validation.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel

from flatlands.training import TrainingWarning


@dataclass(frozen=True)
class DistributedContext:
    """Where this process stands.

    Attributes:
        rank: global rank (0 when not distributed).
        world_size: number of processes (1 when not distributed).
        local_rank: rank on this machine (selects the GPU).
        device: this process's device.
        owns_group: whether :func:`setup` created the process group (so :func:`cleanup`
            destroys it).
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    owns_group: bool = False

    @property
    def distributed(self) -> bool:
        """More than one process."""
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0 (writes checkpoints and logs, validates)."""
        return self.rank == 0


def _default_device(local_rank: int) -> torch.device:
    if torch.cuda.is_available():
        return torch.device("cuda", local_rank % torch.cuda.device_count())
    return torch.device("cpu")


def setup(device: str | torch.device | None = None) -> DistributedContext:
    """Join the ``torchrun`` process group if the environment says so.

    Args:
        device: ``None`` picks ``cuda:LOCAL_RANK`` when CUDA is available, else the CPU;
            ``"cuda"`` without an index also takes ``LOCAL_RANK``.

    Returns:
        the context; a single process without ``WORLD_SIZE > 1`` gets rank 0 of 1.
    """
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", str(rank)))
    if device is None:
        chosen = _default_device(local_rank)
    else:
        chosen = torch.device(device)
        if chosen.type == "cuda" and chosen.index is None:
            chosen = torch.device("cuda", local_rank % max(torch.cuda.device_count(), 1))
    if world_size <= 1:
        return DistributedContext(device=chosen)
    owns_group = False
    if not dist.is_initialized():
        if chosen.type == "cuda":
            torch.cuda.set_device(chosen)
        backend = "nccl" if chosen.type == "cuda" else "gloo"
        dist.init_process_group(backend=backend, init_method="env://", rank=rank,
                                world_size=world_size)
        owns_group = True
    return DistributedContext(rank=dist.get_rank(), world_size=dist.get_world_size(),
                              local_rank=local_rank, device=chosen, owns_group=owns_group)


def cleanup(context: DistributedContext, synchronize: bool = True) -> None:
    """Leave the process group if :func:`setup` created it.

    Args:
        synchronize: wait for every rank first (not after an error: the other ranks may
            never arrive).
    """
    if context.owns_group and dist.is_initialized():
        if synchronize:
            dist.barrier()
        dist.destroy_process_group()


def rank_slice(global_batch: int, context: DistributedContext) -> slice:
    """This rank's contiguous part of a global batch of ``global_batch`` observations.

    Raises:
        ValueError: the global batch does not split evenly over the ranks (unequal slices
            would break the equivalence with single-process training).
    """
    if global_batch % context.world_size:
        raise ValueError(f"global batch {global_batch} is not divisible by the world size "
                         f"{context.world_size}")
    size = global_batch // context.world_size
    return slice(context.rank * size, (context.rank + 1) * size)


def _has_batchnorm(module: nn.Module) -> bool:
    return any(isinstance(layer, nn.modules.batchnorm._BatchNorm) for layer in module.modules())


def wrap_modules(
    modules: Mapping[str, nn.Module], context: DistributedContext, *,
    find_unused_parameters: bool = False, sync_batchnorm: bool = True,
) -> dict[str, nn.Module]:
    """DDP-wrap every module with trainable parameters when distributed (else unchanged).

    With ``sync_batchnorm`` on CUDA, BatchNorm layers inside ``modules`` are replaced in
    place by SyncBatchNorm (same parameters and buffers, so optimizers and checkpoints are
    unaffected).
    """
    if not context.distributed:
        return dict(modules)
    device_ids = [context.device.index] if context.device.type == "cuda" else None
    wrapped: dict[str, nn.Module] = {}
    for name, module in modules.items():
        if sync_batchnorm and _has_batchnorm(module):
            if context.device.type == "cuda":
                if isinstance(module, nn.modules.batchnorm._BatchNorm):
                    raise ValueError(f"module {name!r} is a bare BatchNorm layer; wrap it")
                nn.SyncBatchNorm.convert_sync_batchnorm(module)  # converts children in place
            elif context.is_main:
                warnings.warn(f"{name}: BatchNorm statistics are per process on "
                              f"{context.device.type} (SyncBatchNorm needs GPUs)",
                              TrainingWarning, stacklevel=2)
        if any(parameter.requires_grad for parameter in module.parameters()):
            wrapped[name] = DistributedDataParallel(
                module, device_ids=device_ids, find_unused_parameters=find_unused_parameters,
            )
        else:
            wrapped[name] = module
    return wrapped


def unwrap(module: nn.Module) -> nn.Module:
    """The module inside a DDP wrapper (or the module itself)."""
    return module.module if isinstance(module, DistributedDataParallel) else module


def mean_over_ranks(values: Mapping[str, float], context: DistributedContext) -> dict[str, float]:
    """Average logged scalars over the ranks (every rank must pass the same keys)."""
    if not context.distributed:
        return {key: float(value) for key, value in values.items()}
    keys = sorted(values)
    tensor = torch.tensor([float(values[key]) for key in keys], dtype=torch.float64,
                          device=context.device)
    dist.all_reduce(tensor)
    tensor /= context.world_size
    return dict(zip(keys, tensor.tolist(), strict=True))


def gather_objects(value: Any, context: DistributedContext) -> list[Any]:
    """Every rank's ``value``, by rank (a one-item list when not distributed)."""
    if not context.distributed:
        return [value]
    gathered: list[Any] = [None] * context.world_size
    dist.all_gather_object(gathered, value)
    return gathered


def broadcast_object(value: Any, context: DistributedContext) -> Any:
    """Rank 0's ``value`` on every rank."""
    if not context.distributed:
        return value
    holder: list[Any] = [value]
    dist.broadcast_object_list(holder, src=0)
    return holder[0]


def barrier(context: DistributedContext) -> None:
    """Wait for every rank (no-op when not distributed)."""
    if context.distributed:
        dist.barrier()

