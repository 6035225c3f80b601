"""Layout statistics: hand-built plans with hand-counted rooms, doors and areas; window
prevalence against a brute-force loop; pooling; real maps against generated scenes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flatlands.scenes.layout_stats import (
    LayoutStats,
    analysis_grid,
    count_doorways,
    layout_stats,
    prevalence_at,
    segment_rooms,
    summarise,
    window_floor_prevalence,
)
from flatlands.scenes.procedural import ProceduralConfig, generate_scene
from flatlands.scenes.scene import ROBOT_CEILING_M, BEVScene, SceneMetadata

RES = 0.1
REAL_MAPS = Path(__file__).resolve().parents[3] / "shared" / "data" / "real_maps"


def scene_from(floor: np.ndarray, valid: np.ndarray, res: float = RES) -> BEVScene:
    """A 2D-map scene: every valid non-floor cell a full-height obstacle."""
    height = np.where(valid & ~floor, ROBOT_CEILING_M, 0.0).astype(np.float32)
    return BEVScene(floor=floor, height=height, valid=valid, resolution_m=res,
                    origin_m=(0.0, 0.0), metadata=SceneMetadata("hand", "plan"))


def two_rooms(doors: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Room A 3 m x 4 m (rows 10:40, cols 10:50), a 0.1 m wall (col 50), room B
    3 m x 5 m (cols 51:101), a one-cell wall ring; ``doors`` are row ranges cut through
    the middle wall."""
    valid = np.zeros((50, 111), dtype=bool)
    valid[9:41, 9:102] = True
    floor = np.zeros_like(valid)
    floor[10:40, 10:50] = True
    floor[10:40, 51:101] = True
    for r0, r1 in doors:
        floor[r0:r1, 50] = True
    return floor, valid


def test_two_rooms_one_door_by_hand():
    floor, valid = two_rooms([(20, 29)])  # a 0.9 m door
    stats = layout_stats(scene_from(floor, valid))
    assert stats.room_count == 2
    assert stats.doorway_count == 1
    # Floor: 1200 + 1500 + 9 door cells of 0.01 m²; valid: 32 x 93 cells.
    assert stats.floor_area_m2 == pytest.approx(27.09)
    assert stats.valid_area_m2 == pytest.approx(29.76)
    assert stats.obstacle_fraction == pytest.approx((2976 - 2709) / 2976)
    small, large = sorted(stats.room_areas_m2)
    assert 12.0 - 1e-9 <= small <= 12.09 + 1e-9 and 15.0 - 1e-9 <= large <= 15.09 + 1e-9
    assert small + large == pytest.approx(27.09)
    assert stats.rooms_per_100m2 == pytest.approx(200 / 27.09)
    assert stats.doors_per_room == pytest.approx(0.5)


def test_two_doors_count_twice_and_a_wide_opening_merges():
    floor, valid = two_rooms([(12, 19), (28, 37)])  # 0.7 m and 0.9 m doors
    labels, n_rooms = segment_rooms(floor, RES)
    assert n_rooms == 2
    assert count_doorways(labels) == 2
    floor, valid = two_rooms([(15, 35)])  # a 2 m opening: one open-plan room
    stats = layout_stats(scene_from(floor, valid))
    assert stats.room_count == 1 and stats.doorway_count == 0
    assert stats.room_areas_m2[0] == pytest.approx(27.2)


def test_three_rooms_in_a_row():
    valid = np.ones((40, 130), dtype=bool)
    floor = np.zeros_like(valid)
    for c0 in (1, 44, 87):  # three 4.2 m x 3.8 m rooms, 0.1 m walls between
        floor[1:39, c0:c0 + 42] = True
    floor[10:19, 43] = True
    floor[20:28, 86] = True
    labels, n_rooms = segment_rooms(floor, RES)
    assert n_rooms == 3
    assert count_doorways(labels) == 2
    # Every floor cell belongs to a room (all reach a core).
    assert ((labels > 0) == floor).all()


def test_floor_without_core_has_no_room():
    floor = np.zeros((30, 200), dtype=bool)
    floor[10:20, 5:195] = True  # a 1 m wide corridor: nowhere 0.65 m from a wall
    labels, n_rooms = segment_rooms(floor, RES)
    assert n_rooms == 0 and not labels.any()
    stats = layout_stats(scene_from(floor, np.ones_like(floor)))
    assert stats.room_count == 0 and stats.doors_per_room == 0.0


