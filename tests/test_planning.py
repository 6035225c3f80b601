"""Path feasibility on hand-drawn maps whose answers are worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatlands.planning import path_cells, path_feasibility, sample_goals, shortest_paths


def drawn(*rows: str) -> np.ndarray:
    """'.' free, '#' blocked."""
    return np.array([[char == "." for char in row] for row in rows])


def test_an_open_square_gives_octile_distances_and_a_diagonal_path():
    distances, predecessors = shortest_paths(np.ones((5, 5), dtype=bool), (0, 0))
    assert distances[4, 4] == pytest.approx(4 * math.sqrt(2))
    assert distances[0, 4] == pytest.approx(4)
    assert distances[2, 4] == pytest.approx(2 * math.sqrt(2) + 2)
    assert path_cells(predecessors, (4, 4)).tolist() == [[i, i] for i in range(5)]


def test_a_wall_with_a_gap_sends_the_path_through_the_gap():
    free = drawn(".....",
                 "####.",
                 ".....")
    distances, predecessors = shortest_paths(free, (0, 0))
    # along the top row to (0, 3), diagonal moves are cut by the wall: (0,3)->(0,4)->(1,4)
    # ->(2,4)... straight: 4 + 1 + 1 + 4 = 10; the diagonals (0,3)->(1,4) and (1,4)->(2,3)
    # pass wall cells (1,3) and are forbidden
    assert distances[2, 0] == pytest.approx(10)
    cells = path_cells(predecessors, (2, 0))
    assert [1, 4] in cells.tolist() and free[cells[:, 0], cells[:, 1]].all()


def test_no_squeezing_between_obstacles_touching_at_a_corner():
    free = drawn(".#",
                 "#.")
    distances, predecessors = shortest_paths(free, (0, 0))
    assert math.isinf(distances[1, 1]) and len(path_cells(predecessors, (1, 1))) == 0
    blocked_start, _ = shortest_paths(free, (0, 1))
    assert np.isinf(blocked_start).all()


def test_all_floor_plans_through_a_wall_it_never_saw():
    truth = drawn("......",
                  "......",
                  "###...",
                  "......")
    planned = np.ones_like(truth)  # "everything is floor"
    start = (0, 0)
    behind = path_feasibility(planned, truth, start, np.array([[3, 0]]))
    assert (behind.goals, behind.found, behind.feasible) == (1, 1.0, 0.0)
    assert math.isnan(behind.length_ratio)
    # a goal on the open side: planned straight, feasible, as short as the truth's path
    open_side = path_feasibility(planned, truth, start, np.array([[0, 5]]))
    assert (open_side.found, open_side.feasible, open_side.length_ratio) == (1.0, 1.0, 1.0)
    # planning on the truth itself: every reachable goal is feasible with ratio 1
    both = path_feasibility(truth, truth, start, np.array([[3, 0], [0, 5]]))
    assert (both.feasible, both.length_ratio) == (1.0, 1.0)


def test_goals_the_truth_cannot_reach_are_left_out():
    truth = drawn("..#.",
                  "..#.")
    result = path_feasibility(truth, truth, (0, 0), np.array([[0, 3], [1, 1]]))
    assert result.goals == 1 and result.feasible == 1.0
    empty = path_feasibility(truth, truth, (0, 0), np.array([[0, 3]]))
    assert empty.goals == 0 and math.isnan(empty.feasible)


def test_goal_sampling_is_seeded_and_stays_in_the_region():
    region = np.zeros((10, 10), dtype=bool)
    region[2:5, 3:8] = True
    first = sample_goals(region, 6, np.random.default_rng(1))
    again = sample_goals(region, 6, np.random.default_rng(1))
    assert np.array_equal(first, again) and len(first) == 6
    assert region[first[:, 0], first[:, 1]].all() and len(np.unique(first, axis=0)) == 6
    assert len(sample_goals(region, 100, np.random.default_rng(1))) == region.sum()
