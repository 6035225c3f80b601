"""PyTorch access to FlatLands observations: :class:`FlatLandsDataset`.

Each item is a dict of tensors that the default ``collate_fn`` batches::

    observed_floor  torch.bool (H, W)   F_obs, the evidence a model sees
    unobserved      torch.bool (H, W)   U, where a model must complete
    floor           torch.bool (H, W)   F*, ground truth
    valid           torch.bool (H, W)   V, where a label is defined
    eval_mask       torch.bool (H, W)   M_eval = U & V, where scores are taken
    index           int                 position in the dataset (a tensor (B,) once batched)
    obs_id          str                 the observation id (a list of B once batched)

The tensors share memory with the observation's maps (no copy; the default collate copies
into the batch). For an in-memory list of observations at full resolution that means an
item aliases the list's arrays: copy an item before changing it in place.

``H = W = resolution``; a pooled resolution is the canonical map area-pooled by the
integer factor ``256 / resolution`` with :meth:`Observation.pooled`, which re-establishes
the SPEC §2 invariants in the SPEC order (V, F*, O pooled and binarised at >= 0.5; F* &= V;
O &= V; F_obs = F* & O; U = V & ~O). A pooled map may have an empty M_eval; scoring is
always done on the canonical grid.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from flatlands.errors import FlatLandsDataError
from flatlands.grid import GRID_SIZE, pool_factor
from flatlands.io.data import open_observations
from flatlands.observation import Observation

TENSOR_MAPS: tuple[str, ...] = ("observed_floor", "unobserved", "floor", "valid", "eval_mask")
"""The bool ``(H, W)`` tensors of an item."""


def _selected(observations: Sequence[Observation], split: str | None) -> list[int]:
    """Indices of ``observations`` in ``split`` (``unsplit``: no split), from ``.entries``
    when the sequence lists them (no map decoded), else from the observations."""
    entries = getattr(observations, "entries", None)
    if entries is not None:
        splits = [entry.split for entry in entries]
    else:
        splits = [obs.split for obs in observations]
    wanted = None if split == "unsplit" else ("val" if split == "validation" else split)
    return [i for i, value in enumerate(splits) if value == wanted]


def _as_tensor(values: np.ndarray) -> torch.Tensor:
    """A bool tensor sharing the map's memory (maps read from a store or a release are
    fresh arrays); read-only arrays are copied, since torch tensors are always writable."""
    values = np.asarray(values, dtype=np.bool_)
    return torch.from_numpy(values if values.flags.writeable else values.copy())


class FlatLandsDataset(Dataset):
    """FlatLands observations as a map-style PyTorch dataset (items: see the module doc).

    Args:
        path_or_observations: a store folder, release folder or release zip (opened with
            :func:`flatlands.io.data.open_observations`), or an already opened sequence
            of :class:`Observation` (a store, a release, a list).
        split: ``train``, ``val``, ``test``, ``unsplit`` or None for all.
        resolution: side of the returned maps; an integer divisor of 256.
        ood_sources: source names declared OOD (paths only; see ``open_observations``).
        skip_invalid: paths to releases only: leave out observations whose folder or
            metadata is bad. Maps are checked when an item is read, and a bad one raises
            :class:`FlatLandsDataError` there: pack the release (``flatlands pack
            --skip-invalid``) to drop every bad observation up front.

    Attributes:
        observations: the underlying sequence.
        resolution: ``H = W`` of every map.
        factor: the pooling factor ``256 / resolution``.

    Raises:
        ValueError: ``resolution`` does not divide 256.
    """

    def __init__(
        self,
        path_or_observations: str | os.PathLike[str] | Sequence[Observation],
        *,
        split: str | None = None,
        resolution: int = GRID_SIZE,
        ood_sources: Iterable[str] | None = None,
        skip_invalid: bool = False,
    ) -> None:
        self.factor = pool_factor(resolution)
        self.resolution = resolution
        if isinstance(path_or_observations, str | os.PathLike):
            self.observations: Sequence[Observation] = open_observations(
                Path(path_or_observations), split=split, ood_sources=ood_sources,
                skip_invalid=skip_invalid,
            )
            self._indices: list[int] | None = None
        else:
            self.observations = path_or_observations
            self._indices = None if split is None else _selected(path_or_observations, split)

    def __len__(self) -> int:
        return len(self.observations) if self._indices is None else len(self._indices)

    def _position(self, index: int) -> int:
        if not -len(self) <= index < len(self):
            raise IndexError(f"item {index} out of range for {len(self)}")
        return index % len(self)

    def observation(self, index: int) -> Observation:
        """Item ``index`` as an :class:`Observation` at the dataset's resolution."""
        index = self._position(index)
        obs = self.observations[index if self._indices is None else self._indices[index]]
        if obs.floor.shape != (GRID_SIZE, GRID_SIZE):
            raise FlatLandsDataError(
                obs.obs_id, f"maps are {obs.floor.shape}, expected the canonical "
                            f"{GRID_SIZE} x {GRID_SIZE}"
            )
        return obs.pooled(self.factor)

    def __getitem__(self, index: int) -> dict[str, Any]:
        """Item ``index``: bool ``(H, W)`` tensors of :data:`TENSOR_MAPS`, ``index``, ``obs_id``."""
        index = self._position(index)
        obs = self.observation(index)
        item: dict[str, Any] = {name: _as_tensor(getattr(obs, name)) for name in TENSOR_MAPS}
        item["index"] = index
        item["obs_id"] = obs.obs_id
        return item
