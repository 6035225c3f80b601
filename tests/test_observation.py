"""Tests for flatlands.observation: invariants, pooling order, the hard clamp (SPEC §2)."""

import numpy as np
import pytest

from flatlands.errors import FlatLandsDataError, InvariantError
from flatlands.observation import (
    MAP_NAMES,
    Observation,
    assemble_completion,
    check_invariants,
    eval_mask,
)


def _maps(rows):
    return np.array(rows, dtype=bool)


def random_observation(rng, size=16, obs_id="rand"):
    """A valid observation built the SPEC way: F_obs = F* & O, U = V & ~O, O <= V."""
    valid = rng.random((size, size)) < rng.uniform(0.3, 1.0)
    floor = rng.random((size, size)) < rng.uniform(0.2, 0.9)  # may leave V: not a rule
    observed = valid & (rng.random((size, size)) < rng.uniform(0.1, 0.9))
    unobserved = valid & ~observed
    if not unobserved.any():
        first = np.argwhere(valid)[0]
        observed[tuple(first)] = False
        unobserved[tuple(first)] = True
    return Observation(obs_id, floor, valid, floor & observed, unobserved)


def _valid_maps():
    """A 3 x 3 valid observation: floor, valid, observed_floor, unobserved."""
    floor = _maps([[1, 1, 0], [1, 0, 0], [0, 0, 0]])
    valid = _maps([[1, 1, 1], [1, 1, 1], [0, 0, 0]])
    observed_floor = _maps([[1, 0, 0], [0, 0, 0], [0, 0, 0]])
    unobserved = _maps([[0, 1, 1], [1, 0, 0], [0, 0, 0]])
    return {"floor": floor, "valid": valid, "observed_floor": observed_floor,
            "unobserved": unobserved}


def test_valid_observation_passes():
    assert check_invariants(**_valid_maps(), name="obs_ok") is None
    assert Observation("obs_ok", **_valid_maps()).check() is None


def _break_observed_outside_floor(maps):
    maps["observed_floor"][1, 1] = True  # valid, observed, not floor


def _break_observed_outside_valid(maps):
    maps["floor"][2, 0] = True  # floor outside V is allowed; seeing it is not
    maps["observed_floor"][2, 0] = True


def _break_unobserved_outside_valid(maps):
    maps["unobserved"][2, 2] = True


def _break_observed_and_unobserved(maps):
    maps["floor"][0, 1] = True
    maps["observed_floor"][0, 1] = True  # (0, 1) is in U


def _break_empty_eval_region(maps):
    maps["unobserved"][:] = False


@pytest.mark.parametrize(
    ("breaker", "rule"),
    [
        (_break_observed_outside_floor, "F_obs <= F*"),
        (_break_observed_outside_valid, "F_obs <= V"),
        (_break_unobserved_outside_valid, "U <= V"),
        (_break_observed_and_unobserved, "F_obs & U = empty"),
        (_break_empty_eval_region, "M_eval"),
    ],
)
def test_each_invariant_violation_names_observation_and_rule(breaker, rule):
    maps = _valid_maps()
    breaker(maps)
    with pytest.raises(InvariantError) as info:
        check_invariants(**maps, name="obs_0042")
    assert info.value.where == "obs_0042"
    assert rule in info.value.rule
    assert "obs_0042" in str(info.value) and rule in str(info.value)
    with pytest.raises(InvariantError, match="obs_0042"):
        Observation("obs_0042", **maps).check()


def test_invariant_error_is_a_value_error():
    assert issubclass(InvariantError, FlatLandsDataError)
    assert issubclass(InvariantError, ValueError)


@pytest.mark.parametrize("map_name", MAP_NAMES)
def test_non_bool_map_rejected(map_name):
    maps = _valid_maps()
    maps[map_name] = maps[map_name].astype(np.uint8)
    with pytest.raises(InvariantError, match=map_name):
        check_invariants(**maps, name="obs_int")


