"""Observation synthesis: egocentric transform, pooling order, acceptance, curation,
the r_cond filter, determinism and metadata (SPEC §2, §3, §6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatlands.grid import area_pool_binary
from flatlands.io.release import read_release, write_release
from flatlands.observation import Observation
from flatlands.quantities import r_cond
from flatlands.scenes.scene import BEVScene, SceneMetadata
from flatlands.synthesis.camera import CameraPose
from flatlands.synthesis.config import SynthesisConfig
from flatlands.synthesis.observe import (
    REJECTION_RULES,
    Rejection,
    assign_split,
    egocentric_layers,
    observe_scene,
    pool_binary,
    synthesize,
)
from flatlands.synthesis.visibility import viewshed

CONFIG = SynthesisConfig()
CANVAS_CAMERA = CONFIG.canvas_camera_rc            # (770.0, 514.0)
FINE_PER_METRE = CONFIG.cells_per_metre * CONFIG.supersampling


class Plan:
    """A scene drawn with world-coordinate boxes (x right, y up, metres)."""

    def __init__(self, width_m: float, depth_m: float, resolution: float = 0.05,
                 origin: tuple[float, float] = (0.0, 0.0)) -> None:
        self.resolution, self.origin = resolution, origin
        self.rows, self.cols = round(depth_m / resolution), round(width_m / resolution)
        self.height = np.zeros((self.rows, self.cols), np.float32)
        self.valid = np.ones((self.rows, self.cols), bool)
        self.holes = np.zeros((self.rows, self.cols), bool)

    def box(self, x0: float, y0: float, x1: float, y1: float) -> tuple[slice, slice]:
        res, (ox, oy) = self.resolution, self.origin
        c0, c1 = round((x0 - ox) / res), round((x1 - ox) / res)
        r0, r1 = self.rows - round((y1 - oy) / res), self.rows - round((y0 - oy) / res)
        return slice(max(r0, 0), max(r1, 0)), slice(max(c0, 0), max(c1, 0))

    def obstacle(self, x0, y0, x1, y1, z=1.25) -> Plan:
        self.height[self.box(x0, y0, x1, y1)] = z
        return self

    def hole(self, x0, y0, x1, y1) -> Plan:
        """Valid, not floor, height 0 (a step down)."""
        self.holes[self.box(x0, y0, x1, y1)] = True
        return self

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """World ``(x, y)`` of every cell centre, ``(rows, cols)`` each."""
        rows, cols = np.indices((self.rows, self.cols))
        x = self.origin[0] + (cols + 0.5) * self.resolution
        y = self.origin[1] + (self.rows - rows - 0.5) * self.resolution
        return x, y

    def invalid_outside(self, keep: np.ndarray) -> Plan:
        self.valid &= keep
        return self

    def scene(self, scene_id: str = "plan", source_path: str | None = None) -> BEVScene:
        height = np.where(self.valid & ~self.holes, self.height, 0).astype(np.float32)
        floor = self.valid & ~self.holes & (height == 0)
        scene = BEVScene(floor=floor, height=height, valid=self.valid.copy(),
                         resolution_m=self.resolution, origin_m=self.origin,
                         metadata=SceneMetadata("Procedural", scene_id,
                                                source_path=source_path,
                                                extra={"generator": "test"}))
        scene.check()
        return scene


def two_rooms(source_path: str | None = "/data/two_rooms.json") -> BEVScene:
    """10 m x 6 m: two rooms split by a wall with a 0.9 m door, a table, a bed, a pillar."""
    plan = Plan(11.0, 7.0, resolution=0.025, origin=(-0.5, -0.5))
    keep = np.zeros_like(plan.valid)
    keep[plan.box(-0.1, -0.1, 10.1, 6.1)] = True
    plan.invalid_outside(keep)
    for box in ((-0.1, -0.1, 10.1, 0.0), (-0.1, 6.0, 10.1, 6.1), (-0.1, -0.1, 0.0, 6.1),
                (10.0, -0.1, 10.1, 6.1), (6.0, 0.0, 6.1, 2.5), (6.0, 3.4, 6.1, 6.0)):
        plan.obstacle(*box)
    plan.obstacle(2.0, 2.0, 3.2, 2.8, z=0.75)          # table
    plan.obstacle(7.0, 4.0, 9.0, 5.6, z=0.5)           # bed
    plan.obstacle(4.5, 4.5, 4.8, 4.8)                  # pillar
    return plan.scene("two_rooms", source_path)


# ---------------------------------------------------------------- egocentric canvas


@pytest.mark.parametrize("heading", [0.0, 90.0, 180.0, 270.0, 30.0])
def test_a_marker_two_metres_ahead_lands_51_2_cells_above_the_camera(heading):
    plan = Plan(20.0, 20.0, resolution=0.02, origin=(-2.0, -2.0))
    camera = (8.01, 7.99)
    theta = math.radians(heading)
    forward_dir = np.array([math.cos(theta), math.sin(theta)])
    right_dir = np.array([math.sin(theta), -math.cos(theta)])      # clockwise from forward
    ahead = np.array(camera) + 2.0 * forward_dir
    side = np.array(camera) + 1.0 * right_dir
    plan.obstacle(*(ahead - 0.1), *(ahead + 0.1), z=0.5)
    plan.obstacle(*(side - 0.1), *(side + 0.1), z=0.9)
    scene = plan.scene()
    floor, height, valid = egocentric_layers(scene, CameraPose(*camera, heading), CONFIG)
    assert valid.all() and floor.shape == (1024, 1024)
    for z, forward_m, right_m in ((0.5, 2.0, 0.0), (0.9, 0.0, 1.0)):
        # boxes are drawn on whole scene cells: take the drawn cells' centre as the truth
        rows, cols = np.nonzero(scene.height == np.float32(z))
        drawn = np.array([c.mean() for c in scene.cell_centre(rows, cols)]) - camera
        assert drawn @ forward_dir == pytest.approx(forward_m, abs=0.02)
        assert drawn @ right_dir == pytest.approx(right_m, abs=0.02)
        marker_r, marker_c = np.nonzero(height == np.float32(z))
        assert marker_r.mean() + 0.5 == pytest.approx(
            CANVAS_CAMERA[0] - FINE_PER_METRE * (drawn @ forward_dir), abs=0.6)
        assert marker_c.mean() + 0.5 == pytest.approx(
            CANVAS_CAMERA[1] + FINE_PER_METRE * (drawn @ right_dir), abs=0.6)
    # canonical grid: 2 m ahead = 51.2 cells above the centre of cell (192, 128)
    rows_c, cols_c = np.nonzero(area_pool_binary(height == np.float32(0.5), 4))
    assert 192.5 - (rows_c.mean() + 0.5) == pytest.approx(51.2, abs=0.6)
    assert cols_c.mean() + 0.5 == pytest.approx(128.5, abs=0.6)


def random_scene(width_m: float, resolution: float, seed: int) -> BEVScene:
    """Noise layers (so that any misplaced cell shows): random floor, valid and heights."""
    rng = np.random.default_rng(seed)
    cells = round(width_m / resolution)
    valid = rng.random((cells, cells)) < 0.9
    floor = valid & (rng.random((cells, cells)) < 0.6)
    height = np.where(valid & ~floor, rng.integers(0, 6, (cells, cells)) * 0.25, 0)
    scene = BEVScene(floor=floor, height=height.astype(np.float32), valid=valid,
                     resolution_m=resolution, origin_m=(-width_m / 2, -width_m / 3),
                     metadata=SceneMetadata("Procedural", "noise"))
    scene.check()
    return scene


@pytest.mark.parametrize(("width_m", "pose"), [
    (12.0, CameraPose(0.3, 1.1, 130.0)),        # the canvas runs off the scene
    (24.0, CameraPose(0.01, 4.02, 47.0)),       # the canvas lies inside it
])
def test_canvas_is_scene_lookup_at_the_canvas_cell_centres(width_m, pose):
    scene = random_scene(width_m, 0.05, seed=int(width_m))
    floor, height, valid = egocentric_layers(scene, pose, CONFIG)
    n, cell = CONFIG.canvas_size, CONFIG.canvas_cell_m
    rows, cols = np.indices((n, n))
    forward = (CANVAS_CAMERA[0] - (rows + 0.5)) * cell
    right = (cols + 0.5 - CANVAS_CAMERA[1]) * cell
    theta = math.radians(pose.heading_deg)
    x = pose.x_m + forward * math.cos(theta) + right * math.sin(theta)
    y = pose.y_m + forward * math.sin(theta) - right * math.cos(theta)
    expect_floor, expect_height, expect_valid = scene.lookup(x, y)
    assert floor.dtype == valid.dtype == np.bool_ and height.dtype == np.float32
    assert (floor == expect_floor).mean() > 0.9999
    assert (valid == expect_valid).mean() > 0.9999
    assert (height == expect_height).mean() > 0.9999
    assert valid.mean() > 0.3 and floor.mean() > 0.2


@pytest.mark.parametrize("factor", [1, 2, 4, 8])
def test_pool_binary_is_area_pool_binary(factor):
    rng = np.random.default_rng(factor)
    values = rng.random((128, 128)) < rng.random((128, 1))
    assert np.array_equal(pool_binary(values, factor), area_pool_binary(values, factor))


# ---------------------------------------------------------------- one observation


def open_floor() -> BEVScene:
    return Plan(24.0, 24.0, resolution=0.05, origin=(-12.0, -12.0)).scene("open")


def test_open_floor_gives_the_closed_form_wedge():
    obs = synthesize(open_floor(), CameraPose(0.0, 0.0, 50.0), CONFIG, obs_id="open")
    assert isinstance(obs, Observation)
    assert obs.floor.all() and obs.valid.all()
    ahead = (192 + 0.5) / 25.6
    left, right = (128 + 0.5) / 25.6, (256 - 128 - 0.5) / 25.6
    nearest = CONFIG.camera.nearest_floor_m
    area = sum(0.5 * (min(ahead, side) ** 2 - nearest**2) + max(0, ahead - side) * side
               for side in (left, right))          # 90 deg wedge cut by the map's sides
    assert float(r_cond(obs.observed_floor, obs.floor)) == pytest.approx(area / 100, rel=0.01)
    assert obs.metadata["observation"]["conditional_signal_ratio"] == pytest.approx(area / 100,
                                                                                    rel=0.01)


def test_synthesize_pools_in_the_spec_order_and_keeps_the_invariants():
    scene = two_rooms()
    pose = CameraPose(1.0, 3.0, 0.0)
    obs = synthesize(scene, pose, CONFIG, obs_id="room")
    assert isinstance(obs, Observation)
    obs.check()
    floor, height, valid = egocentric_layers(scene, pose, CONFIG)
    observed = viewshed(height, valid, CONFIG.canvas_cell_m, CANVAS_CAMERA, CONFIG.camera)
    fine = Observation("fine", floor=floor, valid=valid, observed_floor=floor & observed,
                       unobserved=valid & ~observed)
    pooled = fine.pooled(4)
    for name in ("floor", "valid", "observed_floor", "unobserved"):
        assert np.array_equal(getattr(obs, name), getattr(pooled, name)), name
    assert obs.observed_floor.sum() > 50 and (obs.valid & ~obs.floor & obs.observed).any()
    assert obs.split is None and obs.source == "Procedural"


def wall_ahead(distance_m: float) -> BEVScene:
    """Open floor with a full-height wall across the view of a camera at (0, 0) looking
    along +y, ``distance_m`` ahead, 3 canonical cells thick (scene cells of 1/51.2 m)."""
    plan = Plan(25.0, 25.0, resolution=1 / 51.2, origin=(-12.5, -12.5))
    return plan.obstacle(-12.5, distance_m, 12.5, distance_m + 3 / 25.6).scene("wall")


def test_acceptance_valid_coverage():
    plan = Plan(2.0, 2.0, resolution=0.02, origin=(-1.0, -1.0))      # 4 m^2 of 100
    result = synthesize(plan.scene(), CameraPose(0.0, 0.0, 90.0), CONFIG, obs_id="small")
    assert result == Rejection("acceptance", "valid_coverage")
    relaxed = SynthesisConfig(min_valid_fraction=0.03)
    assert synthesize(plan.scene(), CameraPose(0.0, 0.0, 90.0), relaxed,
                      obs_id="small") != Rejection("acceptance", "valid_coverage")


def test_acceptance_floor_cells():
    plan = Plan(14.0, 14.0, resolution=0.02, origin=(-7.0, -7.0)).hole(-7, -7, 7, 7)
    plan.holes[plan.box(-0.1, -0.1, 0.1, 0.1)] = False             # 0.04 m^2 = 26 cells
    scene = plan.scene()
    assert synthesize(scene, CameraPose(0.0, 0.0, 90.0), CONFIG,
                      obs_id="f") == Rejection("acceptance", "floor_cells")
    relaxed = SynthesisConfig(min_floor_cells=20)
    assert synthesize(scene, CameraPose(0.0, 0.0, 90.0), relaxed,
                      obs_id="f").rule == "observed_floor_cells"  # then nothing seen


def test_acceptance_observed_floor_cells():
    result = synthesize(wall_ahead(1.2), CameraPose(0.0, 0.0, 90.0), CONFIG, obs_id="w")
    assert result == Rejection("acceptance", "observed_floor_cells")


def test_curation_empty_eval_region():
    # only a wedge in front of the camera is mapped, and all of it is in view
    plan = Plan(24.0, 24.0, resolution=0.02, origin=(-12.0, -12.0))
    x, y = plan.cell_centres()
    plan.invalid_outside((y > 2.0) & (y < 7.0) & (np.abs(x) < 0.8 * y))
    result = synthesize(plan.scene(), CameraPose(0.0, 0.0, 90.0), CONFIG, obs_id="wedge")
    assert result == Rejection("curation", "empty_eval_region")


def test_curation_camera_off_floor():
    plan = Plan(24.0, 24.0, resolution=0.02, origin=(-12.0, -12.0)).hole(-0.06, -0.06,
                                                                         0.06, 0.06)
    result = synthesize(plan.scene(), CameraPose(0.0, 0.0, 90.0), CONFIG, obs_id="hole")
    assert result == Rejection("curation", "camera_off_floor")


def test_r_cond_filter_and_its_closed_form():
    wall = 64.5 / 25.6                       # 2.52 m: the wall's face on a canonical row edge
    scene = wall_ahead(wall)
    pose = CameraPose(0.0, 0.0, 90.0)
    assert synthesize(scene, pose, CONFIG, obs_id="w") == Rejection("r_cond",
                                                                    "below_min_r_cond")
    obs = synthesize(scene, pose, SynthesisConfig(min_r_cond=0.0), obs_id="w")
    assert isinstance(obs, Observation)
    # the floor seen is the 90 deg wedge between 1.667 m and the wall: wall^2 - 1.667^2 m^2
    seen_cells = (wall**2 - CONFIG.camera.nearest_floor_m**2) * 25.6**2
    assert obs.observed_floor.sum() == pytest.approx(seen_cells, rel=0.01)
    assert obs.floor.sum() == 256 * 256 - 256 * 3    # all but the wall
    ratio = obs.metadata["observation"]["conditional_signal_ratio"]
    assert ratio == pytest.approx(seen_cells / obs.floor.sum(), rel=0.01) and ratio < 0.1


def test_every_rule_is_reachable_or_guaranteed():
    # "invariants" cannot fail by construction (the pooling order enforces them); the
    # others are triggered above
    assert set(REJECTION_RULES) == {"acceptance", "curation", "r_cond"}
    assert REJECTION_RULES["curation"] == ("empty_eval_region", "invariants",
                                           "camera_off_floor")


# ---------------------------------------------------------------- a whole scene


def test_observe_scene_counts_add_up_and_outputs_are_valid():
    config = SynthesisConfig(per_scene=6, max_attempts=60)
    observations, counts = observe_scene(two_rooms(), config, seed=3,
                                         make_id=lambda k: f"two_rooms_{k:03d}")
    assert counts["accepted"] == 6
    assert counts["attempts"] == counts["accepted"] + counts["rejected.acceptance"]
    assert counts["accepted"] == (counts["kept"] + counts["rejected.curation"]
                                  + counts["rejected.r_cond"])
    for stage, rules in REJECTION_RULES.items():
        assert counts[f"rejected.{stage}"] == sum(counts[f"rejected.{stage}.{r}"]
                                                  for r in rules)
    assert len(observations) == counts["kept"] > 0
    assert [o.obs_id for o in observations] == [f"two_rooms_{k:03d}"
                                                 for k in range(len(observations))]
    for obs in observations:
        obs.check()
        assert obs.observed_floor.sum() >= 50 and obs.floor.sum() >= 100
        assert float(r_cond(obs.observed_floor, obs.floor)) >= 0.10


def test_observe_scene_is_deterministic_under_the_seed():
    config = SynthesisConfig(per_scene=3, max_attempts=40)
    scene = two_rooms()
    first = observe_scene(scene, config, seed=11, make_id=str)
    again = observe_scene(scene, config, seed=11, make_id=str)
    other = observe_scene(scene, config, seed=12, make_id=str)
    assert first[1] == again[1]
    assert len(first[0]) == len(again[0]) > 0
    for a, b in zip(first[0], again[0], strict=True):
        assert np.array_equal(a.stacked(), b.stacked()) and a.metadata == b.metadata
    poses = [o.metadata["observation"]["camera_position_m"] for o in first[0]]
    assert poses != [o.metadata["observation"]["camera_position_m"] for o in other[0]]


def test_count_after_filters_and_max_attempts():
    scene = two_rooms()
    kept = SynthesisConfig(per_scene=4, max_attempts=200, count_after_filters=True)
    observations, counts = observe_scene(scene, kept, seed=0, make_id=str)
    assert counts["kept"] == len(observations) == 4
    capped = SynthesisConfig(per_scene=24, max_attempts=5)
    _, counts = observe_scene(scene, capped, seed=0, make_id=str)
    assert counts["attempts"] == 5


def test_metadata_is_complete_and_regenerates_the_observation(tmp_path):
    scene = two_rooms()
    observations, _ = observe_scene(scene, SynthesisConfig(per_scene=3, max_attempts=40),
                                    seed=5, make_id=lambda k: f"two_rooms_{k:03d}")
    obs = observations[0]
    meta = obs.metadata
    observation, scene_meta = meta["observation"], meta["scene"]
    for key in ("camera_position_m", "heading_deg", "camera_px", "camera_cell", "hfov_deg",
                "vfov_deg", "pixel_counts", "coverage", "conditional_signal_ratio"):
        assert key in observation, key
    assert observation["camera_cell"] == [192, 128] and observation["camera_px"] == [128, 192]
    assert observation["vfov_deg"] == pytest.approx(73.7398, abs=1e-4)
    assert scene_meta["source_path"] == "/data/two_rooms.json"
    assert scene_meta["scene_id"] == "two_rooms" and scene_meta["dataset"] == "Procedural"
    assert scene_meta["area_m2"] == pytest.approx(scene.floor_area_m2)
    assert scene_meta["grid_size"] == 256 and scene_meta["resolution"] == 10.0 / 256
    assert scene_meta["axis_transform"] == "identity" and scene_meta["floor_height_m"] == 0.0
    assert meta["provenance"]["original_obs_id"] == "obs_000"
    assert meta["crop"]["canvas_size"] == 1024 and meta["crop"]["supersampling"] == 4
    assert observation["heading_deg"] % 10 == 0
    pose = CameraPose(*observation["camera_position_m"], observation["heading_deg"])
    again = synthesize(scene, pose, SynthesisConfig(), obs_id=obs.obs_id,
                       original_obs_id="obs_000")
    assert np.array_equal(again.stacked(), obs.stacked()) and again.metadata == meta

    for index, item in enumerate(observations):
        assign_split(item, ("train", "val", "test")[index % 3])
    assert observations[1].metadata["provenance"]["original_path"] == (
        "validation/Procedural/two_rooms/observations/obs_001")
    write_release(observations, tmp_path / "release")
    back = {o.obs_id: o for o in read_release(tmp_path / "release").observations}
    for item in observations:
        assert np.array_equal(back[item.obs_id].stacked(), item.stacked())
        assert back[item.obs_id].split == item.split
        assert back[item.obs_id].source == "Procedural"
