"""The RGB-D front end: one real camera frame to FlatLands evidence maps.

Modules:

- :mod:`~flatlands.frontend.intrinsics`: pinhole intrinsics (OpenCV convention);
- :mod:`~flatlands.frontend.depth_io`: loading metric depth maps and RGB images;
- :mod:`~flatlands.frontend.geometry`: back-projection, voxel down-sampling, outlier
  removal, RANSAC floor plane, the camera-to-floor frame;
- :mod:`~flatlands.frontend.bev`: rasterising floor-frame points to F_obs, O, V, U on the
  canonical grid;
- :mod:`~flatlands.frontend.validity`: frame acceptance checks and :class:`FrontEndError`;
- :mod:`~flatlands.frontend.depth_model`: Depth Pro (``transformers``, local folder);
- :mod:`~flatlands.frontend.segmentation`: SegFormer floor class and the geometric segmenter;
- :mod:`~flatlands.frontend.pipeline`: :func:`observe_frame`, one frame to evidence maps;
- :mod:`~flatlands.frontend.outputs`: completions, the output folder, the ROS map pair.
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
from flatlands.frontend.outputs import Completion, complete_observation, write_outputs
from flatlands.frontend.pipeline import (
    FrameObservation,
    FrontEndConfig,
    observe_frame,
    segment_floor,
)
from flatlands.frontend.rosmap_writer import write_ros_map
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
    "Completion",
    "DepthEstimate",
    "DepthProEstimator",
    "FloorFrame",
    "FrameChecks",
    "FrameObservation",
    "FrontEndConfig",
    "FrontEndError",
    "GeometricFloorConfig",
    "Intrinsics",
    "Plane",
    "SegFormerFloorSegmenter",
    "align_to_floor",
    "backproject",
    "check_frame",
    "complete_observation",
    "fit_plane_ransac",
    "floor_class_ids",
    "floor_frame_to_cells",
    "geometric_floor_mask",
    "load_depth",
    "load_rgb",
    "observe_frame",
    "rasterise",
    "refine_plane_svd",
    "remove_statistical_outliers",
    "segment_floor",
    "valid_region",
    "voxel_downsample",
    "write_outputs",
    "write_ros_map",
]