def test_non_array_and_misshapen_maps_rejected():
    maps = _valid_maps()
    maps["valid"] = maps["valid"].tolist()
    with pytest.raises(InvariantError, match="valid"):
        check_invariants(**maps)
    maps = _valid_maps()
    maps["unobserved"] = np.zeros((3, 4), bool)
    with pytest.raises(InvariantError, match="shape"):
        check_invariants(**maps)
    maps = {name: values[None] for name, values in _valid_maps().items()}
    with pytest.raises(InvariantError, match="2-D"):
        check_invariants(**maps)


def test_observed_eval_mask_and_stacked():
    obs = Observation("obs_a", **_valid_maps())
    np.testing.assert_array_equal(obs.observed, _maps([[1, 0, 0], [0, 1, 1], [0, 0, 0]]))
    np.testing.assert_array_equal(obs.eval_mask, obs.unobserved)
    stacked = obs.stacked()
    assert stacked.shape == (4, 3, 3) and stacked.dtype == np.bool_
    for index, name in enumerate(MAP_NAMES):
        np.testing.assert_array_equal(stacked[index], getattr(obs, name))
    unobserved = _maps([[1, 1], [0, 0]])
    valid = _maps([[1, 0], [1, 0]])
    np.testing.assert_array_equal(eval_mask(unobserved, valid), _maps([[1, 0], [0, 0]]))


def test_pooled_hand_worked_follows_spec_order():
    # Each 2 x 2 block probes one step (naive per-map pooling gets all three "naive" wrong):
    #   TL: V 2/4 (exactly 0.5 -> valid), F* 2/4, O 1/4      -> floor, unobserved
    #   TR: V 4/4, O 2/4 and U 2/4 (naive pooled U: True)     -> observed, U = V & ~O False
    #   BL: V 1/4, F* 3/4 (naive pooled F*: True)             -> invalid, F* &= V False
    #   BR: V 3/4, F* 3/4, O 2/4, F_obs 1/4 (naive: False)    -> F_obs = F* & O True
    valid = _maps([[1, 1, 1, 1], [0, 0, 1, 1], [1, 0, 1, 1], [0, 0, 1, 0]])
    floor = _maps([[1, 0, 0, 0], [1, 0, 0, 1], [1, 1, 1, 0], [0, 1, 1, 1]])
    observed = _maps([[0, 1, 1, 1], [0, 0, 0, 0], [0, 0, 1, 1], [0, 0, 0, 0]])
    obs = Observation("obs_hand", floor, valid, floor & observed, valid & ~observed,
                      metadata={"k": 1}, split="val", source="ZInD", ood=True)
    obs.check()
    np.testing.assert_array_equal(obs.observed, observed)

    pooled = obs.pooled(2)
    np.testing.assert_array_equal(pooled.valid, _maps([[1, 1], [0, 1]]))
    np.testing.assert_array_equal(pooled.floor, _maps([[1, 0], [0, 1]]))
    np.testing.assert_array_equal(pooled.observed_floor, _maps([[0, 0], [0, 1]]))
    np.testing.assert_array_equal(pooled.unobserved, _maps([[1, 0], [0, 0]]))
    np.testing.assert_array_equal(pooled.observed, _maps([[0, 1], [0, 1]]))
    pooled.check()
    assert (pooled.obs_id, pooled.metadata, pooled.split, pooled.source, pooled.ood) == (
        "obs_hand", {"k": 1}, "val", "ZInD", True
    )


def test_pooled_factor_one_is_unchanged():
    obs = Observation("obs_a", **_valid_maps())
    same = obs.pooled(1)
    for name in MAP_NAMES:
        np.testing.assert_array_equal(getattr(same, name), getattr(obs, name))


def test_pooled_bad_factor_raises():
    obs = Observation("obs_a", **_valid_maps())
    with pytest.raises(ValueError):
        obs.pooled(2)  # 3 x 3 is not divisible by 2
    with pytest.raises(ValueError):
        obs.pooled(0)


