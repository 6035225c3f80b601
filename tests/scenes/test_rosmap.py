"""ROS occupancy maps: classes, world frame, modes, bad input, and the real example maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flatlands.errors import FlatLandsDataError
from flatlands.scenes.rosmap import RosMapConfig, find_rosmaps, load_rosmap_scene
from flatlands.scenes.scene import ROBOT_CEILING_M

REAL_MAPS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "real_maps"

FREE, OCCUPIED, UNKNOWN = 254, 0, 205


def _room_image() -> np.ndarray:
    """A 6 x 8 map: a wall ring (0) around free space (254), unknown (205) in one corner,
    and a free doorway in the right wall."""
    image = np.full((6, 8), FREE, dtype=np.uint8)
    image[0, :] = image[-1, :] = image[:, 0] = image[:, -1] = OCCUPIED
    image[0:2, 0:3] = UNKNOWN
    image[3, -1] = FREE
    return image


def _write_map(folder: Path, pixels: np.ndarray | Image.Image, name: str = "room",
               suffix: str = ".png", **fields) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    picture = pixels if isinstance(pixels, Image.Image) else Image.fromarray(pixels)
    picture.save(folder / f"{name}{suffix}")
    meta = {"image": f"{name}{suffix}", "resolution": 0.1, "origin": [1.5, -2.0, 0.0],
            "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
    meta.update(fields)
    lines = [f"{key}: {value}" for key, value in meta.items() if value is not None]
    path = folder / f"{name}.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_classes_follow_the_pixels(tmp_path):
    image = _room_image()
    scene = load_rosmap_scene(_write_map(tmp_path, image))
    assert scene.shape == image.shape
    assert np.array_equal(scene.floor, image == FREE)
    assert np.array_equal(scene.obstacles, image == OCCUPIED)
    assert np.array_equal(~scene.valid, image == UNKNOWN)
    assert np.all(scene.height[image == OCCUPIED] == np.float32(ROBOT_CEILING_M))
    assert np.all(scene.height[image != OCCUPIED] == 0)
    assert scene.resolution_m == 0.1 and scene.origin_m == (1.5, -2.0)
    assert scene.metadata.scene_id == "room" and scene.metadata.source == "rosmap"
    assert scene.metadata.source_path == str(tmp_path / "room.yaml")


def test_world_position_of_a_pixel(tmp_path):
    image = _room_image()
    scene = load_rosmap_scene(_write_map(tmp_path, image))
    rows = image.shape[0]
    # Pixel (row 3, col 7) is the doorway; ROS: x = ox + (col + .5) r, y = oy + (H-row-.5) r.
    x = 1.5 + 7.5 * 0.1
    y = -2.0 + (rows - 3 - 0.5) * 0.1
    cx, cy = scene.cell_centre(3, 7)
    assert (float(cx), float(cy)) == pytest.approx((x, y))
    floor, height, valid = scene.lookup(np.array([x]), np.array([y]))
    assert floor[0] and valid[0] and height[0] == 0
    # The bottom-left pixel's lower-left corner is the YAML origin.
    row, col = scene.cell_of(1.5 + 1e-9, -2.0 + 1e-9)
    assert (int(row), int(col)) == (rows - 1, 0)


def test_negate_inverts_the_probability(tmp_path):
    image = _room_image()
    plain = load_rosmap_scene(_write_map(tmp_path / "a", image))
    negated = load_rosmap_scene(_write_map(tmp_path / "b", 255 - image, negate=1))
    for layer in ("floor", "valid", "height"):
        assert np.array_equal(getattr(plain, layer), getattr(negated, layer))


def test_thresholds_are_strict_and_configurable(tmp_path):
    # p = (255 - v) / 255: v=100 -> 0.608, v=204 -> 0.2, v=230 -> 0.098.
    image = np.array([[100, 204, 230, 254]], dtype=np.uint8)
    loose = load_rosmap_scene(_write_map(tmp_path / "a", image, occupied_thresh=0.6,
                                         free_thresh=0.1))
    assert loose.obstacles.tolist() == [[True, False, False, False]]
    assert loose.floor.tolist() == [[False, False, True, True]]
    assert loose.valid.tolist() == [[True, False, True, True]]
    # p exactly at a threshold is neither free nor occupied: unknown.
    exact = load_rosmap_scene(_write_map(tmp_path / "b", np.array([[204, 254]], np.uint8),
                                         free_thresh=51 / 255))
    assert exact.valid.tolist() == [[False, True]]


def test_rgb_is_averaged_and_scale_mode_drops_transparent_pixels(tmp_path):
    rgba = np.zeros((2, 3, 4), dtype=np.uint8)
    rgba[..., 3] = 255
    rgba[0, 0, :3] = (254, 254, 254)  # free
    rgba[0, 1, :3] = (255, 255, 0)  # mean 170: p = 0.33 -> unknown
    rgba[0, 2, :3] = (10, 0, 5)  # occupied
    rgba[1, :, :3] = 254
    rgba[1, 2, 3] = 0  # transparent free pixel
    trinary = load_rosmap_scene(_write_map(tmp_path / "t", Image.fromarray(rgba, "RGBA")))
    assert trinary.floor.tolist() == [[True, False, False], [True, True, True]]
    assert trinary.obstacles.tolist() == [[False, False, True], [False, False, False]]
    scale = load_rosmap_scene(_write_map(tmp_path / "s", Image.fromarray(rgba, "RGBA"),
                                         mode="scale"))
    assert scale.floor.tolist() == [[True, False, False], [True, True, False]]
    assert not scale.valid[1, 2]


def test_raw_mode_reads_occupancy_percent(tmp_path):
    image = np.array([[0, 10, 50, 100, 255]], dtype=np.uint8)
    scene = load_rosmap_scene(_write_map(tmp_path, image, mode="raw"))
    assert scene.floor.tolist() == [[True, True, False, False, False]]
    assert scene.obstacles.tolist() == [[False, False, False, True, False]]
    assert scene.valid.tolist() == [[True, True, False, True, False]]


def test_pgm_and_config_source_and_height(tmp_path):
    path = _write_map(tmp_path, _room_image(), suffix=".pgm")
    scene = load_rosmap_scene(path, RosMapConfig(source="KTH", obstacle_height_m=0.9))
    assert scene.metadata.source == "KTH"
    assert set(np.unique(scene.height[scene.obstacles]).tolist()) == {np.float32(0.9)}


@pytest.mark.parametrize(("fields", "rule"), [
    ({"resolution": None}, "no 'resolution'"),
    ({"origin": None}, "no 'origin'"),
    ({"image": None}, "no 'image'"),
    ({"resolution": -0.1}, "not positive"),
    ({"occupied_thresh": 0.1, "free_thresh": 0.5}, "out of order"),
    ({"occupied_thresh": 1.5}, r"\[0, 1\]"),
    ({"origin": [0.0, 0.0, 0.3]}, "yaw"),
    ({"mode": "fuzzy"}, "unknown mode"),
    ({"negate": 2}, "negate"),
])
def test_bad_yaml_fields(tmp_path, fields, rule):
    path = _write_map(tmp_path, _room_image(), **fields)
    with pytest.raises(FlatLandsDataError, match=rule) as raised:
        load_rosmap_scene(path)
    assert raised.value.where == str(path)


def test_missing_files_unreadable_image_and_empty_floor(tmp_path):
    with pytest.raises(FlatLandsDataError, match="not found"):
        load_rosmap_scene(tmp_path / "nothing.yaml")
    missing_image = _write_map(tmp_path / "m", _room_image())
    (tmp_path / "m" / "room.png").unlink()
    with pytest.raises(FlatLandsDataError, match="not found"):
        load_rosmap_scene(missing_image)
    garbage = _write_map(tmp_path / "g", _room_image())
    (tmp_path / "g" / "room.png").write_bytes(b"not a png at all")
    with pytest.raises(FlatLandsDataError, match="unreadable"):
        load_rosmap_scene(garbage)
    walls_only = _write_map(tmp_path / "w", np.zeros((4, 4), np.uint8))
    with pytest.raises(FlatLandsDataError, match="empty floor"):
        load_rosmap_scene(walls_only)
    broken = tmp_path / "broken.yaml"
    broken.write_text("image: room.png\nresolution: [0.05\norigin: [0, 0, 0]\n")
    with pytest.raises(FlatLandsDataError) as raised:
        load_rosmap_scene(broken)
    assert raised.value.rule == ("not a readable YAML map file at line 3, column 7: "
                                 "expected ',' or ']', but got ':'")  # one line


def test_find_rosmaps(tmp_path):
    b = _write_map(tmp_path / "site" / "b", _room_image(), name="b_map")
    a = _write_map(tmp_path / "a", _room_image(), name="a_map")
    (tmp_path / "params.yaml").write_text("robot_radius: 0.3\n")  # not a map
    broken = tmp_path / "z_broken.yaml"
    broken.write_text("image: [unclosed\n")  # kept so the build reports it
    hidden = tmp_path / ".cache"
    _write_map(hidden, _room_image(), name="hidden")
    assert find_rosmaps(tmp_path) == sorted([a, b, broken])
    with pytest.raises(FlatLandsDataError, match="not a folder"):
        find_rosmaps(tmp_path / "missing")


@pytest.mark.parametrize("name", ["kth/50010535_PLAN1", "ipa/office_a"])
def test_real_map_counts_and_origin(name):
    yaml_path = REAL_MAPS / f"{name}.yaml"
    if not yaml_path.is_file():
        pytest.skip(f"real maps not available at {REAL_MAPS} (../shared/data)")
    pixels = np.asarray(Image.open(yaml_path.with_suffix(".png")).convert("L"))
    scene = load_rosmap_scene(yaml_path, RosMapConfig(source=name.split("/")[0].upper()))
    assert int(scene.floor.sum()) == int((pixels == FREE).sum())
    assert int(scene.obstacles.sum()) == int((pixels == OCCUPIED).sum())
    assert int((~scene.valid).sum()) == int((pixels == UNKNOWN).sum())
    assert scene.metadata.scene_id == yaml_path.stem
    # The first wall pixel in reading order: its world position from the YAML arithmetic.
    import yaml

    meta = yaml.safe_load(yaml_path.read_text())
    row, col = map(int, np.argwhere(pixels == OCCUPIED)[0])
    res, (ox, oy, _) = meta["resolution"], meta["origin"]
    x = ox + (col + 0.5) * res
    y = oy + (pixels.shape[0] - row - 0.5) * res
    cx, cy = scene.cell_centre(row, col)
    assert (float(cx), float(cy)) == pytest.approx((x, y))
    floor, height, valid = scene.lookup(np.array([x]), np.array([y]))
    assert valid[0] and not floor[0] and height[0] == np.float32(ROBOT_CEILING_M)
