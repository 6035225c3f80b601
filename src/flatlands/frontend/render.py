"""Render a BEV scene as the virtual camera sees it: metric z-depth and floor labels.

This closes the loop between observation synthesis and the RGB-D front end: the 2.5-D
scene (:class:`~flatlands.scenes.scene.BEVScene`) becomes a triangle mesh
(:func:`scene_mesh`), and one ray per pixel centre of the SPEC §3 camera gives the depth
map and the per-pixel floor label a perfect sensor and segmenter would return
(:func:`render_view`). Feeding those to :func:`~flatlands.frontend.pipeline.observe_frame`
should reproduce the synthesis pipeline's evidence maps (``flatlands e2e``).

Frames: the mesh is in the scene's world frame (metres; x right, y up in the plan view,
z up, floor at z = 0; headings counter-clockwise from +x). Images use the OpenCV camera
frame (X right, Y down, Z forward along the optical axis) and the pixel-centre convention
of :class:`~flatlands.frontend.intrinsics.Intrinsics`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

from flatlands.frontend.intrinsics import Intrinsics
from flatlands.scenes.scene import BEVScene
from flatlands.synthesis.config import CameraConfig

FLOOR_ATTRIBUTE: str = "is_floor"
"""Key of the per-face floor label in ``mesh.face_attributes`` (bool ``(F,)``)."""


@dataclass(frozen=True, eq=False)
class RenderedView:
    """What a perfect RGB-D sensor and floor segmenter return for one camera pose.

    Attributes:
        depth_m: float32 ``(H, W)`` z-depth along the optical axis, metres; 0 where the
            pixel's ray hits nothing (it escapes through invalid cells or above the scene).
        floor_label: bool ``(H, W)``: the ray's first hit is the top of a floor cell.
        intrinsics: of the ``W x H`` image (:meth:`Intrinsics.from_fov`).
        camera_to_world: float64 ``(3, 3)``, columns = camera X, Y, Z in world coordinates.
        camera_origin_m: float64 ``(3,)`` world position of the optical centre.
    """

    depth_m: np.ndarray
    floor_label: np.ndarray
    intrinsics: Intrinsics
    camera_to_world: np.ndarray
    camera_origin_m: np.ndarray


class LabelSegmenter:
    """A floor "segmenter" that returns a given label image, whatever the RGB input.

    It has the ``segment(rgb)`` method :func:`~flatlands.frontend.pipeline.observe_frame`
    calls with ``floor="segformer"``, so rendered labels can stand in for a network.
    """

    def __init__(self, floor_label: np.ndarray) -> None:
        self.floor_label = np.asarray(floor_label, dtype=bool)

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        """The stored bool ``(H, W)`` label image (``rgb`` only has to match its size)."""
        if np.asarray(rgb).shape[:2] != self.floor_label.shape:
            raise ValueError(f"image {np.asarray(rgb).shape[:2]} does not match the labels "
                             f"{self.floor_label.shape}")
        return self.floor_label.copy()


# ------------------------------------------------------------------------- the mesh


def _runs(codes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximal runs of equal non-zero codes along each row of an int array ``(R, C)``.

    Returns:
        ``(row, start, stop)`` int64 ``(N,)``: run ``i`` covers ``codes[row, start:stop]``.
    """
    rows, cols = codes.shape
    padded = np.zeros((rows, cols + 2), dtype=codes.dtype)
    padded[:, 1:-1] = codes
    change = padded[:, 1:] != padded[:, :-1]  # (R, C + 1): a run boundary before column j
    boundary_row, boundary_col = np.nonzero(change)
    # boundaries come in row order; within a row, consecutive boundaries delimit segments
    same_row = boundary_row[1:] == boundary_row[:-1]
    starts, stops = boundary_col[:-1][same_row], boundary_col[1:][same_row]
    row = boundary_row[:-1][same_row]
    keep = codes[row, starts] != 0
    return row[keep], starts[keep], stops[keep]


