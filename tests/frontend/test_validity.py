"""Frame acceptance thresholds, checked at and around each limit."""

from __future__ import annotations

import pytest

from flatlands.frontend import FrameChecks, FrontEndError, check_frame


def reason(*args, **kwargs) -> str:
    with pytest.raises(FrontEndError) as caught:
        check_frame(*args, **kwargs)
    assert str(caught.value) == f"frame rejected: {caught.value.reason}"
    assert isinstance(caught.value, ValueError)
    return caught.value.reason


def test_floor_pixel_count_limit():
    check_frame(100, 2000, 0.9)  # exactly at the limit passes (100 / 2000 = 5 %)
    assert reason(99, 1980, 0.9) == "only 99 floor pixels (need >= 100)"
    assert reason(42, 640 * 480, 0.9) == "only 42 floor pixels (need >= 100)"


def test_floor_coverage_limit():
    check_frame(15360, 640 * 480, 0.9)  # exactly 5 %
    assert reason(15359, 640 * 480, 0.9) == (
        "floor covers 4.9997 % of the image (need >= 5 %)")  # 4.99967: not "5.0"
    assert reason(9523, 640 * 480, 0.9) == "floor covers 3.1 % of the image (need >= 5 %)"
    check_frame(9523, 640 * 480, 0.9, FrameChecks(min_floor_coverage=0.03))


def test_inlier_ratio_limit():
    check_frame(20000, 640 * 480, 0.60)
    assert reason(20000, 640 * 480, 0.52) == "RANSAC inlier ratio 0.52 (need >= 0.60)"
    assert reason(20000, 640 * 480, 0.5999) == "RANSAC inlier ratio 0.5999 (need >= 0.60)"
    check_frame(20000, 640 * 480, 0.52, FrameChecks(min_inlier_ratio=0.5))


def test_first_failing_check_is_reported():
    assert reason(10, 100, 0.1).startswith("only 10 floor pixels")
    assert reason(200, 100_000, 0.1).startswith("floor covers 0.2 %")
    custom = FrameChecks(min_floor_pixels=5, min_floor_coverage=0.0, min_inlier_ratio=0.0)
    check_frame(5, 10**9, 0.0, custom)


def test_bad_arguments():
    with pytest.raises(ValueError, match="total_pixels"):
        check_frame(1, 0, 0.9)
    with pytest.raises(ValueError, match="inlier_ratio"):
        check_frame(200, 1000, float("nan"))
