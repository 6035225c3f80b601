"""Path feasibility: can a robot plan through a completed map, and do its paths hold in the
truth?

A map's free cells form an 8-connected grid graph (edge length 1 cell, sqrt 2 for a
diagonal, a diagonal only where both cells it cuts past are free, so no path squeezes
between two obstacles touching at a corner). Shortest paths from the robot's cell to every
goal come from one run of Dijkstra's algorithm (:func:`scipy.sparse.csgraph.dijkstra`);
A* returns paths of the same lengths, and one search serves all goals.

For goals sampled on true floor, :func:`path_feasibility` plans on the completed map and
reports the share of goals whose planned path exists, the share whose path also lies on
true floor cell by cell (feasible), and the mean ratio of a feasible path's length to the
shortest path in the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

NEIGHBOURS: tuple[tuple[int, int, float], ...] = (
    (0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2)), (1, -1, math.sqrt(2)),
)
"""Half of the 8-neighbourhood (each edge once; the graph is undirected)."""


def grid_graph(free: np.ndarray) -> csr_matrix:
    """The 8-connected graph of ``free`` (bool ``(H, W)``): node ``r W + c``, edge weights in
    cells, diagonals only between free cells whose two shared neighbours are free."""
    free = np.asarray(free, dtype=bool)
    height, width = free.shape
    index = np.arange(height * width).reshape(height, width)
    sources, targets, weights = [], [], []
    for d_row, d_col, length in NEIGHBOURS:
        rows = slice(0, height - d_row)
        cols = slice(max(0, -d_col), width - max(0, d_col))
        moved_cols = slice(max(0, d_col), width - max(0, -d_col))
        here, there = free[rows, cols], free[d_row:, moved_cols]
        allowed = here & there
        if d_row and d_col:  # no corner cutting
            allowed &= free[rows, moved_cols] & free[d_row:, cols]
        sources.append(index[rows, cols][allowed])
        targets.append(index[d_row:, moved_cols][allowed])
        weights.append(np.full(int(allowed.sum()), length))
    source, target = np.concatenate(sources), np.concatenate(targets)
    weight = np.concatenate(weights)
    graph = coo_matrix((weight, (source, target)), shape=(height * width,) * 2)
    return graph.tocsr()


def shortest_paths(free: np.ndarray, start: tuple[int, int]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Distances (cells, float64 ``(H, W)``, inf where unreachable) and predecessors
    (int ``(H, W)``, -9999 at the start and where unreachable) from ``start``."""
    free = np.asarray(free, dtype=bool)
    height, width = free.shape
    if not free[start]:
        return (np.full(free.shape, np.inf),
                np.full(free.shape, -9999, dtype=np.int64))
    distances, predecessors = dijkstra(grid_graph(free), directed=False,
                                       indices=start[0] * width + start[1],
                                       return_predecessors=True)
    return distances.reshape(height, width), predecessors.reshape(height, width)


def path_cells(predecessors: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """The cells ``(L, 2)`` of the path from the start to ``goal`` (start first), from
    :func:`shortest_paths`' predecessors; empty when the goal is unreachable."""
    width = predecessors.shape[1]
    flat = predecessors.reshape(-1)
    node = goal[0] * width + goal[1]
    if flat[node] < 0:
        return np.zeros((0, 2), dtype=np.int64)
    nodes = [node]
    while flat[node] >= 0:
        node = int(flat[node])
        nodes.append(node)
    cells = np.array(nodes[::-1], dtype=np.int64)
    return np.stack([cells // width, cells % width], axis=1)


def sample_goals(region: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Up to ``count`` distinct cells ``(n, 2)`` of ``region`` (bool ``(H, W)``), uniformly."""
    cells = np.argwhere(region)
    if len(cells) <= count:
        return cells
    return cells[np.sort(rng.choice(len(cells), size=count, replace=False))]


@dataclass(frozen=True)
class Feasibility:
    """Path feasibility of one map for a set of goals.

    Attributes:
        goals: goals tried (true floor, reachable in the truth).
        found: share of goals with a path on the planned map.
        feasible: share of goals whose planned path lies on true floor throughout.
        length_ratio: mean planned / true shortest length over the feasible paths (NaN
            when none is).
    """

    goals: int
    found: float
    feasible: float
    length_ratio: float


def path_feasibility(planned_free: np.ndarray, true_free: np.ndarray,
                     start: tuple[int, int], goals: np.ndarray) -> Feasibility:
    """Plan from ``start`` to each goal on ``planned_free`` and check each path against
    ``true_free`` (both bool ``(H, W)``); goals unreachable in the truth are left out."""
    true_distance, _ = shortest_paths(true_free, start)
    goals = np.asarray(goals, dtype=np.int64).reshape(-1, 2)
    goals = goals[np.isfinite(true_distance[goals[:, 0], goals[:, 1]])] if len(goals) else goals
    if not len(goals):
        return Feasibility(0, math.nan, math.nan, math.nan)
    planned_distance, predecessors = shortest_paths(planned_free, start)
    found = feasible = 0
    ratios = []
    for goal in map(tuple, goals):
        if not np.isfinite(planned_distance[goal]):
            continue
        found += 1
        cells = path_cells(predecessors, goal)
        if true_free[cells[:, 0], cells[:, 1]].all():
            feasible += 1
            shortest = true_distance[goal]
            ratios.append(planned_distance[goal] / shortest if shortest > 0 else 1.0)
    count = len(goals)
    return Feasibility(count, found / count, feasible / count,
                       float(np.mean(ratios)) if ratios else math.nan)