@pytest.mark.parametrize("factor", [2, 4])
def test_pooled_random_observations_satisfy_invariants(factor):
    rng = np.random.default_rng(123)
    checked = 0
    for trial in range(200):
        obs = random_observation(rng, size=16, obs_id=f"obs_{trial}")
        obs.check()
        pooled = obs.pooled(factor)
        assert pooled.floor.shape == (16 // factor, 16 // factor)
        assert not (pooled.observed_floor & ~pooled.floor).any()
        assert not (pooled.observed_floor & ~pooled.valid).any()
        assert not (pooled.unobserved & ~pooled.valid).any()
        assert not (pooled.observed_floor & pooled.unobserved).any()
        assert not (pooled.floor & ~pooled.valid).any()
        if pooled.eval_mask.any():
            pooled.check()
            checked += 1
    assert checked > 100


def test_assemble_completion_keeps_evidence_outside_unobserved():
    rng = np.random.default_rng(7)
    observations = [random_observation(rng, size=12) for _ in range(5)]
    observed_floor = np.stack([o.observed_floor for o in observations])
    unobserved = np.stack([o.unobserved for o in observations])
    prediction = rng.random((5, 3, 12, 12))
    completion = assemble_completion(observed_floor, unobserved, prediction)
    assert completion.shape == (5, 3, 12, 12) and completion.dtype == np.bool_
    outside = np.broadcast_to(~unobserved[:, None], completion.shape)
    np.testing.assert_array_equal(
        completion[outside], np.broadcast_to(observed_floor[:, None], completion.shape)[outside]
    )
    inside = ~outside
    np.testing.assert_array_equal(completion[inside], (prediction >= 0.5)[inside])


def test_assemble_completion_threshold_at_half():
    observed_floor = np.zeros((1, 4), bool)
    unobserved = np.ones((1, 4), bool)
    prediction = np.array([[0.0, 0.4999, 0.5, 1.0]])
    np.testing.assert_array_equal(
        assemble_completion(observed_floor, unobserved, prediction),
        _maps([[0, 0, 1, 1]]),
    )
    # bool predictions are used as they are; observed floor wins over any prediction
    observed_floor = _maps([[1, 0, 0, 0]])
    unobserved = _maps([[0, 1, 1, 0]])
    prediction = _maps([[0, 1, 0, 1]])
    np.testing.assert_array_equal(
        assemble_completion(observed_floor, unobserved, prediction), _maps([[1, 1, 0, 0]])
    )


def test_assemble_completion_broadcasts_over_k():
    rng = np.random.default_rng(3)
    observed_floor = rng.random((2, 5, 5)) < 0.3
    unobserved = ~observed_floor & (rng.random((2, 5, 5)) < 0.6)
    prediction = rng.random((2, 4, 5, 5))
    completion = assemble_completion(observed_floor, unobserved, prediction)
    assert completion.shape == (2, 4, 5, 5)
    for n in range(2):
        for k in range(4):
            expected = observed_floor[n] | (unobserved[n] & (prediction[n, k] >= 0.5))
            np.testing.assert_array_equal(completion[n, k], expected)


def test_assemble_completion_single_observation_with_k_axis():
    # (H, W) evidence with (K, H, W) samples, K == H so a misplaced axis would still broadcast
    observed_floor = np.zeros((4, 4), bool)
    observed_floor[0, :] = True
    unobserved = np.zeros((4, 4), bool)
    unobserved[3, :] = True
    prediction = np.ones((4, 4, 4), bool)
    completion = assemble_completion(observed_floor, unobserved, prediction)
    expected = observed_floor | unobserved
    assert completion.shape == (4, 4, 4)
    for k in range(4):
        np.testing.assert_array_equal(completion[k], expected)


def test_assemble_completion_rejects_mismatched_rank():
    with pytest.raises(ValueError):
        assemble_completion(np.zeros((2, 4, 4), bool), np.zeros((2, 4, 4), bool),
                            np.zeros((1, 2, 2, 4, 4)))
