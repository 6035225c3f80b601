"""Layout statistics of a BEV scene, computable alike on generated scenes and real 2D maps.

Every statistic is taken on an *analysis grid*: the scene's floor and valid layers
area-pooled to about 0.10 m cells (an integer pooling factor, binarised at >= 0.5 as in
SPEC §1, floor &= valid), so that a 0.02 m procedural scene, a 0.05 m IPA map and a
0.10 m KTH map are measured at one scale. Obstacle heights play no part: the statistics
describe the floor map a model sees.

Rooms are *free-space regions separated by necks*: the cores are the connected
components of floor cells farther than ``neck_half_width_m`` (0.65 m) from any non-floor
cell (cells outside the raster count as non-floor), so every passage narrower than
1.3 m (every doorway of a realistic width, 0.7-1.2 m) separates cores; cores smaller
than ``min_core_area_m2`` are dropped. Every floor cell then joins the core it reaches
first along the floor (a geodesic Voronoi partition: multi-source Dijkstra over the
4-connected floor graph). Floor not connected to any core (wall slits, pockets between
furniture) belongs to no room and is left out of the room statistics. A passage wider
than 1.3 m (an open-plan boundary, a wide archway) joins the spaces on both sides into
one room; a room cluttered so much that no point is 0.65 m clear of obstacles has no core
and is shared out among its neighbours.

Doorways are the necks between rooms: each connected piece (8-connected) of the
boundary between two rooms counts once, so two doors between the same pair of rooms
count twice and a door never counts for a room with itself.

Floor prevalence on egocentric windows is the fraction of floor among the valid cells of
a 10 m x 10 m window centred on a floor cell drawn uniformly at random (cells outside the
raster are invalid), the scene-level analogue of SPEC §4's floor prevalence.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse.csgraph import dijkstra

from flatlands.grid import area_pool_binary
from flatlands.scenes.scene import BEVScene

ANALYSIS_RESOLUTION_M: float = 0.10
"""Target cell size of the analysis grid (the actual size is an integer multiple of the
scene's resolution, the one nearest to this)."""

NECK_HALF_WIDTH_M: float = 0.65
"""Room cores are floor farther than this from non-floor: passages up to 1.3 m wide split."""

MIN_CORE_AREA_M2: float = 0.10
"""Cores smaller than this are noise (a niche, a gap between furniture), not rooms."""

WINDOW_M: float = 10.0
"""Side of the egocentric window (the canonical 10 m x 10 m map)."""

N_WINDOWS: int = 200
"""Windows drawn per scene for the floor prevalence."""


@dataclass(frozen=True)
class AnalysisGrid:
    """Floor and validity of a scene on the analysis grid.

    Attributes:
        floor: bool ``(h, w)``, floor &= valid.
        valid: bool ``(h, w)``.
        resolution_m: cell side in metres.
    """

    floor: np.ndarray
    valid: np.ndarray
    resolution_m: float


@dataclass(frozen=True)
class LayoutStats:
    """Layout statistics of one scene (see the module doc for the definitions).

    Attributes:
        floor_area_m2: floor area on the analysis grid, m².
        valid_area_m2: valid area on the analysis grid, m².
        obstacle_fraction: valid non-floor cells / valid cells.
        room_areas_m2: float64 ``(n_rooms,)`` area of each room, m².
        doorway_count: number of necks between rooms.
        window_prevalence: float64 ``(n_windows,)`` floor / valid in each 10 m window.
    """

    floor_area_m2: float
    valid_area_m2: float
    obstacle_fraction: float
    room_areas_m2: np.ndarray
    doorway_count: int
    window_prevalence: np.ndarray

    @property
    def room_count(self) -> int:
        """Number of rooms (free-space regions with a core)."""
        return len(self.room_areas_m2)

    @property
    def rooms_per_100m2(self) -> float:
        """Rooms per 100 m² of floor (0 for a scene without floor)."""
        return 100.0 * self.room_count / self.floor_area_m2 if self.floor_area_m2 > 0 else 0.0

    @property
    def doors_per_room(self) -> float:
        """Doorways per room (0 for a scene without rooms)."""
        return self.doorway_count / self.room_count if self.room_count else 0.0


def analysis_grid(scene: BEVScene, resolution_m: float = ANALYSIS_RESOLUTION_M) -> AnalysisGrid:
    """Pool a scene's floor and valid layers to about ``resolution_m`` cells.

    The factor is ``max(1, round(resolution_m / scene.resolution_m))``; the raster is
    padded with invalid, non-floor cells to a multiple of it (bottom and right).

    Returns:
        The :class:`AnalysisGrid` at ``factor * scene.resolution_m``.
    """
    factor = max(1, round(resolution_m / scene.resolution_m))
    rows, cols = scene.shape
    pad = ((0, -rows % factor), (0, -cols % factor))
    valid = area_pool_binary(np.pad(scene.valid, pad), factor)
    floor = area_pool_binary(np.pad(scene.floor & scene.valid, pad), factor) & valid
    return AnalysisGrid(floor=floor, valid=valid, resolution_m=factor * scene.resolution_m)


def _floor_graph(floor: np.ndarray) -> tuple[sparse.csr_matrix, np.ndarray]:
    """4-connected graph of floor cells, unit edge length. Returns the graph and the
    ``(h, w)`` int64 index of each floor cell in it (-1 elsewhere)."""
    index = np.full(floor.shape, -1, dtype=np.int64)
    n_nodes = int(floor.sum())
    index[floor] = np.arange(n_nodes)
    heads, tails = [], []
    for axis in (0, 1):
        first = [slice(None), slice(None)]
        second = [slice(None), slice(None)]
        first[axis], second[axis] = slice(None, -1), slice(1, None)
        both = floor[tuple(first)] & floor[tuple(second)]
        heads.append(index[tuple(first)][both])
        tails.append(index[tuple(second)][both])
    head, tail = np.concatenate(heads), np.concatenate(tails)
    graph = sparse.csr_matrix((np.ones(len(head)), (head, tail)), shape=(n_nodes, n_nodes))
    return graph, index


def segment_rooms(floor: np.ndarray, resolution_m: float,
                  neck_half_width_m: float = NECK_HALF_WIDTH_M,
                  min_core_area_m2: float = MIN_CORE_AREA_M2) -> tuple[np.ndarray, int]:
    """Split the floor into rooms separated by necks (see the module doc).

    Args:
        floor: bool ``(h, w)`` floor map.
        resolution_m: cell side in metres.
        neck_half_width_m: cores are floor farther than this from non-floor, metres.
        min_core_area_m2: smaller cores are dropped, m².

    Returns:
        ``(labels, n_rooms)``: int32 ``(h, w)`` room label 1..n_rooms of each floor cell
        joined to a core, 0 elsewhere (non-floor and floor reaching no core).
    """
    floor = np.asarray(floor, dtype=bool)
    labels = np.zeros(floor.shape, dtype=np.int32)
    if not floor.any():
        return labels, 0
    # Outside the raster is non-floor: pad before the distance transform.
    clearance = ndimage.distance_transform_edt(np.pad(floor, 1))[1:-1, 1:-1] * resolution_m
    cores, n_cores = ndimage.label(clearance > neck_half_width_m)
    if n_cores == 0:
        return labels, 0
    core_cells = np.bincount(cores.ravel(), minlength=n_cores + 1)
    keep = core_cells * resolution_m**2 >= min_core_area_m2
    keep[0] = False
    renumber = np.zeros(n_cores + 1, dtype=np.int32)
    renumber[keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
    cores = renumber[cores]
    n_rooms = int(keep.sum())
    if n_rooms == 0:
        return labels, 0
    graph, index = _floor_graph(floor)
    sources = index[cores > 0]
    _, _, nearest = dijkstra(graph, directed=False, indices=sources, min_only=True,
                             return_predecessors=True)
    # ``nearest`` is the source node reaching each cell first (-9999 when unreachable).
    node_label = np.zeros(len(nearest), dtype=np.int32)
    reached = nearest >= 0
    node_label[reached] = cores[floor][nearest[reached]]
    labels[floor] = node_label
    return labels, n_rooms


def count_doorways(labels: np.ndarray) -> int:
    """Count the necks between rooms of a room labelling.

    Args:
        labels: int ``(h, w)``, room label > 0 per cell, 0 outside rooms.

    Returns:
        Number of distinct (boundary piece, room pair) combinations, where a boundary
        piece is an 8-connected component of cells 4-adjacent to a cell of another room.
    """
    labels = np.asarray(labels)
    boundary = np.zeros(labels.shape, dtype=bool)
    pairs = []
    for axis in (0, 1):
        first = [slice(None), slice(None)]
        second = [slice(None), slice(None)]
        first[axis], second[axis] = slice(None, -1), slice(1, None)
        a, b = labels[tuple(first)], labels[tuple(second)]
        differ = (a > 0) & (b > 0) & (a != b)
        boundary[tuple(first)] |= differ
        boundary[tuple(second)] |= differ
        pairs.append((differ, a, b, first))
    pieces, _ = ndimage.label(boundary, structure=np.ones((3, 3), dtype=bool))
    keys = []
    for differ, a, b, first in pairs:
        piece = pieces[tuple(first)][differ]
        low = np.minimum(a[differ], b[differ]).astype(np.int64)
        high = np.maximum(a[differ], b[differ]).astype(np.int64)
        keys.append(np.stack([piece.astype(np.int64), low, high], axis=1))
    all_keys = np.concatenate(keys)
    return len(np.unique(all_keys, axis=0)) if len(all_keys) else 0


def window_centres(floor: np.ndarray, n_windows: int = N_WINDOWS, seed: int = 0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``n_windows`` floor cells uniformly (with replacement).

    Returns:
        ``(rows, cols)`` int64 arrays ``(n_windows,)``; empty when there is no floor.
    """
    rows, cols = np.nonzero(np.asarray(floor, dtype=bool))
    if len(rows) == 0:
        return rows, cols
    pick = np.random.default_rng(seed).integers(0, len(rows), size=n_windows)
    return rows[pick], cols[pick]


def prevalence_at(floor: np.ndarray, valid: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                  resolution_m: float, window_m: float = WINDOW_M) -> np.ndarray:
    """Floor / valid in the square windows centred on cells ``(rows, cols)``.

    A window covers raster rows ``[r - h, r + h)`` and columns ``[c - h, c + h)`` with
    ``h = round(window_m / resolution_m / 2)``; cells outside the raster are invalid.

    Args:
        floor, valid: bool ``(H, W)``; floor is counted only where valid.
        rows, cols: int arrays ``(n,)`` of window centres.
        resolution_m, window_m: cell side and window side, metres.

    Returns:
        float64 ``(n,)`` (NaN for a window without a valid cell).
    """
    floor = np.asarray(floor, dtype=bool) & np.asarray(valid, dtype=bool)
    half = max(1, round(window_m / resolution_m / 2))

    # Summed-area tables (leading zero row and column) of the raster padded by ``half``
    # invalid cells on every side: raster row r is padded row r + half.
    def table(layer: np.ndarray) -> np.ndarray:
        sat = np.zeros((layer.shape[0] + 2 * half + 1, layer.shape[1] + 2 * half + 1),
                       dtype=np.int64)
        sat[1:, 1:] = np.pad(layer, half).cumsum(axis=0).cumsum(axis=1)
        return sat

    # Window raster rows [r - half, r + half) = padded rows [r, r + 2 half).
    top, left = np.asarray(rows), np.asarray(cols)
    bottom, right = top + 2 * half, left + 2 * half

    def window_sum(sat: np.ndarray) -> np.ndarray:
        return sat[bottom, right] - sat[top, right] - sat[bottom, left] + sat[top, left]

    floor_sum, valid_sum = window_sum(table(floor)), window_sum(table(valid))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(valid_sum > 0, floor_sum / np.maximum(valid_sum, 1), np.nan)


def window_floor_prevalence(floor: np.ndarray, valid: np.ndarray, resolution_m: float,
                            window_m: float = WINDOW_M, n_windows: int = N_WINDOWS,
                            seed: int = 0) -> np.ndarray:
    """Floor / valid in square windows centred on random floor cells.

    Args:
        floor, valid: bool ``(h, w)``; floor <= valid.
        resolution_m: cell side in metres.
        window_m: window side in metres.
        n_windows: windows drawn (with replacement, uniformly over floor cells).
        seed: seed of the draw.

    Returns:
        float64 ``(n_windows,)`` (empty when the scene has no floor).
    """
    floor = np.asarray(floor, dtype=bool) & np.asarray(valid, dtype=bool)
    rows, cols = window_centres(floor, n_windows, seed)
    if len(rows) == 0:
        return np.zeros(0)
    return prevalence_at(floor, valid, rows, cols, resolution_m, window_m)


def layout_stats(scene: BEVScene, resolution_m: float = ANALYSIS_RESOLUTION_M,
                 neck_half_width_m: float = NECK_HALF_WIDTH_M,
                 min_core_area_m2: float = MIN_CORE_AREA_M2,
                 n_windows: int = N_WINDOWS, seed: int = 0) -> LayoutStats:
    """All layout statistics of one scene (see the module doc).

    Args:
        scene: any BEV scene (generated or read from a real map).
        resolution_m: target analysis cell size, metres.
        neck_half_width_m, min_core_area_m2: room segmentation parameters.
        n_windows, seed: number and seed of the egocentric windows.
    """
    grid = analysis_grid(scene, resolution_m)
    cell_area = grid.resolution_m**2
    labels, n_rooms = segment_rooms(grid.floor, grid.resolution_m, neck_half_width_m,
                                    min_core_area_m2)
    room_cells = np.bincount(labels.ravel(), minlength=n_rooms + 1)[1:]
    valid_cells = int(grid.valid.sum())
    floor_cells = int(grid.floor.sum())
    return LayoutStats(
        floor_area_m2=floor_cells * cell_area,
        valid_area_m2=valid_cells * cell_area,
        obstacle_fraction=(valid_cells - floor_cells) / valid_cells if valid_cells else 0.0,
        room_areas_m2=room_cells.astype(np.float64) * cell_area,
        doorway_count=count_doorways(labels),
        window_prevalence=window_floor_prevalence(grid.floor, grid.valid, grid.resolution_m,
                                                  n_windows=n_windows, seed=seed),
    )


SUMMARY_KEYS: tuple[str, ...] = ("room_area_m2", "rooms_per_100m2", "doors_per_room",
                                 "window_prevalence", "obstacle_fraction", "floor_area_m2")
"""Statistics summarised over a set of scenes, in table order."""


def summarise(stats: Sequence[LayoutStats]) -> dict[str, tuple[float, float, float]]:
    """Quartiles ``(q25, median, q75)`` of each statistic over a set of scenes.

    Room areas and window prevalences are pooled over all rooms / windows of the set; the
    other statistics are one value per scene. Keys are :data:`SUMMARY_KEYS`; a statistic
    with no values gives NaNs.
    """
    values = {
        "room_area_m2": np.concatenate([s.room_areas_m2 for s in stats] or [np.zeros(0)]),
        "rooms_per_100m2": np.array([s.rooms_per_100m2 for s in stats]),
        "doors_per_room": np.array([s.doors_per_room for s in stats]),
        "window_prevalence": np.concatenate([s.window_prevalence for s in stats]
                                            or [np.zeros(0)]),
        "obstacle_fraction": np.array([s.obstacle_fraction for s in stats]),
        "floor_area_m2": np.array([s.floor_area_m2 for s in stats]),
    }
    summary = {}
    for key in SUMMARY_KEYS:
        data = values[key]
        if len(data) == 0:
            summary[key] = (float("nan"),) * 3
        else:
            q25, q50, q75 = np.quantile(data, [0.25, 0.5, 0.75])
            summary[key] = (float(q25), float(q50), float(q75))
    return summary
