"""The four naive baselines: All-Obstacle, All-Floor, NN propagation, Uniform random."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from flatlands.methods.base import CompletionMethod
from flatlands.methods.registry import register_method


@register_method
class AllObstacle(CompletionMethod):
    """Predicts non-floor on every unobserved cell (the "no-fill" baseline)."""

    name = "all_obstacle"

    def predict(self, observed_floor, unobserved, samples, seeds):
        return np.zeros((observed_floor.shape[0], 1, *observed_floor.shape[1:]), dtype=bool)


@register_method
class AllFloor(CompletionMethod):
    """Predicts floor on every unobserved cell."""

    name = "all_floor"

    def predict(self, observed_floor, unobserved, samples, seeds):
        return np.ones((observed_floor.shape[0], 1, *observed_floor.shape[1:]), dtype=bool)


@register_method
class NearestNeighbourPropagation(CompletionMethod):
    """Each unobserved cell takes the label (F_obs) of the nearest cell outside U.

    Nearest is by Euclidean distance between cell centres (exact distance transform);
    ties are broken by SciPy's distance transform. A map with no cell outside U is all
    non-floor.
    """

    name = "nn_propagation"

    def predict(self, observed_floor, unobserved, samples, seeds):
        out = np.zeros((observed_floor.shape[0], 1, *observed_floor.shape[1:]), dtype=bool)
        for i, (evidence, hidden) in enumerate(zip(observed_floor, unobserved, strict=True)):
            if hidden.all():
                continue
            rows, cols = ndimage.distance_transform_edt(
                hidden, return_distances=False, return_indices=True
            )
            out[i, 0] = evidence[rows, cols]
        return out


@register_method
class UniformRandom(CompletionMethod):
    """Each unobserved cell is floor with probability 0.5, independently per sample."""

    name = "uniform_random"
    stochastic = True

    def predict(self, observed_floor, unobserved, samples, seeds):
        shape = (samples, *observed_floor.shape[1:])
        return np.stack([np.random.default_rng(int(s)).random(shape) < 0.5 for s in seeds])
