"""Loading depth maps and images: what is accepted, and every rejection naming the file."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from flatlands.errors import FlatLandsDataError
from flatlands.frontend import load_depth, load_rgb


def save_npy(path, values) -> str:
    np.save(path, values)
    return str(path)


def test_npy_metres_round_trip_and_non_finite_to_zero(tmp_path):
    values = np.full((4, 5), 2.5, dtype=np.float64)
    values[0, 0], values[1, 1], values[2, 2] = np.nan, np.inf, -np.inf
    depth = load_depth(save_npy(tmp_path / "d.npy", values), expected_shape=(4, 5))
    assert depth.dtype == np.float32 and depth.shape == (4, 5)
    assert depth[0, 0] == depth[1, 1] == depth[2, 2] == 0.0
    assert depth[3, 4] == 2.5 and (depth > 0).sum() == 17


def test_png16_round_trips_with_its_scale(tmp_path):
    millimetres = np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000 + 1
    millimetres[0, 0] = 0
    millimetres[2, 3] = 65535
    path = tmp_path / "depth.png"
    Image.fromarray(millimetres).save(path)
    depth = load_depth(path, depth_scale=1000.0, expected_shape=(3, 4))
    assert depth.dtype == np.float32
    assert np.array_equal(depth, (millimetres / 1000.0).astype(np.float32))
    assert depth[2, 3] == pytest.approx(65.535)


def test_integer_npy_uses_the_scale(tmp_path):
    path = save_npy(tmp_path / "mm.npy", np.array([[1250, 0], [500, 3000]], dtype=np.uint16))
    assert load_depth(path, depth_scale=1000.0) == pytest.approx(np.array([[1.25, 0],
                                                                            [0.5, 3.0]]))
    with pytest.raises(FlatLandsDataError, match="needs --depth-scale"):
        load_depth(path)


def error_of(path, **kwargs) -> FlatLandsDataError:
    with pytest.raises(FlatLandsDataError) as caught:
        load_depth(path, **kwargs)
    assert str(path) in str(caught.value) and caught.value.where == str(path)
    return caught.value


def test_missing_file(tmp_path):
    assert "not found" in error_of(tmp_path / "nothing.npy").rule


def test_wrong_size(tmp_path):
    path = save_npy(tmp_path / "small.npy", np.ones((240, 320), dtype=np.float32))
    assert error_of(path, expected_shape=(480, 640)).rule == (
        "depth is 320 x 240, the image is 640 x 480")


def test_all_zero_and_nothing_finite(tmp_path):
    zeros = save_npy(tmp_path / "zero.npy", np.zeros((4, 4), dtype=np.float32))
    assert "no valid measurement" in error_of(zeros).rule
    nans = save_npy(tmp_path / "nan.npy", np.full((4, 4), np.nan))
    assert "no valid measurement" in error_of(nans).rule


def test_png_without_scale(tmp_path):
    path = tmp_path / "depth.png"
    Image.fromarray(np.ones((3, 4), dtype=np.uint16)).save(path)
    assert "needs --depth-scale" in error_of(path).rule


def test_npy_of_three_dims(tmp_path):
    path = save_npy(tmp_path / "rgb.npy", np.ones((4, 4, 3), dtype=np.float32))
    assert "2-D" in error_of(path).rule


def test_negative_values(tmp_path):
    values = np.ones((4, 4), dtype=np.float32)
    values[1, 2] = -0.5
    assert "1 negative values" in error_of(save_npy(tmp_path / "neg.npy", values)).rule


def test_other_rejections(tmp_path):
    grey = tmp_path / "grey.png"
    Image.fromarray(np.full((3, 4), 9, dtype=np.uint8)).save(grey)
    assert "16-bit" in error_of(grey, depth_scale=1000.0).rule
    garbage = tmp_path / "broken.png"
    garbage.write_bytes(b"not a png at all")
    assert "cannot read" in error_of(garbage, depth_scale=1000.0).rule
    broken_npy = tmp_path / "broken.npy"
    broken_npy.write_bytes(b"\x93NUMPY garbage")
    assert "cannot read" in error_of(broken_npy).rule
    empty_npy = tmp_path / "empty.npy"  # numpy raises EOFError on an empty file
    empty_npy.write_bytes(b"")
    assert "cannot read" in error_of(empty_npy).rule
    empty_png = tmp_path / "empty.png"
    empty_png.write_bytes(b"")
    assert "cannot read" in error_of(empty_png, depth_scale=1000.0).rule
    exr = tmp_path / "depth.exr"
    exr.write_bytes(b"")
    assert "unsupported depth format" in error_of(exr).rule
    strings = save_npy(tmp_path / "text.npy", np.array([["a", "b"]]))
    assert "real numbers" in error_of(strings).rule
    assert "depth scale" in error_of(grey, depth_scale=0.0).rule


def test_load_rgb(tmp_path):
    grey = tmp_path / "grey.png"
    Image.fromarray(np.arange(12, dtype=np.uint8).reshape(3, 4)).save(grey)
    rgb = load_rgb(grey)
    assert rgb.dtype == np.uint8 and rgb.shape == (3, 4, 3)
    assert np.array_equal(rgb[..., 0], np.arange(12).reshape(3, 4))
    assert np.array_equal(rgb[..., 0], rgb[..., 2])
    for path, words in [(tmp_path / "missing.jpg", "not found"),
                        (tmp_path / "bad.jpg", "cannot read")]:
        if words == "cannot read":
            path.write_bytes(b"\xff\xd8 truncated")
        with pytest.raises(FlatLandsDataError, match=words) as caught:
            load_rgb(path)
        assert str(path) in str(caught.value)