def test_doorway_pieces_per_room_pair():
    # Three regions meeting at a point: one boundary piece, three room pairs.
    labels = np.array([[1, 1, 2, 2], [1, 1, 2, 2], [3, 3, 3, 3]])
    assert count_doorways(labels) == 3
    # The same pair meeting twice (split by a non-room cell) counts twice.
    labels = np.array([[1, 1, 1], [2, 0, 2], [2, 2, 2]])
    labels[0, 1] = 0
    assert count_doorways(labels) == 2


def test_analysis_grid_pools_finer_scenes_to_the_same_statistics():
    floor, valid = two_rooms([(20, 29)])
    coarse = layout_stats(scene_from(floor, valid))
    for factor in (2, 5):  # 0.05 m and 0.02 m versions of the same plan
        fine = scene_from(np.repeat(np.repeat(floor, factor, 0), factor, 1),
                          np.repeat(np.repeat(valid, factor, 0), factor, 1), RES / factor)
        grid = analysis_grid(fine)
        assert grid.resolution_m == pytest.approx(RES)
        assert (grid.floor == floor).all() and (grid.valid == valid).all()
        stats = layout_stats(fine)
        assert stats.room_count == coarse.room_count
        assert stats.doorway_count == coarse.doorway_count
        assert np.allclose(np.sort(stats.room_areas_m2), np.sort(coarse.room_areas_m2))


def test_prevalence_matches_brute_force_windows():
    rng = np.random.default_rng(3)
    valid = rng.random((37, 52)) < 0.8
    valid[:, :6] = False
    floor = valid & (rng.random(valid.shape) < 0.6)
    rows, cols = rng.integers(0, 37, 40), rng.integers(0, 52, 40)
    res, window = 0.5, 7.0  # half = 7 cells
    got = prevalence_at(floor, valid, rows, cols, res, window)
    for k, (r, c) in enumerate(zip(rows, cols, strict=True)):
        r0, r1, c0, c1 = max(0, r - 7), min(37, r + 7), max(0, c - 7), min(52, c + 7)
        v = valid[r0:r1, c0:c1].sum()
        expected = floor[r0:r1, c0:c1].sum() / v if v else np.nan
        assert got[k] == pytest.approx(expected, nan_ok=True)


def test_window_prevalence_of_uniform_and_half_floor_maps():
    valid = np.ones((300, 300), dtype=bool)
    assert (window_floor_prevalence(valid, valid, RES) == 1.0).all()
    floor = np.zeros_like(valid)
    floor[:, ::2] = True  # every other column: a 100-cell window holds 50 floor columns
    values = window_floor_prevalence(floor, valid, RES, n_windows=50, seed=1)
    inner = prevalence_at(floor, valid, np.full(3, 150), np.array([100, 150, 200]), RES)
    assert np.allclose(inner, 0.5)
    assert values.min() >= 0.5 - 1e-9  # clipped windows keep as many floor as wall columns


def test_summarise_pools_rooms_and_windows():
    def stats(areas: list[float], windows: list[float], doors: int) -> LayoutStats:
        return LayoutStats(floor_area_m2=100.0, valid_area_m2=125.0, obstacle_fraction=0.2,
                           room_areas_m2=np.array(areas), doorway_count=doors,
                           window_prevalence=np.array(windows))

    summary = summarise([stats([1, 2, 3], [0.5], 2), stats([4, 5], [0.7, 0.9], 4)])
    assert summary["room_area_m2"] == pytest.approx((2.0, 3.0, 4.0))
    assert summary["window_prevalence"][1] == pytest.approx(0.7)
    # rooms per 100 m²: 3 and 2; doors per room: 2/3 and 2.
    assert summary["rooms_per_100m2"][1] == pytest.approx(2.5)
    assert summary["doors_per_room"][1] == pytest.approx((2 / 3 + 2) / 2)
    assert np.isnan(summarise([])["room_area_m2"][1])


