"""The training configuration :class:`TrainConfig` with its ``paper`` and ``cpu`` presets.

Both presets run the same code path; only sizes differ (resolution, batch, steps, the
objective's model widths). A config is printable (``str``), a plain dict
(:meth:`TrainConfig.to_dict`) and saved next to every checkpoint.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any

from flatlands.grid import GRID_SIZE, pool_factor
from flatlands.observation import CONDITIONINGS

GRADIENT_CHECKPOINTING_FIELDS: tuple[str, ...] = ("gradient_checkpointing", "grad_checkpointing")
"""Model-config field names through which :attr:`TrainConfig.grad_checkpointing` is passed."""

MAX_SEED = 2**63 - 1
"""The largest seed, as ``flatlands train --seed`` allows (torch rejects seeds from 2**64; the
per-rank seeds the loop derives are 32-bit ``SeedSequence`` states, whatever the seed)."""





@dataclass(frozen=True)
class TrainConfig:
    """How one learned model is trained.

    Attributes:
        method: objective name (``unet``, ``pconv_unet``, ``lama``, ...).
        resolution: training side r (cells), a divisor of 256; inputs are area-pooled to it.
        batch_size: global batch (observations per optimisation step, over all processes).
        steps: optimisation steps; the cosine schedule decays the LR to 0 over them.
        lr: AdamW learning rate (every optimizer unless the objective overrides it).
        weight_decay: AdamW decoupled weight decay.
        betas: AdamW (beta1, beta2).
        seed: seeds python, NumPy and torch, the initialisation and the data order.
        val_every: validate every this many steps (and at the end); 0 disables it.
        val_batches: validation batches of ``batch_size``; None = the whole val split.
        log_every: append losses and LR to ``log.jsonl`` every this many steps.
        checkpoint_every: write ``last/`` every this many steps (and at the end).
        grad_checkpointing: activation checkpointing, passed to the model config when it has
            a ``gradient_checkpointing`` (or ``grad_checkpointing``) field.
        num_workers: DataLoader worker processes (0 = load in the training process).
        deterministic: deterministic cuDNN / cuBLAS kernels, so that a resumed GPU run is
            bit-identical too (CPU runs always are); slower on GPUs.
        sync_batchnorm: under multi-GPU DDP, BatchNorm layers become SyncBatchNorm, so their
            statistics are over the global batch as in single-process training (PyTorch
            has no CPU SyncBatchNorm: gloo runs keep per-process statistics).
        conditioning: what the model is told is unobserved (``paper``: U = V & ~O;
            ``open``: ~O on the whole canvas, as the front end gives); the loss stays on
            U & V.
        model: the objective's model config as a dict (its dataclass fields).
    """

    method: str
    resolution: int = GRID_SIZE
    batch_size: int = 64
    steps: int = 300_000
    lr: float = 1e-4
    weight_decay: float = 1e-2
    betas: tuple[float, float] = (0.9, 0.999)
    seed: int = 42
    val_every: int = 5_000
    val_batches: int | None = None
    log_every: int = 100
    checkpoint_every: int = 5_000
    grad_checkpointing: bool = False
    num_workers: int = 4
    deterministic: bool = False
    sync_batchnorm: bool = True
    conditioning: str = "paper"
    model: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        pool_factor(self.resolution)  # raises unless the resolution divides 256
        for name in ("batch_size", "steps", "log_every", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed must be an integer in [0, 2**63 - 1], got {self.seed}")
        if self.val_every < 0 or self.num_workers < 0:
            raise ValueError("val_every and num_workers must be >= 0")
        if self.val_batches is not None and self.val_batches < 1:
            raise ValueError(f"val_batches must be >= 1 or None, got {self.val_batches}")
        if self.lr <= 0 or self.weight_decay < 0:
            raise ValueError(f"need lr > 0 and weight_decay >= 0, got {self.lr}, "
                             f"{self.weight_decay}")
        if self.conditioning not in CONDITIONINGS:
            raise ValueError(f"conditioning must be one of {', '.join(CONDITIONINGS)}, got "
                             f"{self.conditioning!r}")
        object.__setattr__(self, "betas", tuple(float(beta) for beta in self.betas))
        object.__setattr__(self, "model", dict(self.model))

    @property
    def factor(self) -> int:
        """Pooling factor ``256 / resolution``."""
        return pool_factor(self.resolution)

    @classmethod
    def paper(cls, method: str, **overrides: Any) -> TrainConfig:
        """The paper's setting: 256 x 256, batch 64, 300k steps, the backbone's full size,
        activation checkpointing."""
        from flatlands.training.objective import get_objective

        objective = get_objective(method)
        values: dict[str, Any] = dict(
            method=method, resolution=GRID_SIZE, batch_size=64, steps=300_000,
            val_every=5_000, val_batches=None, log_every=100, checkpoint_every=5_000,
            grad_checkpointing=True, num_workers=8,
            model=objective.preset_model("paper"),
        )
        values.update(overrides)
        return cls(**values)

    @classmethod
    def cpu(cls, method: str, **overrides: Any) -> TrainConfig:
        """The CPU setting: 64 x 64 area-pooled inputs, batch 16, 3000 steps, small widths."""
        from flatlands.training.objective import get_objective

        objective = get_objective(method)
        values: dict[str, Any] = dict(
            method=method, resolution=64, batch_size=16, steps=3_000,
            val_every=250, val_batches=16, log_every=10, checkpoint_every=250,
            grad_checkpointing=False, num_workers=1,
            model=objective.preset_model("cpu"),
        )
        values.update(overrides)
        return cls(**values)

    @classmethod
    def preset(cls, name: str, method: str, **overrides: Any) -> TrainConfig:
        """``paper`` or ``cpu`` preset by name."""
        if name not in ("paper", "cpu"):
            raise ValueError(f"unknown preset {name!r}; choose paper or cpu")
        return getattr(cls, name)(method, **overrides)

    def replace(self, **changes: Any) -> TrainConfig:
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (``betas`` as a list)."""
        values = dataclasses.asdict(self)
        values["betas"] = list(self.betas)
        return json.loads(json.dumps(values))

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TrainConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        known = {item.name for item in dataclasses.fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"TrainConfig has no fields {sorted(unknown)}")
        values = dict(values)
        if "betas" in values:
            values["betas"] = tuple(values["betas"])
        return cls(**values)

    def __str__(self) -> str:
        return "TrainConfig " + json.dumps(self.to_dict(), indent=2)
