"""Pinhole camera intrinsics (OpenCV convention).

Pixel ``(u, v)`` is column ``u``, row ``v``; the integer coordinates name the pixel's
*centre*, so the image spans ``[-0.5, width - 0.5] x [-0.5, height - 0.5]``. A camera-frame
point ``(X, Y, Z)`` (X right, Y down, Z forward, metres) projects to
``u = fx X / Z + cx``, ``v = fy Y / Z + cy``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an image of ``width x height`` pixels.

    Attributes:
        fx, fy: focal lengths in pixels (> 0).
        cx, cy: principal point in pixels (pixel-centre convention, see module doc).
        width, height: image size in pixels (>= 1).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"intrinsics {name} must be a finite number > 0, got {value}")
        for name in ("cx", "cy"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"intrinsics {name} must be finite, got {value}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if not (math.isfinite(value) and float(value).is_integer() and value >= 1):
                raise ValueError(f"intrinsics {name} must be an integer >= 1, got {value}")
            object.__setattr__(self, name, int(value))

    @classmethod
    def from_focal(cls, width: int, height: int, focal_px: float) -> Intrinsics:
        """Square pixels (``fx = fy = focal_px``), principal point at ``(width / 2, height / 2)``.

        ``width / 2`` is the usual nominal principal point of datasets and of OpenCV; in the
        pixel-centre convention the exact image centre is ``(width - 1) / 2``, half a pixel
        to the left. The test renderer and the virtual camera use ``width / 2``.
        """
        return cls(fx=float(focal_px), fy=float(focal_px), cx=width / 2.0, cy=height / 2.0,
                   width=width, height=height)

    @classmethod
    def from_fov(cls, width: int, height: int, horizontal_fov_deg: float) -> Intrinsics:
        """Square pixels with ``fx = fy = 0.5 width / tan(hfov / 2)``; principal point as
        :meth:`from_focal` (``cx = width / 2``, ``cy = height / 2``).

        640 x 480 at 90 deg gives ``fx = fy = 320``, ``(cx, cy) = (320, 240)``.
        """
        if not 0.0 < horizontal_fov_deg < 180.0:
            raise ValueError(
                f"horizontal_fov_deg must be in (0, 180), got {horizontal_fov_deg}"
            )
        focal = 0.5 * width / math.tan(math.radians(horizontal_fov_deg) / 2.0)
        return cls.from_focal(width, height, focal)

    @property
    def horizontal_fov_deg(self) -> float:
        """Horizontal field of view, ``2 atan(width / (2 fx))``, in degrees."""
        return math.degrees(2.0 * math.atan(0.5 * self.width / self.fx))

    @property
    def vertical_fov_deg(self) -> float:
        """Vertical field of view, ``2 atan(height / (2 fy))``, in degrees."""
        return math.degrees(2.0 * math.atan(0.5 * self.height / self.fy))

    def scaled(self, width: int, height: int) -> Intrinsics:
        """Intrinsics of the same camera after resizing the image to ``width x height``.

        A resize maps the image rectangle onto the new one (corner to corner), so in the
        pixel-centre convention ``u' + 0.5 = (u + 0.5) sx`` with ``sx = width / self.width``:
        ``fx' = fx sx`` and ``cx' = (cx + 0.5) sx - 0.5`` (likewise ``y``).
        """
        if width < 1 or height < 1:
            raise ValueError(f"scaled size must be >= 1 x 1, got {width} x {height}")
        scale_x, scale_y = width / self.width, height / self.height
        return Intrinsics(
            fx=self.fx * scale_x, fy=self.fy * scale_y,
            cx=(self.cx + 0.5) * scale_x - 0.5, cy=(self.cy + 0.5) * scale_y - 0.5,
            width=width, height=height,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain ``{"fx", "fy", "cx", "cy", "width", "height"}`` (JSON-ready); the fields are
        the constructor's arguments, so ``Intrinsics(**k.to_dict()) == k``."""
        return asdict(self)