# Documented ranges (docs/procedural_scenes.md) of the batch statistics of generated
# scenes (seed 0): the median of each must fall inside. The real maps are offices and
# labs: the inter-quartile range of generated offices must overlap that of the IPA maps,
# the KTH maps or both pooled on every statistic, that of the whole mix on all but the
# room density, which homes raise (more, smaller rooms).
PROCEDURAL_MEDIAN_RANGES = {
    "room_area_m2": (8.0, 16.0),
    "rooms_per_100m2": (5.0, 11.0),
    "doors_per_room": (0.85, 1.3),
    "window_prevalence": (0.75, 0.9),
    "obstacle_fraction": (0.12, 0.26),
}
OFFICE_MEDIAN_RANGES = {
    "room_area_m2": (12.0, 22.0),
    "rooms_per_100m2": (3.0, 5.0),
    "doors_per_room": (1.1, 1.7),
    "window_prevalence": (0.84, 0.93),
    "obstacle_fraction": (0.09, 0.17),
}
SMALL_KTH = ("50052748", "50052749", "50052750", "50052751", "50052752", "50052753",
             "50052754")


def read_ros_png(png: Path) -> BEVScene:
    """A real map: 254 = floor, 0 = full-height obstacle, 205 = invalid."""
    import yaml

    resolution = float(yaml.safe_load(png.with_suffix(".yaml").read_text())["resolution"])
    image = np.asarray(Image.open(png))
    return scene_from(image == 254, image != 205, resolution)


@pytest.fixture(scope="module")
def procedural_summary() -> dict[str, tuple[float, float, float]]:
    return summarise([layout_stats(generate_scene(i, seed=0)) for i in range(40)])


@pytest.fixture(scope="module")
def office_summary() -> dict[str, tuple[float, float, float]]:
    offices = ProceduralConfig(kind_weights=(0.0, 1.0, 0.0))
    return summarise([layout_stats(generate_scene(i, 0, offices)) for i in range(16)])


@pytest.fixture(scope="module")
def real_summaries() -> dict[str, dict[str, tuple[float, float, float]]]:
    """Quartiles of the IPA maps, of the small KTH maps (the large ones take seconds),
    and of both sets pooled."""
    if not REAL_MAPS.is_dir():
        pytest.skip(f"real maps not found at {REAL_MAPS} (../shared/data is absent)")
    ipa = [layout_stats(read_ros_png(p)) for p in sorted((REAL_MAPS / "ipa").glob("*.png"))]
    kth = [layout_stats(read_ros_png(REAL_MAPS / "kth" / f"{name}.png"))
           for name in SMALL_KTH]
    return {"ipa": summarise(ipa), "kth": summarise(kth), "pooled": summarise(ipa + kth)}


def test_generated_batches_within_documented_ranges(procedural_summary, office_summary):
    for summary, ranges in ((procedural_summary, PROCEDURAL_MEDIAN_RANGES),
                            (office_summary, OFFICE_MEDIAN_RANGES)):
        for key, (lo, hi) in ranges.items():
            assert lo <= summary[key][1] <= hi, (key, summary[key])


def overlapping(ours: tuple[float, float, float], real: dict, key: str) -> list[str]:
    return [name for name, summary in real.items()
            if ours[0] <= summary[key][2] and summary[key][0] <= ours[2]]


def test_real_maps_statistics_are_sane(real_summaries):
    for summary in real_summaries.values():
        assert all(np.isfinite(summary[key]).all() for key in PROCEDURAL_MEDIAN_RANGES)
        assert 0.8 < summary["window_prevalence"][1] < 1.0
        assert 0.0 < summary["obstacle_fraction"][1] < 0.3


def test_generated_offices_overlap_real_maps(office_summary, real_summaries):
    for key in OFFICE_MEDIAN_RANGES:
        assert overlapping(office_summary[key], real_summaries, key), (
            key, office_summary[key], {n: s[key] for n, s in real_summaries.items()})


def test_generated_mix_overlaps_real_maps(procedural_summary, real_summaries):
    for key in ("room_area_m2", "doors_per_room", "window_prevalence", "obstacle_fraction"):
        assert overlapping(procedural_summary[key], real_summaries, key), (
            key, procedural_summary[key], {n: s[key] for n, s in real_summaries.items()})
