"""Tests for the naive baselines against hand-worked cases and a brute-force reference."""

import numpy as np
import pytest

from flatlands.methods import create_method, method_classes
from flatlands.methods.naive import NearestNeighbourPropagation, UniformRandom

NAIVE_NAMES = ["all_obstacle", "all_floor", "nn_propagation", "uniform_random"]


def random_evidence(rng, count, size):
    """Disjoint F_obs and U, bool ``(count, size, size)``; every map has some U."""
    unobserved = rng.random((count, size, size)) < rng.uniform(0.2, 0.8)
    unobserved[:, 0, 0] = True
    observed_floor = ~unobserved & (rng.random((count, size, size)) < 0.5)
    return observed_floor, unobserved


def brute_force_nn_ok(observed_floor, unobserved, predicted):
    """Whether every U cell's label is the label of SOME nearest cell outside U (ties allowed)."""
    outside = np.argwhere(~unobserved)
    for row, col in np.argwhere(unobserved):
        squared = (outside[:, 0] - row) ** 2 + (outside[:, 1] - col) ** 2
        nearest = outside[squared == squared.min()]
        labels = {bool(observed_floor[r, c]) for r, c in nearest}
        if bool(predicted[row, col]) not in labels:
            return False
    return True


@pytest.mark.parametrize("name", NAIVE_NAMES)
def test_output_shape_dtype_and_clamp(name):
    rng = np.random.default_rng(0)
    observed_floor, unobserved = random_evidence(rng, count=3, size=10)
    out = create_method(name).complete(observed_floor, unobserved, samples=4, seed=[1, 2, 3])
    assert out.shape == (3, 4, 10, 10) and out.dtype == np.bool_
    outside = np.broadcast_to(~unobserved[:, None], out.shape)
    np.testing.assert_array_equal(
        out[outside], np.broadcast_to(observed_floor[:, None], out.shape)[outside]
    )


def test_stochastic_flags():
    classes = method_classes()
    assert [classes[name].stochastic for name in NAIVE_NAMES] == [False, False, False, True]
    assert not any(classes[name].needs_checkpoint for name in NAIVE_NAMES)


def test_all_floor_and_all_obstacle_on_unobserved():
    rng = np.random.default_rng(1)
    observed_floor, unobserved = random_evidence(rng, count=2, size=8)
    floor = create_method("all_floor").complete(observed_floor, unobserved, samples=2)
    obstacle = create_method("all_obstacle").complete(observed_floor, unobserved, samples=2)
    np.testing.assert_array_equal(floor, np.broadcast_to((observed_floor | unobserved)[:, None],
                                                         floor.shape))
    np.testing.assert_array_equal(obstacle, np.broadcast_to(observed_floor[:, None],
                                                            obstacle.shape))


def test_nn_propagation_hand_worked_row():
    # floor at col 0, non-floor observed at col 7; the midpoint 3.5 splits the U cells
    observed_floor = np.array([[[1, 0, 0, 0, 0, 0, 0, 0]]], bool)
    unobserved = np.array([[[0, 1, 1, 1, 1, 1, 1, 0]]], bool)
    out = NearestNeighbourPropagation().complete(observed_floor, unobserved)
    np.testing.assert_array_equal(out[0, 0, 0], [1, 1, 1, 1, 0, 0, 0, 0])


def test_nn_propagation_is_euclidean():
    # U cell (2, 2): floor at (0, 0) is sqrt(8) away, non-floor at (2, 5) is 3 away;
    # city-block distance would pick the non-floor cell instead (4 > 3)
    observed_floor = np.zeros((1, 6, 6), bool)
    observed_floor[0, 0, 0] = True
    unobserved = np.ones((1, 6, 6), bool)
    unobserved[0, 0, 0] = False
    unobserved[0, 2, 5] = False  # observed, not floor
    out = NearestNeighbourPropagation().complete(observed_floor, unobserved)
    assert out[0, 0, 2, 2]
    assert not out[0, 0, 2, 4]


def test_nn_propagation_matches_brute_force():
    rng = np.random.default_rng(2)
    method = NearestNeighbourPropagation()
    for size in (5, 7, 9):
        observed_floor, unobserved = random_evidence(rng, count=20, size=size)
        out = method.complete(observed_floor, unobserved, samples=2)
        np.testing.assert_array_equal(out[:, 0], out[:, 1])
        for n in range(20):
            assert brute_force_nn_ok(observed_floor[n], unobserved[n], out[n, 0])


def test_nn_propagation_all_unobserved_is_non_floor():
    observed_floor = np.zeros((1, 4, 4), bool)
    unobserved = np.ones((1, 4, 4), bool)
    out = NearestNeighbourPropagation().complete(observed_floor, unobserved)
    assert not out.any()


def _large_evidence(count=1, size=64):
    return np.zeros((count, size, size), bool), np.ones((count, size, size), bool)


def test_uniform_random_same_seed_identical_different_seeds_differ():
    observed_floor, unobserved = _large_evidence(count=2, size=32)
    method = UniformRandom()
    first = method.complete(observed_floor, unobserved, samples=2, seed=[11, 12])
    again = method.complete(observed_floor, unobserved, samples=2, seed=[11, 12])
    other = method.complete(observed_floor, unobserved, samples=2, seed=[13, 14])
    np.testing.assert_array_equal(first, again)
    assert (first != other).any()
    assert (first[0] != first[1]).any()  # different observations, different seeds
    int_seed = method.complete(observed_floor, unobserved, samples=2, seed=5)
    np.testing.assert_array_equal(
        int_seed, method.complete(observed_floor, unobserved, samples=2, seed=5)
    )


def test_uniform_random_floor_fraction_is_half():
    observed_floor, unobserved = _large_evidence(count=1, size=128)
    out = UniformRandom().complete(observed_floor, unobserved, samples=2, seed=[3])
    cells = out.size
    sigma = np.sqrt(cells * 0.25)
    assert abs(out.sum() - cells / 2) < 5 * sigma


def test_uniform_random_samples_independent_of_batch_composition():
    rng = np.random.default_rng(4)
    observed_floor, unobserved = random_evidence(rng, count=3, size=16)
    seeds = np.array([101, 202, 303])
    method = UniformRandom()
    batch = method.complete(observed_floor, unobserved, samples=3, seed=seeds)
    alone = method.complete(observed_floor[1:2], unobserved[1:2], samples=3, seed=seeds[1:2])
    np.testing.assert_array_equal(batch[1:2], alone)


def test_uniform_random_k_samples_differ():
    observed_floor, unobserved = _large_evidence(count=1, size=32)
    out = UniformRandom().complete(observed_floor, unobserved, samples=4, seed=[9])
    for k in range(4):
        for j in range(k + 1, 4):
            assert (out[0, k] != out[0, j]).any()
