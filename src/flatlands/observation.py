"""The FlatLands observation: four aligned binary maps plus metadata (SPEC §2).

Maps are bool arrays ``(H, W)`` (canonical ``256 x 256``):

- ``floor`` (F*): traversable floor, ground truth;
- ``valid`` (V): cells where the scene defines a label;
- ``observed_floor`` (F_obs): floor cells the camera sees (F* & O);
- ``unobserved`` (U): valid cells the camera does not see (V & ~O).

Models see only ``(observed_floor, unobserved)``; they are scored on
``eval_mask = unobserved & valid``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flatlands.errors import InvariantError
from flatlands.grid import GRID_SIZE, area_pool_binary

MAP_NAMES: tuple[str, ...] = ("floor", "valid", "observed_floor", "unobserved")
"""The four maps, in the order the packed store and the dataset stack them."""


def check_invariants(
    floor: np.ndarray,
    valid: np.ndarray,
    observed_floor: np.ndarray,
    unobserved: np.ndarray,
    name: str = "observation",
) -> None:
    """Check the SPEC §2 invariants on one observation's maps.

    Args:
        floor, valid, observed_floor, unobserved: bool arrays ``(H, W)`` of one shape.
        name: how the observation is named in the error (an id or a path).

    Raises:
        InvariantError: naming ``name`` and the first rule broken.
    """
    maps = {"floor": floor, "valid": valid, "observed_floor": observed_floor,
            "unobserved": unobserved}
    for map_name, values in maps.items():
        if not isinstance(values, np.ndarray) or values.dtype != np.bool_:
            raise InvariantError(name, f"map {map_name} must be a bool numpy array")
        if values.ndim != 2 or values.shape != floor.shape:
            raise InvariantError(
                name, f"map {map_name} has shape {values.shape}, expected {floor.shape} (2-D)"
            )
    if (observed_floor & ~floor).any():
        raise InvariantError(name, "F_obs <= F* violated: observed floor outside the floor map")
    if (observed_floor & ~valid).any():
        raise InvariantError(name, "F_obs <= V violated: observed floor outside the valid mask")
    if (unobserved & ~valid).any():
        raise InvariantError(name, "U <= V violated: unobserved cells outside the valid mask")
    if (observed_floor & unobserved).any():
        raise InvariantError(name, "F_obs & U = empty violated: a cell is observed and unobserved")
    if not (unobserved & valid).any():
        raise InvariantError(name, "M_eval = U & V is empty: nothing to evaluate")


@dataclass
class Observation:
    """One FlatLands observation.

    Attributes:
        obs_id: unique id (the release folder name without ``obs_``, or ``global_id``).
        floor, valid, observed_floor, unobserved: bool ``(H, W)`` maps (see module doc).
        metadata: the ``metadata.json`` content (sections ``observation``, ``scene``,
            ``provenance``, ``crop``), possibly partial.
        split: ``train``, ``val`` or ``test``; ``None`` when unknown.
        source: source data set name (e.g. ``ScanNet``), ``"unknown"`` when absent.
        ood: whether the source is declared out-of-distribution (test-only).
    """

    obs_id: str
    floor: np.ndarray
    valid: np.ndarray
    observed_floor: np.ndarray
    unobserved: np.ndarray
    metadata: Mapping[str, Any] = field(default_factory=dict)
    split: str | None = None
    source: str = "unknown"
    ood: bool = False

    def check(self) -> None:
        """Raise :class:`InvariantError` if any SPEC §2 invariant is violated."""
        check_invariants(self.floor, self.valid, self.observed_floor, self.unobserved,
                         name=self.obs_id)

    @property
    def eval_mask(self) -> np.ndarray:
        """M_eval = U & V, bool ``(H, W)``."""
        return eval_mask(self.unobserved, self.valid)

    @property
    def observed(self) -> np.ndarray:
        """Observed footprint O = V & ~U (valid cells the camera sees), bool ``(H, W)``."""
        return self.valid & ~self.unobserved

    def stacked(self) -> np.ndarray:
        """The four maps stacked in :data:`MAP_NAMES` order, bool ``(4, H, W)``."""
        return np.stack([getattr(self, name) for name in MAP_NAMES])

    def pooled(self, factor: int) -> Observation:
        """Area-pool the maps by ``factor`` and re-establish the invariants (SPEC §2 order).

        V, F* and O are pooled and binarised at >= 0.5; then F* &= V, O &= V,
        F_obs = F* & O, U = V & ~O. The result may have an empty M_eval; it is not checked.
        """
        if factor == 1:
            return self
        valid = area_pool_binary(self.valid, factor)
        floor = area_pool_binary(self.floor, factor) & valid
        observed = area_pool_binary(self.observed, factor) & valid
        return Observation(
            obs_id=self.obs_id, floor=floor, valid=valid, observed_floor=floor & observed,
            unobserved=valid & ~observed, metadata=self.metadata, split=self.split,
            source=self.source, ood=self.ood,
        )


def eval_mask(unobserved: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """M_eval = U & V (SPEC §2); any matching shapes, bool."""
    return np.logical_and(unobserved, valid)



CONDITIONINGS: tuple[str, ...] = ("paper", "open")
"""What a model is told is unobserved: ``paper`` U = V & ~O (the benchmark's, which traces
the building's outline V), ``open`` U' = ~O on the whole canvas (what a robot's front end
gives, which has no V). M_eval and every metric stay U & V in both."""


def model_unobserved(unobserved: np.ndarray, valid: np.ndarray,
                     conditioning: str = "paper") -> np.ndarray:
    """The unobserved mask a model is given under ``conditioning`` (:data:`CONDITIONINGS`).

    The observed cells are O = V & ~U, so the open mask is ~O = U | ~V; F_obs is unchanged
    (it is empty outside V).

    Args:
        unobserved: U, bool ``(..., H, W)``.
        valid: V, bool, same shape.
        conditioning: ``paper`` or ``open``.

    Returns:
        bool, same shape: U (paper) or U | ~V (open).

    Raises:
        ValueError: an unknown conditioning.
    """
    if conditioning == "paper":
        return np.asarray(unobserved, dtype=bool)
    if conditioning == "open":
        return np.asarray(unobserved, dtype=bool) | ~np.asarray(valid, dtype=bool)
    raise ValueError(f"unknown conditioning {conditioning!r}; one of {', '.join(CONDITIONINGS)}")

def assemble_completion(
    observed_floor: np.ndarray, unobserved: np.ndarray, prediction: np.ndarray
) -> np.ndarray:
    """Hard clamp (SPEC §2): F_comp = F_obs | (U & (F_hat >= 0.5)).

    Args:
        observed_floor: bool ``(N, H, W)`` (or ``(H, W)``).
        unobserved: bool, same shape as ``observed_floor``.
        prediction: floor probability or bool, ``(N, K, H, W)`` for ``(N, H, W)`` evidence
            (or the evidence's own shape); float values are thresholded at 0.5.

    Returns:
        bool completions with the shape of ``prediction``; cells outside U take the evidence.
    """
    prediction = np.asarray(prediction)
    predicted_floor = prediction if prediction.dtype == np.bool_ else prediction >= 0.5
    evidence, mask = np.asarray(observed_floor, bool), np.asarray(unobserved, bool)
    if prediction.ndim == evidence.ndim + 1:
        # K axis just before (H, W), so (H, W) evidence with (K, H, W) also lines up
        evidence, mask = evidence[..., None, :, :], mask[..., None, :, :]
    elif prediction.ndim != evidence.ndim:
        raise ValueError(
            f"prediction of shape {prediction.shape} does not match evidence {evidence.shape}"
        )
    return evidence | (mask & predicted_floor)


def blank_canvas() -> np.ndarray:
    """An all-False canonical map, bool ``(256, 256)``."""
    return np.zeros((GRID_SIZE, GRID_SIZE), dtype=bool)
