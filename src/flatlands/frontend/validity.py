"""Front-end frame rejection: the error type and the per-frame acceptance checks.

A frame the front end cannot turn into a trustworthy BEV observation (too little floor,
a floor plane that does not fit, a degenerate camera pose) is rejected with a
:class:`FrontEndError` that says why, in words a user can act on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


class FrontEndError(ValueError):
    """A frame is rejected. ``reason`` says why; the message is ``frame rejected: <reason>``."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(f"frame rejected: {reason}")


@dataclass(frozen=True)
class FrameChecks:
    """Acceptance thresholds for one RGB-D frame (all limits inclusive: ``>=`` passes).

    Attributes:
        min_floor_pixels: floor pixels with a valid depth needed.
        min_floor_coverage: those pixels as a fraction of all image pixels.
        min_inlier_ratio: RANSAC floor-plane inliers as a fraction of the fitted points.
    """

    min_floor_pixels: int = 100
    min_floor_coverage: float = 0.05
    min_inlier_ratio: float = 0.60


def _shown(value: float, limit: float, digits: int) -> str:
    """``value`` with ``digits`` decimals, more if rounding would make it read as ``limit``."""
    for places in range(digits, digits + 5):
        text = f"{value:.{places}f}"
        if value >= limit or text != f"{limit:.{places}f}":
            return text
    return f"{value:.{digits + 5}f}"


def check_frame(
    floor_pixels: int,
    total_pixels: int,
    inlier_ratio: float,
    checks: FrameChecks | None = None,
) -> None:
    """Reject a frame that has too little floor or a poorly fitting floor plane.

    The checks run in this order and the first one that fails is reported:
    floor pixel count, floor coverage (``floor_pixels / total_pixels``), inlier ratio.

    Args:
        floor_pixels: image pixels labelled floor that have a valid depth.
        total_pixels: all pixels of the image (``width * height``), >= 1.
        inlier_ratio: fraction in ``[0, 1]`` of the fitted floor points within the RANSAC
            threshold of the refined plane.
        checks: thresholds (default :class:`FrameChecks`).

    Raises:
        FrontEndError: e.g. ``only 42 floor pixels (need >= 100)``,
            ``floor covers 3.1 % of the image (need >= 5 %)``,
            ``RANSAC inlier ratio 0.52 (need >= 0.60)``.
        ValueError: if ``total_pixels < 1`` or ``inlier_ratio`` is not finite.
    """
    checks = FrameChecks() if checks is None else checks
    if total_pixels < 1:
        raise ValueError(f"total_pixels must be >= 1, got {total_pixels}")
    if not math.isfinite(inlier_ratio):
        raise ValueError(f"inlier_ratio must be finite, got {inlier_ratio}")
    if floor_pixels < checks.min_floor_pixels:
        raise FrontEndError(
            f"only {floor_pixels} floor pixels (need >= {checks.min_floor_pixels})"
        )
    coverage = floor_pixels / total_pixels
    if coverage < checks.min_floor_coverage:
        percent, limit = 100.0 * coverage, 100.0 * checks.min_floor_coverage
        raise FrontEndError(
            f"floor covers {_shown(percent, limit, 1)} % of the image (need >= {limit:g} %)"
        )
    if inlier_ratio < checks.min_inlier_ratio:
        raise FrontEndError(
            f"RANSAC inlier ratio {_shown(inlier_ratio, checks.min_inlier_ratio, 2)} "
            f"(need >= {checks.min_inlier_ratio:.2f})"
        )
