"""Tests for flatlands.methods.base (the completion contract) and the method registry."""

from pathlib import Path

import numpy as np
import pytest

from flatlands.methods import (
    CompletionMethod,
    create_method,
    method_classes,
    observation_seed,
    register_method,
    registry,
    resolve_seeds,
)
from flatlands.methods.naive import AllFloor

NAIVE_NAMES = ["all_obstacle", "all_floor", "nn_propagation", "uniform_random"]


class PooledPattern(CompletionMethod):
    """Predicts a fixed floor pattern at half resolution, one map per observation."""

    name = "pooled_pattern"

    def __init__(self, pattern):
        self.pattern = np.asarray(pattern)
        self.calls = []

    def predict(self, observed_floor, unobserved, samples, seeds):
        self.calls.append((observed_floor.shape, samples, np.array(seeds)))
        return np.broadcast_to(self.pattern, (observed_floor.shape[0], 1, *self.pattern.shape))


class FixedShape(CompletionMethod):
    """Returns zeros of a fixed shape, whatever the input."""

    name = "fixed_shape"

    def __init__(self, shape):
        self.shape = shape

    def predict(self, observed_floor, unobserved, samples, seeds):
        return np.zeros(self.shape, bool)


def _evidence(count=2, size=4):
    observed_floor = np.zeros((count, size, size), bool)
    observed_floor[:, 0, 0] = True
    unobserved = np.zeros((count, size, size), bool)
    unobserved[:, size // 2:, :] = True  # bottom half unobserved
    return observed_floor, unobserved


@pytest.mark.parametrize(
    "pattern",
    [np.array([[1, 0], [1, 0]], bool), np.array([[1, 0], [0.9, 0.2]], np.float32)],
    ids=["bool", "probability"],
)
def test_pooled_prediction_is_upsampled_broadcast_and_clamped(pattern):
    method = PooledPattern(pattern)
    observed_floor, unobserved = _evidence()
    out = method.complete(observed_floor, unobserved, samples=3, seed=[5, 6])
    assert out.shape == (2, 3, 4, 4) and out.dtype == np.bool_
    expected = np.array(
        [[1, 0, 0, 0],
         [0, 0, 0, 0],  # top half observed: F_obs only (top-left pattern block is ignored)
         [1, 1, 0, 0],
         [1, 1, 0, 0]],  # bottom half unobserved: nearest-upsampled pattern row 1
        dtype=bool,
    )
    for n in range(2):
        for k in range(3):
            np.testing.assert_array_equal(out[n, k], expected)
    shape, samples, seeds = method.calls[0]
    assert shape == (2, 4, 4) and samples == 3
    np.testing.assert_array_equal(seeds, [5, 6])


@pytest.mark.parametrize(
    "shape",
    [
        (3, 1, 4, 4),  # wrong N
        (2, 2, 4, 4),  # K = 2 is neither 1 nor samples = 3
        (2, 1, 3, 3),  # 3 does not divide 4
        (2, 1, 8, 8),  # larger than the evidence
        (2, 1, 2, 4),  # non-uniform factor
        (2, 4, 4),  # no K axis
    ],
)
def test_wrong_prediction_shape_raises(shape):
    observed_floor, unobserved = _evidence()
    with pytest.raises(ValueError):
        FixedShape(shape).complete(observed_floor, unobserved, samples=3)


def test_prediction_with_k_maps_is_used_per_sample():
    observed_floor, unobserved = _evidence(count=1)
    out = FixedShape((1, 3, 4, 4)).complete(observed_floor, unobserved, samples=3)
    assert out.shape == (1, 3, 4, 4)
    np.testing.assert_array_equal(out[0, 0], observed_floor[0])


@pytest.mark.parametrize("samples", [0, -1])
def test_samples_below_one_raise(samples):
    observed_floor, unobserved = _evidence()
    with pytest.raises(ValueError, match="samples"):
        AllFloor().complete(observed_floor, unobserved, samples=samples)


@pytest.mark.parametrize("seeds", [[1], [1, 2, 3], [[1, 2]]])
def test_seeds_of_wrong_length_raise(seeds):
    observed_floor, unobserved = _evidence(count=2)
    with pytest.raises(ValueError, match="seeds"):
        AllFloor().complete(observed_floor, unobserved, samples=1, seed=seeds)
    with pytest.raises(ValueError):
        resolve_seeds(seeds, 2)


def test_bad_evidence_shapes_raise():
    observed_floor, unobserved = _evidence()
    with pytest.raises(ValueError):
        AllFloor().complete(observed_floor[0], unobserved[0])
    with pytest.raises(ValueError):
        AllFloor().complete(observed_floor, unobserved[:1])


def test_observation_seed_deterministic_and_distinct():
    assert observation_seed(0, "obs_a") == observation_seed(0, "obs_a")
    seeds = {observation_seed(0, f"obs_{i}") for i in range(1000)}
    assert len(seeds) == 1000
    assert observation_seed(0, "obs_a") != observation_seed(1, "obs_a")
    assert all(0 <= s < 2**63 for s in seeds)


def test_resolve_seeds():
    np.testing.assert_array_equal(
        resolve_seeds(7, 3), [observation_seed(7, str(i)) for i in range(3)]
    )
    seeds = resolve_seeds([3, 1, 2], 3)
    assert seeds.dtype == np.int64
    np.testing.assert_array_equal(seeds, [3, 1, 2])
    big = observation_seed(0, "x")
    assert resolve_seeds(np.array([big]), 1)[0] == big


def test_registry_lists_naive_methods_in_order():
    classes = method_classes()
    assert list(classes)[:4] == NAIVE_NAMES
    for name, cls in classes.items():
        assert cls.name == name
        assert issubclass(cls, CompletionMethod)


@pytest.mark.parametrize("name", NAIVE_NAMES)
def test_create_method_builds_naive(name):
    method = create_method(name)
    assert isinstance(method, method_classes()[name])


def test_create_unknown_method_lists_registered_names():
    with pytest.raises(KeyError) as info:
        create_method("no_such_method")
    message = str(info.value)
    assert "no_such_method" in message
    for name in NAIVE_NAMES:
        assert name in message


def test_checkpoint_given_to_naive_method_raises():
    with pytest.raises(ValueError, match="checkpoint"):
        create_method("all_floor", checkpoint="weights.safetensors")


def test_learned_method_requires_and_loads_checkpoint(monkeypatch):
    class Learned(AllFloor):
        name = "test_learned"
        needs_checkpoint = True

        @classmethod
        def from_checkpoint(cls, path, **options):
            method = cls()
            method.loaded = (path, options)
            return method

    monkeypatch.setitem(registry._REGISTRY, Learned.name, Learned)
    with pytest.raises(ValueError, match="checkpoint"):
        create_method("test_learned")
    method = create_method("test_learned", checkpoint="run/model.safetensors", steps=3)
    assert method.loaded == (Path("run/model.safetensors"), {"steps": 3})


def test_register_method_rejects_unnamed_and_duplicate_names():
    class Unnamed(AllFloor):
        name = ""

    class Duplicate(AllFloor):
        name = "all_floor"

    with pytest.raises(ValueError):
        register_method(Unnamed)
    with pytest.raises(ValueError, match="twice"):
        register_method(Duplicate)
    assert method_classes()["all_floor"] is AllFloor
    assert register_method(AllFloor) is AllFloor  # re-registering the same class is a no-op


def test_a_continuous_prediction_is_its_own_probability_and_samples_give_their_mean():
    from flatlands.methods.base import CompletionMethod

    class Ramp(CompletionMethod):
        """A deterministic method whose probability rises along the columns (at 64 x 64)."""

        name = "test_ramp"

        def predict(self, observed_floor, unobserved, samples, seeds):
            ramp = np.broadcast_to(np.linspace(0, 1, 64, dtype=np.float32), (64, 64))
            return np.broadcast_to(ramp, (len(observed_floor), 1, 64, 64)).copy()

    class Coins(CompletionMethod):
        """Sample k says floor on U where k is even."""

        name = "test_coins"

        def predict(self, observed_floor, unobserved, samples, seeds):
            out = np.zeros((len(observed_floor), samples, 256, 256), dtype=bool)
            out[:, ::2] = True
            return out

    unobserved = np.zeros((1, 256, 256), dtype=bool)
    unobserved[0, :128] = True
    observed_floor = np.zeros((1, 256, 256), dtype=bool)
    observed_floor[0, 200:, :50] = True
    completions, probability = Ramp().complete_with_probability(observed_floor, unobserved, 3)
    assert completions.shape == (1, 3, 256, 256) and probability.shape == (1, 256, 256)
    # on U: the ramp, upsampled 4x (column c has the value of pooled column c // 4)
    np.testing.assert_allclose(probability[0, 0, 8], 2 / 63, rtol=1e-6)
    np.testing.assert_allclose(probability[0, 5, 255], 1.0)
    # outside U: the evidence, certain
    assert probability[0, 210, 10] == 1.0 and probability[0, 210, 100] == 0.0
    # the completions threshold the same map at 0.5
    assert np.array_equal(completions[0, 0], (probability[0] >= 0.5) | observed_floor[0])
    completions, probability = Coins().complete_with_probability(observed_floor, unobserved, 4)
    assert np.allclose(probability[0, :128], 0.5) and probability[0, 210, 10] == 1.0
    assert np.array_equal(probability, completions.mean(axis=1))
