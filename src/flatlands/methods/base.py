"""The one completion interface every method implements (STYLE: the evaluator never
special-cases a method).

A method receives a batch of evidence ``(observed_floor, unobserved)``, bool
``(N, H, W)``, a sample count K and per-observation seeds, and returns K binary
completions ``(N, K, H, W)`` that are already clamped to the evidence
(F_comp = F_obs | (U & F_hat)). Subclasses implement :meth:`CompletionMethod.predict`
only; clamping, broadcasting of deterministic outputs to K samples and nearest
upsampling from a pooled working resolution happen here.
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from flatlands.grid import upsample_nearest
from flatlands.observation import assemble_completion


def observation_seed(base_seed: int, obs_id: str) -> int:
    """A 63-bit seed for one observation from a run seed and the observation id.

    Seeding by id makes every observation's samples independent of batch size, order and
    resumption.
    """
    digest = hashlib.blake2b(f"{int(base_seed)}:{obs_id}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 1


def resolve_seeds(seed: int | Sequence[int] | np.ndarray, count: int) -> np.ndarray:
    """Per-observation seeds, int64 ``(count,)``: a sequence is used as is (length checked);
    an int ``s`` gives ``observation_seed(s, str(i))`` for batch position ``i``."""
    if np.ndim(seed) == 0:
        return np.array([observation_seed(int(seed), str(i)) for i in range(count)], np.int64)
    seeds = np.asarray(seed, dtype=np.int64)
    if seeds.shape != (count,):
        raise ValueError(f"expected {count} seeds (one per observation), got shape {seeds.shape}")
    return seeds


class CompletionMethod(ABC):
    """Base class of the completion methods.

    Class attributes:
        name: registry name (e.g. ``all_floor``).
        stochastic: whether different seeds give different samples.
        needs_checkpoint: whether :func:`flatlands.methods.create_method` requires one.
        sampler_options: the sampler options its constructor takes.
    """

    name: ClassVar[str] = ""
    stochastic: ClassVar[bool] = False
    needs_checkpoint: ClassVar[bool] = False
    sampler_options: ClassVar[tuple[str, ...]] = ()
    """Constructor options that change the sampler (``steps``, ``guidance``), if any."""

    def settings(self) -> dict[str, object]:
        """The options that determine the samples beyond name, checkpoint, K and seed."""
        return {}

    def settings_label(self) -> str:
        """Row-label suffix naming the settings that differ from the method's defaults
        (empty when all are the defaults)."""
        return ""

    def complete(
        self,
        observed_floor: np.ndarray,
        unobserved: np.ndarray,
        samples: int = 1,
        seed: int | Sequence[int] | np.ndarray = 0,
    ) -> np.ndarray:
        """Return K clamped binary completions.

        Args:
            observed_floor: F_obs, bool ``(N, H, W)``.
            unobserved: U, bool ``(N, H, W)``.
            samples: K >= 1.
            seed: one seed per observation ``(N,)``, or an int for the whole batch.

        Returns:
            bool ``(N, K, H, W)``; equal to the evidence outside U.
        """
        return self._complete(observed_floor, unobserved, samples, seed)[0]

    def complete_with_probability(
        self,
        observed_floor: np.ndarray,
        unobserved: np.ndarray,
        samples: int = 1,
        seed: int | Sequence[int] | np.ndarray = 0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """K clamped completions and the floor probability they carry.

        The probability is the mean of the K completions, except for a method whose
        prediction is one continuous map (a deterministic learned method: its sigmoid
        before the 0.5 threshold), which gives that map itself; observed cells take the
        evidence (1 on F_obs, 0 elsewhere outside U). A naive rule is as certain as it is.

        Returns:
            ``(completions, probability)``: bool ``(N, K, H, W)`` as :meth:`complete`, and
            float32 ``(N, H, W)`` in [0, 1].
        """
        completions, single = self._complete(observed_floor, unobserved, samples, seed)
        if single is None:
            return completions, completions.mean(axis=1, dtype=np.float64).astype(np.float32)
        unobserved = np.asarray(unobserved, dtype=bool)
        probability = np.where(unobserved, np.clip(single, 0.0, 1.0),
                               np.asarray(observed_floor, dtype=np.float32))
        return completions, probability.astype(np.float32)

    def _complete(
        self, observed_floor: np.ndarray, unobserved: np.ndarray, samples: int,
        seed: int | Sequence[int] | np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The completions, and the prediction itself (float32 ``(N, H, W)``) when it is
        one continuous map, else None."""
        observed_floor = np.asarray(observed_floor, dtype=bool)
        unobserved = np.asarray(unobserved, dtype=bool)
        if observed_floor.ndim != 3 or observed_floor.shape != unobserved.shape:
            raise ValueError(
                f"evidence must be two (N, H, W) arrays of one shape, got "
                f"{observed_floor.shape} and {unobserved.shape}"
            )
        if samples < 1:
            raise ValueError(f"samples (K) must be >= 1, got {samples}")
        count, height, width = observed_floor.shape
        seeds = resolve_seeds(seed, count)
        prediction = np.asarray(self.predict(observed_floor, unobserved, samples, seeds))
        if prediction.ndim != 4 or prediction.shape[0] != count or prediction.shape[1] not in (
            1, samples
        ):
            raise ValueError(
                f"{self.name}.predict returned shape {prediction.shape}, expected "
                f"({count}, 1 or {samples}, h, w)"
            )
        if prediction.shape[-2:] != (height, width):
            factor = height // prediction.shape[-2]
            if factor * prediction.shape[-2] != height or factor * prediction.shape[-1] != width:
                raise ValueError(
                    f"{self.name}.predict returned maps {prediction.shape[-2:]} that do not "
                    f"divide the evidence size {(height, width)}"
                )
            prediction = upsample_nearest(prediction, factor)
        continuous = prediction.shape[1] == 1 and prediction.dtype != np.bool_
        single = prediction[:, 0].astype(np.float32) if continuous else None
        if prediction.shape[1] != samples:
            prediction = np.broadcast_to(prediction, (count, samples, height, width))
        return assemble_completion(observed_floor, unobserved, prediction), single

    @abstractmethod
    def predict(
        self,
        observed_floor: np.ndarray,
        unobserved: np.ndarray,
        samples: int,
        seeds: np.ndarray,
    ) -> np.ndarray:
        """Predict floor for a batch (before clamping).

        Args:
            observed_floor, unobserved: bool ``(N, H, W)``.
            samples: K.
            seeds: int64 ``(N,)``, one per observation.

        Returns:
            bool or floor-probability float ``(N, K, h, w)`` or ``(N, 1, h, w)`` (a
            deterministic output, repeated K times), with ``h`` dividing ``H``.
        """
