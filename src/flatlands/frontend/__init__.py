"""The RGB-D front end: one real camera frame to FlatLands evidence maps.

Modules:

- :mod:`~flatlands.frontend.intrinsics`: pinhole intrinsics (OpenCV convention);
- :mod:`~flatlands.frontend.depth_io`: loading metric depth maps and RGB images;
- :mod:`~flatlands.frontend.geometry`: back-projection, voxel down-sampling, outlier
  removal, RANSAC floor plane, the camera-to-floor frame;
- :mod:`~flatlands.frontend.bev`: rasterising floor-frame points to F_obs, O, V, U on the
  canonical grid;
- :mod:`~flatlands.frontend.validity`: frame acceptance checks and :class:`FrontEndError`.
"""

from flatlands.frontend.bev import (
    BEVConfig,
    BEVObservation,
    floor_frame_to_cells,
    rasterise,
    valid_region,
)
from flatlands.frontend.depth_io import load_depth, load_rgb
from flatlands.frontend.depth_model import DepthEstimate, DepthProEstimator
from flatlands.frontend.geometry import (
    FloorFrame,
    Plane,
    align_to_floor,
    backproject,
    fit_plane_ransac,
    refine_plane_svd,
    remove_statistical_outliers,
    voxel_downsample,
)
from flatlands.frontend.intrinsics import Intrinsics
from flatlands.frontend.segmentation import (
    GeometricFloorConfig,
    SegFormerFloorSegmenter,
    floor_class_ids,
    geometric_floor_mask,
)
from flatlands.frontend.validity import FrameChecks, FrontEndError, check_frame

__all__ = [
    "BEVConfig",
    "BEVObservation",
    "DepthEstimate",
    "DepthProEstimator",
    "FloorFrame",
    "FrameChecks",
    "FrontEndError",
    "GeometricFloorConfig",
    "Intrinsics",
    "Plane",
    "SegFormerFloorSegmenter",
    "align_to_floor",
    "backproject",
    "check_frame",
    "fit_plane_ransac",
    "floor_class_ids",
    "floor_frame_to_cells",
    "geometric_floor_mask",
    "load_depth",
    "load_rgb",
    "rasterise",
    "refine_plane_svd",
    "remove_statistical_outliers",
    "valid_region",
    "voxel_downsample",
]
