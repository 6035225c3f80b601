"""Tests for flatlands.quantities: r_cond, prevalence, difficulty, tiers, hard subset (SPEC §4)."""

import numpy as np
import pytest

from flatlands.quantities import (
    benchmark_tier,
    difficulty,
    floor_prevalence,
    is_hard,
    r_cond,
    upstream_tier,
)


def _maps(rows):
    return np.array(rows, dtype=bool)


FLOOR = _maps([[1, 1, 1, 1], [1, 1, 0, 0], [1, 1, 0, 0], [0, 0, 0, 0]])  # 8 floor cells
OBSERVED_FLOOR = _maps([[1, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]])  # 2 cells
EVAL_MASK = _maps([[0, 0, 1, 1], [1, 1, 1, 1], [0, 0, 0, 0], [0, 0, 0, 0]])  # 6 cells, 4 floor


def test_r_cond_hand_counted():
    assert r_cond(OBSERVED_FLOOR, FLOOR) == pytest.approx(2 / 8)
    assert r_cond(FLOOR, FLOOR) == 1.0


def test_r_cond_is_zero_without_floor():
    empty = np.zeros((4, 4), bool)
    assert r_cond(empty, empty) == 0.0


def test_floor_prevalence_hand_counted():
    assert floor_prevalence(FLOOR, EVAL_MASK) == pytest.approx(4 / 6)
    assert floor_prevalence(FLOOR, np.zeros((4, 4), bool)) == 0.0


def test_quantities_are_vectorised_over_batch():
    floor = np.stack([FLOOR, FLOOR, np.zeros((4, 4), bool)])
    observed = np.stack([OBSERVED_FLOOR, FLOOR, np.zeros((4, 4), bool)])
    np.testing.assert_allclose(r_cond(observed, floor), [0.25, 1.0, 0.0])
    mask = np.stack([EVAL_MASK, FLOOR, EVAL_MASK])
    np.testing.assert_allclose(floor_prevalence(floor, mask), [4 / 6, 1.0, 0.0])


def test_difficulty_closed_form():
    np.testing.assert_allclose(difficulty(np.array([0.25, 0.5, 1.0, 0.1])), [3.0, 1.0, 0.0, 9.0])
    assert difficulty(r_cond(OBSERVED_FLOOR, FLOOR)) == pytest.approx(3.0)


def test_difficulty_is_infinite_at_zero():
    assert np.isinf(difficulty(0.0))
    values = difficulty(np.array([0.0, 0.5]))
    assert np.isinf(values[0]) and values[1] == 1.0


@pytest.mark.parametrize(
    ("r", "tier"),
    [
        (0.0, "negligible"),
        (0.0199, "negligible"),
        (0.02, "learnable"),
        (0.0999, "learnable"),
        (0.10, "learnable"),
        (0.20, "learnable"),
        (0.2000001, "easy"),
        (1.0, "easy"),
    ],
)
def test_upstream_tier_boundaries(r, tier):
    assert upstream_tier(r) == tier


@pytest.mark.parametrize(
    ("r", "tier"),
    [
        (0.02, "below_release"),
        (0.0999, "below_release"),
        (0.10, "learnable"),
        (0.20, "learnable"),
        (0.2000001, "easy"),
    ],
)
def test_benchmark_tier_boundaries(r, tier):
    assert benchmark_tier(r) == tier


def test_tiers_from_counted_ratios_hit_boundaries_exactly():
    # r computed as counts (1/5 = 0.2, 1/10 = 0.1) lands on the closed boundaries
    floor = np.zeros((1, 10, 10), bool)
    floor[0, :5] = True  # 50 cells
    observed = np.zeros_like(floor)
    observed[0, 0, :10] = True  # 10 cells -> r = 0.2
    r = r_cond(observed, floor)
    assert upstream_tier(r).tolist() == ["learnable"]
    assert benchmark_tier(r).tolist() == ["learnable"]
    observed[0, 0, 5:] = False  # 5 cells -> r = 0.1
    assert benchmark_tier(r_cond(observed, floor)).tolist() == ["learnable"]


def test_tiers_vectorised():
    r = np.array([0.01, 0.05, 0.15, 0.5])
    assert upstream_tier(r).tolist() == ["negligible", "learnable", "learnable", "easy"]
    assert benchmark_tier(r).tolist() == ["below_release", "below_release", "learnable", "easy"]


@pytest.mark.parametrize(
    ("r", "prevalence", "hard"),
    [
        (0.20, 0.4999, True),
        (0.20, 0.5, False),
        (0.2000001, 0.1, False),
        (0.10, 0.0, True),
        (0.15, 0.9, False),
    ],
)
def test_hard_subset_boundaries(r, prevalence, hard):
    assert bool(is_hard(r, prevalence)) is hard


def test_hard_subset_vectorised():
    np.testing.assert_array_equal(
        is_hard(np.array([0.2, 0.2, 0.3]), np.array([0.4999, 0.5, 0.1])), [True, False, False]
    )