def _quads(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of quads given as ``(N, 4, 3)`` corners in counter-clockwise
    order seen from the side the normal points to: two triangles each."""
    count = len(corners)
    vertices = corners.reshape(-1, 3)
    base = 4 * np.arange(count)[:, None]
    faces = np.concatenate([base + np.array([0, 1, 2]), base + np.array([0, 2, 3])])
    return vertices, faces


def _level_codes(scene: BEVScene) -> tuple[np.ndarray, np.ndarray]:
    """Per cell: the index of its surface height among the scene's distinct heights
    (``levels``; floor, holes and invalid cells are at height 0)."""
    surface = np.where(scene.valid & ~scene.floor, scene.height, np.float32(0))
    levels, index = np.unique(np.concatenate([[np.float32(0)], surface.ravel()]),
                              return_inverse=True)
    return index[1:].reshape(surface.shape).astype(np.int64), levels.astype(np.float64)


def scene_mesh(scene: BEVScene) -> trimesh.Trimesh:
    """The 2.5-D scene as a triangle mesh in its world frame.

    - every valid cell has a top face: floor cells at z = 0 (labelled floor), other cells
      at their obstacle height (a hole, height 0, gives a non-floor face at z = 0);
    - an obstacle is an extruded prism: side walls stand wherever the neighbouring cell's
      surface is lower (floor, a hole, a lower obstacle, an invalid cell or the raster's
      edge count as 0), from the neighbour's height up to the cell's, facing the neighbour;
    - invalid cells have no geometry, so rays through them escape (depth 0).

    Runs of cells with the same top face along a row become one quad, and so do runs of
    equal wall pieces along a wall (side walls facing north or south merge along the row,
    those facing east or west along the column), which keeps the triangle count near the
    number of height changes rather than the number of cells.

    Returns:
        the mesh (world frame, metres, outward normals, not processed: no vertex is
        merged) with the bool ``(F,)`` per-face label ``mesh.face_attributes["is_floor"]``
        (True on the top faces of floor cells; see :func:`face_is_floor`).
    """
    rows, cols = scene.shape
    res = float(scene.resolution_m)
    ox, oy = (float(v) for v in scene.origin_m)
    level, heights = _level_codes(scene)
    parts_vertices: list[np.ndarray] = []
    parts_faces: list[np.ndarray] = []
    parts_floor: list[np.ndarray] = []
    offset = 0

    def add(corners: np.ndarray, is_floor: np.ndarray) -> None:
        nonlocal offset
        vertices, faces = _quads(corners)
        parts_vertices.append(vertices)
        parts_faces.append(faces + offset)
        parts_floor.append(np.concatenate([is_floor, is_floor]))
        offset += len(vertices)

    # top faces: code 0 = invalid, 1 = floor, 2 + level = any other valid cell
    top = np.where(scene.valid, np.where(scene.floor, 1, 2 + level), 0)
    row, start, stop = _runs(top)
    if len(row):
        x0, x1 = ox + start * res, ox + stop * res
        y0 = oy + (rows - row - 1) * res
        y1 = y0 + res
        z = np.where(top[row, start] == 1, 0.0, heights[level[row, start]])
        corners = np.stack([np.stack([x0, y0, z], 1), np.stack([x1, y0, z], 1),
                            np.stack([x1, y1, z], 1), np.stack([x0, y1, z], 1)], axis=1)
        add(corners, top[row, start] == 1)

    # side walls between vertically adjacent cells: boundary b lies between rows b - 1
    # and b (b = 0 is the raster's top edge), at y = oy + (rows - b) * res
    padded = np.zeros((rows + 2, cols + 2), dtype=np.int64)
    padded[1:-1, 1:-1] = level
    levels_count = len(heights)
    above, below = padded[:-1, 1:-1], padded[1:, 1:-1]  # (rows + 1, cols)
    for higher, lower, facing_up in ((below, above, True), (above, below, False)):
        code = np.where(higher > lower, higher * levels_count + lower + 1, 0)
        b, start, stop = _runs(code)
        if not len(b):
            continue
        z_high = heights[higher[b, start]]
        z_low = heights[lower[b, start]]
        y = oy + (rows - b) * res
        x0, x1 = ox + start * res, ox + stop * res
        # counter-clockwise seen from the lower side: facing +y goes from +x to -x
        xa, xb = (x1, x0) if facing_up else (x0, x1)
        corners = np.stack([np.stack([xa, y, z_low], 1), np.stack([xb, y, z_low], 1),
                            np.stack([xb, y, z_high], 1), np.stack([xa, y, z_high], 1)],
                           axis=1)
        add(corners, np.zeros(len(b), dtype=bool))

    # side walls between horizontally adjacent cells: boundary b lies between columns
    # b - 1 and b, at x = ox + b * res; runs go down the rows of the transposed array
    left, right = padded[1:-1, :-1].T, padded[1:-1, 1:].T  # (cols + 1, rows)
    for higher, lower, facing_right in ((left, right, True), (right, left, False)):
        code = np.where(higher > lower, higher * levels_count + lower + 1, 0)
        b, start, stop = _runs(code)
        if not len(b):
            continue
        z_high = heights[higher[b, start]]
        z_low = heights[lower[b, start]]
        x = ox + b * res
        y_top, y_bottom = oy + (rows - start) * res, oy + (rows - stop) * res
        # counter-clockwise seen from the lower side: facing +x goes from -y to +y
        ya, yb = (y_bottom, y_top) if facing_right else (y_top, y_bottom)
        corners = np.stack([np.stack([x, ya, z_low], 1), np.stack([x, yb, z_low], 1),
                            np.stack([x, yb, z_high], 1), np.stack([x, ya, z_high], 1)],
                           axis=1)
        add(corners, np.zeros(len(b), dtype=bool))

    if not parts_faces:
        raise ValueError("the scene has no valid cell: nothing to mesh")
    return trimesh.Trimesh(vertices=np.concatenate(parts_vertices),
                           faces=np.concatenate(parts_faces), process=False,
                           face_attributes={FLOOR_ATTRIBUTE: np.concatenate(parts_floor)})


def face_is_floor(mesh: trimesh.Trimesh) -> np.ndarray:
    """The per-face floor label of a :func:`scene_mesh` mesh, bool ``(F,)``."""
    labels = mesh.face_attributes.get(FLOOR_ATTRIBUTE)
    if labels is None:
        raise ValueError(f"the mesh has no face attribute {FLOOR_ATTRIBUTE!r} (not made by "
                         "scene_mesh); pass the labels")
    return np.asarray(labels, dtype=bool)


# ------------------------------------------------------------------------- the camera


def camera_axes(heading_deg: float, pitch_deg: float = 0.0) -> np.ndarray:
    """Camera X (right), Y (down), Z (optical axis) in world coordinates, as the columns
    of a float64 ``(3, 3)`` rotation.

    The optical axis points along the heading (degrees counter-clockwise from +x), tilted
    up by ``pitch_deg`` (SPEC §3: positive looks up); X stays horizontal.
    """
    theta, pitch = math.radians(heading_deg), math.radians(pitch_deg)
    forward = np.array([math.cos(theta), math.sin(theta), 0.0])
    right = np.array([math.sin(theta), -math.cos(theta), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    axis_z = math.cos(pitch) * forward + math.sin(pitch) * up
    axis_y = math.sin(pitch) * forward - math.cos(pitch) * up
    return np.stack([right, axis_y, axis_z], axis=1)


def render_view(
    mesh: trimesh.Trimesh,
    floor_faces: np.ndarray | None,
    camera_position_xy_m: tuple[float, float] | np.ndarray,
    heading_deg: float,
    camera: CameraConfig | None = None,
) -> RenderedView:
    """Ray-cast the depth and floor labels of one camera pose.

    One ray per pixel centre ``(u, v)`` (integer coordinates), direction
    ``((u - cx) / fx, (v - cy) / fy, 1)`` in the camera frame, from the optical centre at
    ``camera.height_m`` above the floor position; the first hit
    (``mesh.ray.intersects_location(..., multiple_hits=False)``, Embree when ``embreex``
    is installed) gives the z-depth (the hit's distance projected on the optical axis)
    and the label of the face hit. Misses get depth 0 and no floor.

    Args:
        mesh: the scene's triangles (:func:`scene_mesh`).
        floor_faces: bool ``(F,)`` per-face floor label; ``None`` = the mesh's own
            (:func:`face_is_floor`).
        camera_position_xy_m: world ``(x, y)`` of the camera's floor position, metres.
        heading_deg: degrees counter-clockwise from +x.
        camera: the virtual camera (default :class:`CameraConfig`: 640 x 480, 90 deg HFOV,
            1.25 m, pitch 0).

    Returns:
        :class:`RenderedView`.
    """
    floor_faces = face_is_floor(mesh) if floor_faces is None else np.asarray(floor_faces,
                                                                              dtype=bool)
    if floor_faces.shape != (len(mesh.faces),):
        raise ValueError(f"the floor labels have shape {floor_faces.shape}, the mesh has "
                         f"{len(mesh.faces)} faces")
    camera = CameraConfig() if camera is None else camera
    intrinsics = Intrinsics.from_fov(camera.image_width, camera.image_height, camera.hfov_deg)
    axes = camera_axes(heading_deg, camera.pitch_deg)
    x_m, y_m = (float(v) for v in np.asarray(camera_position_xy_m, dtype=np.float64))
    origin = np.array([x_m, y_m, float(camera.height_m)])

    height, width = intrinsics.height, intrinsics.width
    v, u = np.mgrid[0:height, 0:width]
    rays_camera = np.stack([(u.ravel() - intrinsics.cx) / intrinsics.fx,
                            (v.ravel() - intrinsics.cy) / intrinsics.fy,
                            np.ones(u.size)], axis=1)
    directions = rays_camera @ axes.T
    origins = np.broadcast_to(origin, directions.shape)
    locations, index_ray, index_tri = mesh.ray.intersects_location(
        origins, directions, multiple_hits=False)
    depth = np.zeros(u.size, dtype=np.float64)
    floor = np.zeros(u.size, dtype=bool)
    depth[index_ray] = (np.asarray(locations) - origin) @ axes[:, 2]
    floor[index_ray] = floor_faces[index_tri]
    hit = depth > 0  # a hit behind the camera cannot happen for rays with Z = 1
    return RenderedView(
        depth_m=np.where(hit, depth, 0.0).reshape(height, width).astype(np.float32),
        floor_label=(floor & hit).reshape(height, width),
        intrinsics=intrinsics,
        camera_to_world=axes,
        camera_origin_m=origin,
    )


__all__ = [
    "FLOOR_ATTRIBUTE",
    "LabelSegmenter",
    "RenderedView",
    "camera_axes",
    "face_is_floor",
    "render_view",
    "scene_mesh",
]
