"""Mesh scene source: a triangle mesh (PLY, OBJ, anything trimesh reads) -> :class:`BEVScene`.

Steps (all heights in metres, in the z-up world frame after the axis transform):

1. **Read** the file with trimesh (``process=False``, so vertex and face order are the
   file's). For PLY the vertices, polygons and every scalar vertex/face property are taken
   from trimesh's raw parse (``mesh.metadata['_ply_raw']``): trimesh 5 does not copy PLY
   custom properties into ``vertex_attributes``/``face_attributes``, and it reorders faces
   when a file mixes triangles and quads, so polygons are fan-triangulated here and each
   triangle keeps its polygon's properties. OBJ files carry no per-face label fields that
   trimesh exposes (group and object names are merged or dropped), so an OBJ's floor always
   comes from the height rule.
2. **Axis transform** (:mod:`flatlands.scenes.axes`).
3. **Floor.** With a label field (the first of ``label_fields`` found, per-face before
   per-vertex): floor faces are those whose label is a floor id (per-vertex labels: all three
   vertices are floor); the floor height is the median height of the floor-labelled vertices.
   Without labels: the floor height is the ``floor_percentile`` (15th) percentile of the
   heights of all face-referenced vertices, and floor faces are those whose three vertices
   lie within ``floor_tolerance_m`` of it.
4. **Robot ceiling.** The non-floor faces are clipped against the plane
   ``floor + ceiling_m``: the part above is dropped (a ceiling at 2.5 m vanishes), the part
   below is kept (a 2.5 m wall becomes a 1.25 m one).
5. **Rasterise** on a raster whose cells are aligned to multiples of ``resolution_m`` in
   world x and y. The floor layer is the polygon fill of the floor faces projected on the
   xy plane (a cell is covered when its centre lies in a face). Obstacle heights: per cell,
   the largest height above the floor of the clipped non-floor faces, from the face plane at
   covered cell centres and from samples every half cell along every face edge, so that
   vertical faces (walls, table sides), whose projection has no area, still mark the cells
   of their footprint. A cell is an obstacle when that height exceeds
   ``floor_tolerance_m``; obstacle cells are not floor (a table's footprint is not floor).
6. **Validity**: floor or obstacle, with enclosed holes filled (a gap in a scanned floor
   that is surrounded by the scene is a defined non-floor cell, not outside the scan).

Bad input raises :class:`FlatLandsDataError` naming the file and the rule.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from flatlands.errors import FlatLandsDataError
from flatlands.scenes.axes import AXIS_TRANSFORMS, apply_axis_transform
from flatlands.scenes.scene import ROBOT_CEILING_M, BEVScene, SceneMetadata

DEFAULT_LABEL_FIELDS: tuple[str, ...] = (
    "label", "semantic", "semantic_label", "category_id", "class", "nyu40", "nyu40_id",
)
"""Per-face / per-vertex property names looked for, in order (matched case-insensitively).
``label`` is ScanNet's ``*_vh_clean_2.labels.ply`` vertex field (NYU40 ids), ``NYU40`` the
3RScan one. Instance fields such as 3RScan's ``objectId`` are not semantic classes and are
only used when named explicitly."""

DEFAULT_FLOOR_LABELS: tuple[int | str, ...] = (2, "floor")
"""Floor ids and names: 2 is the floor class in NYU40 (ScanNet, 3RScan) and mpcat40
(Matterport3D); names are resolved to ids through ``label_names``."""

FLOOR_FROM: tuple[str, ...] = ("auto", "labels", "height")
"""``auto``: labels when a label field is present, else the height rule; ``labels``: a
label field is required; ``height``: labels are ignored."""

_CHUNK_PAIRS = 1 << 20  # (triangle, cell) pairs per vectorised step: bounds memory to ~100 MB


@dataclass(frozen=True)
class MeshSourceConfig:
    """How a mesh becomes a BEV scene (see the module doc for the steps).

    Attributes:
        source: source data set name written to the scene metadata.
        scene_id: scene identifier; ``None`` for the file stem.
        axis_transform: ``identity``, ``swap_yz`` (y-up source) or ``flip_z`` (z-down source),
            see :mod:`flatlands.scenes.axes`.
        resolution_m: cell side of the scene raster, metres.
        floor_from: ``auto``, ``labels`` or ``height`` (see :data:`FLOOR_FROM`).
        floor_labels: floor label ids (int) and names (str, resolved through ``label_names``).
        label_names: optional ``(id, name)`` table for the label field; a name matches a
            string in ``floor_labels`` when it equals it or has it as a word
            (case-insensitive: ``floor``, ``Floor_01``, ``wood floor``).
        label_fields: property names to look for, in order (case-insensitive).
        floor_percentile: percentile of vertex heights taken as the floor without labels.
        floor_tolerance_m: half-width of the floor band without labels; also the lowest
            height that counts as an obstacle.
        ceiling_m: robot ceiling above the floor; geometry above is removed, in (0, 1.25].
        max_cells: largest raster allowed (rows x cols); larger means wrong units or axes.
    """

    source: str = "Mesh"
    scene_id: str | None = None
    axis_transform: str = "identity"
    resolution_m: float = 0.02
    floor_from: str = "auto"
    floor_labels: tuple[int | str, ...] = DEFAULT_FLOOR_LABELS
    label_names: tuple[tuple[int, str], ...] = ()
    label_fields: tuple[str, ...] = DEFAULT_LABEL_FIELDS
    floor_percentile: float = 15.0
    floor_tolerance_m: float = 0.05
    ceiling_m: float = ROBOT_CEILING_M
    max_cells: int = 64_000_000

    def __post_init__(self) -> None:
        check_source_config(self)


def check_source_config(config: Any) -> None:
    """Validate the fields mesh and point-cloud configs share; raise ``ValueError``."""
    if config.axis_transform not in AXIS_TRANSFORMS:
        raise ValueError(f"axis_transform {config.axis_transform!r} is not one of "
                         f"{sorted(AXIS_TRANSFORMS)}")
    if config.floor_from not in FLOOR_FROM:
        raise ValueError(f"floor_from {config.floor_from!r} is not one of {FLOOR_FROM}")
    if not (math.isfinite(config.resolution_m) and config.resolution_m > 0):
        raise ValueError(f"resolution_m must be positive, got {config.resolution_m}")
    if not 0 <= config.floor_percentile <= 100:
        raise ValueError(f"floor_percentile must be in [0, 100], got {config.floor_percentile}")
    if not (math.isfinite(config.floor_tolerance_m) and config.floor_tolerance_m >= 0):
        raise ValueError(f"floor_tolerance_m must be >= 0, got {config.floor_tolerance_m}")
    if not 0 < config.ceiling_m <= ROBOT_CEILING_M:
        raise ValueError(f"ceiling_m must be in (0, {ROBOT_CEILING_M}], got {config.ceiling_m}")
    if config.floor_tolerance_m >= config.ceiling_m:
        raise ValueError("floor_tolerance_m must be below ceiling_m")
    if config.max_cells <= 0:
        raise ValueError(f"max_cells must be positive, got {config.max_cells}")
    for label in config.floor_labels:
        if isinstance(label, bool) or not isinstance(label, int | str):
            raise ValueError(f"floor_labels entries must be int ids or str names, got {label!r}")
    for entry in config.label_names:
        if len(entry) != 2 or not isinstance(entry[0], int) or not isinstance(entry[1], str):
            raise ValueError(f"label_names entries must be (int id, str name), got {entry!r}")


# --------------------------------------------------------------------------- reading


@dataclass
class ScanGeometry:
    """Geometry read from a mesh or point-cloud file, in the file's own frame.

    Attributes:
        vertices: float64 ``(N, 3)`` coordinates.
        faces: int64 ``(M, 3)`` triangle vertex indices (``M`` may be 0).
        vertex_properties: name -> ``(N,)`` array of each scalar per-vertex property.
        face_properties: name -> ``(M,)`` array of each scalar per-face property, repeated
            over the triangles of a polygon.
        file_format: lower-case file extension without the dot (``ply``, ``obj``...).
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_properties: dict[str, np.ndarray] = field(default_factory=dict)
    face_properties: dict[str, np.ndarray] = field(default_factory=dict)
    file_format: str = ""


def read_scan(path: str | Path) -> ScanGeometry:
    """Read a mesh or point cloud with trimesh.

    Raises:
        FlatLandsDataError: the file is missing, unreadable, corrupt, or holds no vertices
            (the rule says which).
    """
    import trimesh  # deferred: importing trimesh costs ~0.3 s

    path = Path(path)
    if not path.is_file():
        raise FlatLandsDataError(path, "file not found or not a regular file")
    file_format = path.suffix.lower().lstrip(".")
    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as error:  # trimesh raises many types for corrupt input
        raise FlatLandsDataError(
            path, f"cannot read as a {file_format or 'mesh'} file: "
                  f"{type(error).__name__}: {error}") from error

    raw = getattr(loaded, "metadata", {}).get("_ply_raw") if file_format == "ply" else None
    if raw is not None:
        geometry = _geometry_from_ply_raw(raw, path)
    else:
        geometry = _geometry_from_trimesh(loaded, path)
    geometry.file_format = file_format
    if len(geometry.vertices) == 0:
        raise FlatLandsDataError(path, "the file holds no vertices")
    if not np.isfinite(geometry.vertices).all():
        raise FlatLandsDataError(path, "non-finite vertex coordinates")
    if len(geometry.faces) and (geometry.faces.min() < 0
                                or geometry.faces.max() >= len(geometry.vertices)):
        raise FlatLandsDataError(path, "a face refers to a vertex index out of range")
    return geometry


def _ply_columns(element: dict[str, Any]) -> dict[str, np.ndarray]:
    """Scalar properties of one raw PLY element as 1-D arrays (list properties skipped)."""
    data = element.get("data")
    columns: dict[str, np.ndarray] = {}
    if isinstance(data, dict):  # ASCII: name -> (n, 1) arrays, lists as (n, k) or object
        for name, values in data.items():
            values = np.asarray(values)
            if values.dtype != object and values.ndim == 2 and values.shape[1] == 1:
                columns[name] = values[:, 0]
            elif values.dtype != object and values.ndim == 1:
                columns[name] = values
    elif isinstance(data, np.ndarray) and data.dtype.names:  # binary: structured array
        for name in data.dtype.names:
            values = data[name]
            if values.dtype.names is None and values.ndim == 1:
                columns[name] = values
    return columns


def _ply_polygons(face_data: Any) -> list[tuple[np.ndarray, np.ndarray]]:
    """Polygons of a raw PLY face element as ``[(polygon_index (n,), vertex_ids (n, k))]``."""
    indices: Any = None
    if isinstance(face_data, np.ndarray) and face_data.dtype.names is None:
        indices = face_data  # trimesh's fast path: a plain (n, k) index array
    elif isinstance(face_data, np.ndarray):
        for name in ("vertex_indices", "vertex_index"):
            if name in face_data.dtype.names:
                indices = face_data[name]
                if indices.dtype.names:  # binary lists: (count, ids) fields
                    indices = indices[indices.dtype.names[-1]]
                break
    elif isinstance(face_data, dict):
        for name in ("vertex_indices", "vertex_index"):
            if name in face_data:
                indices = face_data[name]
                break
    if indices is None:
        return []
    indices = np.asarray(indices)
    if indices.dtype != object:
        return [(np.arange(len(indices)), indices.reshape(len(indices), -1).astype(np.int64))]
    lengths = np.array([len(polygon) for polygon in indices])
    groups = []
    for length in np.unique(lengths):
        members = np.flatnonzero(lengths == length)
        groups.append((members, np.stack([np.asarray(indices[i], np.int64) for i in members])))
    return groups


def _fan_triangulate(groups: list[tuple[np.ndarray, np.ndarray]]
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Fan-triangulate polygon groups; returns ``(triangles (T, 3), polygon_of (T,))``."""
    triangles, polygon_of = [np.zeros((0, 3), np.int64)], [np.zeros(0, np.int64)]
    for members, polygons in groups:
        for corner in range(1, polygons.shape[1] - 1):
            triangles.append(polygons[:, [0, corner, corner + 1]])
            polygon_of.append(members)
    triangles_all, polygon_all = np.concatenate(triangles), np.concatenate(polygon_of)
    order = np.argsort(polygon_all, kind="stable")  # keep the file's polygon order
    return triangles_all[order], polygon_all[order]


def _geometry_from_ply_raw(raw: dict[str, Any], path: Path) -> ScanGeometry:
    vertex_columns = _ply_columns(raw["vertex"]) if "vertex" in raw else {}
    if not all(axis in vertex_columns for axis in "xyz"):
        if "vertex" in raw and raw["vertex"].get("length", 0):
            raise FlatLandsDataError(path, "PLY vertices lack x, y, z properties")
        return ScanGeometry(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    vertices = np.column_stack([vertex_columns[axis] for axis in "xyz"]).astype(np.float64)
    vertex_properties = {name: values for name, values in vertex_columns.items()
                         if name not in ("x", "y", "z")}
    faces, face_properties = np.zeros((0, 3), np.int64), {}
    if "face" in raw and raw["face"].get("length", 0):
        triangles, polygon_of = _fan_triangulate(_ply_polygons(raw["face"]["data"]))
        faces = triangles
        face_properties = {name: values[polygon_of]
                           for name, values in _ply_columns(raw["face"]).items()}
    return ScanGeometry(vertices, faces, vertex_properties, face_properties)


def _geometry_from_trimesh(loaded: Any, path: Path) -> ScanGeometry:
    import trimesh

    parts: list[tuple[np.ndarray, np.ndarray]] = []  # (vertices, faces) in a common frame
    if isinstance(loaded, trimesh.Scene):
        for node in loaded.graph.nodes_geometry:
            transform, geometry_name = loaded.graph[node]
            geometry = loaded.geometry[geometry_name]
            vertices = np.asarray(getattr(geometry, "vertices", np.zeros((0, 3))), np.float64)
            if vertices.ndim != 2 or vertices.shape[1] != 3:
                continue  # 2-D paths and the like carry no 3D geometry
            vertices = vertices @ transform[:3, :3].T + transform[:3, 3]
            faces = np.asarray(getattr(geometry, "faces", np.zeros((0, 3))), np.int64)
            parts.append((vertices, faces.reshape(-1, 3)))
    elif hasattr(loaded, "vertices"):
        vertices = np.asarray(loaded.vertices, np.float64).reshape(-1, 3)
        faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), np.int64).reshape(-1, 3)
        parts.append((vertices, faces))
    else:
        raise FlatLandsDataError(path, f"trimesh read a {type(loaded).__name__}, "
                                       "neither a mesh nor a point cloud")
    if not parts:
        return ScanGeometry(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    offsets = np.cumsum([0] + [len(v) for v, _ in parts])
    vertices = np.concatenate([v for v, _ in parts])
    faces = np.concatenate([f + offset for (_, f), offset in zip(parts, offsets[:-1],
                                                                 strict=True)])
    geometry = ScanGeometry(vertices, faces)
    if not isinstance(loaded, trimesh.Scene):  # custom attributes of a single mesh
        for source, target, count in (
            (getattr(loaded, "vertex_attributes", {}), geometry.vertex_properties, len(vertices)),
            (getattr(loaded, "face_attributes", {}), geometry.face_properties, len(faces)),
        ):
            for name, values in dict(source).items():
                values = np.asarray(values)
                if values.ndim == 1 and len(values) == count and values.dtype != object:
                    target[name] = values
    return geometry


# --------------------------------------------------------------------------- labels


@dataclass(frozen=True)
class LabelField:
    """The label field a scene's floor was taken from.

    Attributes:
        element: ``face`` or ``vertex``.
        name: the property name as spelled in the file.
        values: int64 ``(M,)`` (faces) or ``(N,)`` (vertices) label ids; -1 for non-finite.
    """

    element: str
    name: str
    values: np.ndarray


def find_label_field(geometry: ScanGeometry, label_fields: tuple[str, ...],
                     elements: tuple[str, ...] = ("face", "vertex")) -> LabelField | None:
    """First property of ``label_fields`` present (per field: per-face, then per-vertex)."""
    for wanted in label_fields:
        for element in elements:
            properties = (geometry.face_properties if element == "face"
                          else geometry.vertex_properties)
            for name, values in properties.items():
                if name.lower() == wanted.lower() and values.dtype.kind in "biuf":
                    values = np.asarray(values, dtype=np.float64)
                    ids = np.where(np.isfinite(values), np.rint(values), -1).astype(np.int64)
                    return LabelField(element, name, ids)
    return None


def floor_label_ids(floor_labels: tuple[int | str, ...],
                    label_names: tuple[tuple[int, str], ...]) -> set[int]:
    """Resolve ``floor_labels`` to label ids (ints as given, names via ``label_names``)."""
    ids = {label for label in floor_labels if isinstance(label, int)}
    wanted = [label.lower() for label in floor_labels if isinstance(label, str)]
    for label_id, name in label_names:
        lowered = name.lower()
        words = re.split(r"[^0-9a-z]+", lowered)
        if any(lowered == label or label in words for label in wanted):
            ids.add(int(label_id))
    return ids


def describe_properties(geometry: ScanGeometry) -> str:
    """One line naming the scalar properties found, for error messages."""
    return (f"face properties {sorted(geometry.face_properties) or 'none'}, "
            f"vertex properties {sorted(geometry.vertex_properties) or 'none'}")


def no_floor_label_rule(labels: LabelField, floor_ids: set[int]) -> str:
    """Error rule for a label field in which no value is a floor id."""
    present = np.unique(labels.values)
    shown = ", ".join(str(v) for v in present[:20]) + (" ..." if len(present) > 20 else "")
    return (f"no floor found: no {labels.element} has a floor label in field "
            f"{labels.name!r} (floor ids {sorted(floor_ids)}; values present: {shown}); "
            "set floor_labels, or floor_from='height'")


def percentile_floor_height(heights: np.ndarray, percentile: float) -> float:
    """Floor height without labels: the ``percentile`` of ``heights`` (metres)."""
    return float(np.percentile(heights, percentile))


# --------------------------------------------------------------------------- raster frame


@dataclass(frozen=True)
class RasterFrame:
    """A raster aligned to multiples of ``resolution_m`` covering a world xy box.

    Grid coordinates ``(u, v)`` are world ``(x, y)`` in cells from the bottom-left corner;
    the cell holding ``(u, v)`` is ``row = rows - 1 - floor(v)``, ``col = floor(u)``.
    """

    origin_m: tuple[float, float]
    rows: int
    cols: int
    resolution_m: float

    @classmethod
    def covering(cls, xy_min: np.ndarray, xy_max: np.ndarray, resolution_m: float,
                 max_cells: int, where: str | Path) -> RasterFrame:
        """Smallest aligned raster holding every point of ``[xy_min, xy_max]``."""
        origin = np.floor(np.asarray(xy_min, np.float64) / resolution_m) * resolution_m
        cols, rows = (np.floor((np.asarray(xy_max) - origin) / resolution_m) + 1).astype(int)
        if rows * cols > max_cells:
            size = np.asarray(xy_max) - np.asarray(xy_min)
            raise FlatLandsDataError(
                where, f"the scene spans {size[0]:.1f} m x {size[1]:.1f} m, a raster of "
                       f"{rows} x {cols} cells at {resolution_m} m (more than {max_cells}): "
                       "check the units (metres) and the axis_transform")
        return cls((float(origin[0]), float(origin[1])), int(rows), int(cols), resolution_m)

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return self.rows, self.cols

    def to_grid(self, xy: np.ndarray) -> np.ndarray:
        """World ``(..., 2)`` metres -> grid ``(..., 2)`` ``(u, v)`` in cells."""
        return (np.asarray(xy, np.float64) - np.asarray(self.origin_m)) / self.resolution_m

    def flat_index(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Row-major index of the cells holding grid points (clipped onto the raster)."""
        col = np.clip(np.floor(u).astype(np.int64), 0, self.cols - 1)
        row = self.rows - 1 - np.clip(np.floor(v).astype(np.int64), 0, self.rows - 1)
        return row * self.cols + col


# --------------------------------------------------------------------------- triangles


def clip_triangles_below(triangles: np.ndarray, z_top: float) -> np.ndarray:
    """Keep the part of each triangle at or below the plane ``z = z_top``.

    Args:
        triangles: float ``(N, 3, 3)`` vertex coordinates, metres.
        z_top: clipping height, metres.

    Returns:
        float64 ``(M, 3, 3)``: triangles wholly below kept, wholly above dropped, one vertex
        above -> the remaining quadrilateral as two triangles, two above -> one triangle.
        New vertices lie exactly on the plane.
    """
    triangles = np.asarray(triangles, np.float64).reshape(-1, 3, 3)
    order = np.argsort(triangles[:, :, 2], axis=1, kind="stable")
    ordered = np.take_along_axis(triangles, order[:, :, None], axis=1)
    low, mid, high = ordered[:, 0], ordered[:, 1], ordered[:, 2]
    above = (ordered[:, :, 2] > z_top).sum(axis=1)

    def cut(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Point on segment a-b at height z_top (a below, b above)."""
        t = (z_top - a[:, 2]) / (b[:, 2] - a[:, 2])
        point = a + t[:, None] * (b - a)
        point[:, 2] = z_top
        return point

    kept = [triangles[above == 0]]
    one = above == 1
    if one.any():
        a, b, c = low[one], mid[one], high[one]
        cut_bc, cut_ac = cut(b, c), cut(a, c)
        kept += [np.stack([a, b, cut_bc], axis=1), np.stack([a, cut_bc, cut_ac], axis=1)]
    two = above == 2
    if two.any():
        a, b, c = low[two], mid[two], high[two]
        kept.append(np.stack([a, cut(a, b), cut(a, c)], axis=1))
    return np.concatenate(kept)


def _split_large(triangles_uv: np.ndarray, values: np.ndarray, limit: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Split triangles whose bounding box holds more than ``limit`` cells into four."""
    while True:
        extent = triangles_uv.max(axis=1) - triangles_uv.min(axis=1) + 1
        large = extent[:, 0] * extent[:, 1] > limit
        if not large.any():
            return triangles_uv, values
        t, z = triangles_uv[large], values[large]
        m01, m12, m20 = ((t[:, i] + t[:, j]) / 2 for i, j in ((0, 1), (1, 2), (2, 0)))
        n01, n12, n20 = ((z[:, i] + z[:, j]) / 2 for i, j in ((0, 1), (1, 2), (2, 0)))
        quarters_uv = [np.stack(corners, axis=1) for corners in (
            (t[:, 0], m01, m20), (m01, t[:, 1], m12), (m20, m12, t[:, 2]), (m01, m12, m20))]
        quarters_z = [np.stack(corners, axis=1) for corners in (
            (z[:, 0], n01, n20), (n01, z[:, 1], n12), (n20, n12, z[:, 2]), (n01, n12, n20))]
        triangles_uv = np.concatenate([triangles_uv[~large], *quarters_uv])
        values = np.concatenate([values[~large], *quarters_z])


def _chunks(counts: np.ndarray, limit: int) -> Iterator[np.ndarray]:
    """Consecutive index ranges whose ``counts`` sum to about ``limit`` (at least one item)."""
    ends = np.cumsum(counts)
    start = 0
    while start < len(counts):
        base = ends[start - 1] if start else 0
        stop = int(np.searchsorted(ends, base + limit, side="right"))
        stop = max(stop, start + 1)
        yield np.arange(start, stop)
        start = stop


def _expand(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For items with ``counts``: ``(item of each pair, rank of the pair within its item)``."""
    owner = np.repeat(np.arange(len(counts)), counts)
    starts = np.cumsum(counts) - counts
    return owner, np.arange(int(counts.sum())) - starts[owner]


def _edge_function(start: np.ndarray, end: np.ndarray, pu: np.ndarray, pv: np.ndarray
                   ) -> np.ndarray:
    """Twice the signed area of (start, end, p): > 0 when p is left of start -> end."""
    return ((end[:, 0] - start[:, 0]) * (pv - start[:, 1])
            - (end[:, 1] - start[:, 1]) * (pu - start[:, 0]))


def _centre_hits(triangles_uv: np.ndarray, values: np.ndarray, frame: RasterFrame
                 ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Cells whose centre lies in a triangle (edges included), with the interpolated value.

    Args:
        triangles_uv: float64 ``(N, 3, 2)`` grid coordinates.
        values: float64 ``(N, 3)`` per-vertex values (heights) to interpolate.

    Yields:
        ``(flat cell index (P,), value at the cell centre (P,))`` chunks.
    """
    a, b, c = triangles_uv[:, 0], triangles_uv[:, 1], triangles_uv[:, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    keep = np.abs(area2) > 1e-12  # projections without area are handled by edge samples
    triangles_uv, values = _split_large(triangles_uv[keep], values[keep], _CHUNK_PAIRS // 4)
    lo = np.ceil(triangles_uv.min(axis=1) - 0.5).astype(np.int64)  # first centre in the box
    hi = np.floor(triangles_uv.max(axis=1) - 0.5).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [frame.cols - 1, frame.rows - 1])
    span = np.maximum(hi - lo + 1, 0)
    counts = span[:, 0] * span[:, 1]
    for chunk in _chunks(counts, _CHUNK_PAIRS):
        owner, rank = _expand(counts[chunk])
        if len(owner) == 0:
            continue
        tri = chunk[owner]
        width = span[tri, 0]
        cu, cv = lo[tri, 0] + rank % width, lo[tri, 1] + rank // width
        pu, pv = cu + 0.5, cv + 0.5
        t = triangles_uv[tri]
        # edge functions: w_i is twice the signed area of the sub-triangle opposite vertex i
        w0 = _edge_function(t[:, 1], t[:, 2], pu, pv)
        w1 = _edge_function(t[:, 2], t[:, 0], pu, pv)
        w2 = _edge_function(t[:, 0], t[:, 1], pu, pv)
        inside = ((w0 >= 0) & (w1 >= 0) & (w2 >= 0)) | ((w0 <= 0) & (w1 <= 0) & (w2 <= 0))
        total = w0 + w1 + w2
        z = values[tri]
        value = (w0 * z[:, 0] + w1 * z[:, 1] + w2 * z[:, 2]) / np.where(total == 0, 1, total)
        value = np.clip(value, z.min(axis=1), z.max(axis=1))  # rounding at the edges
        index = (frame.rows - 1 - cv) * frame.cols + cu
        yield index[inside], value[inside]


def _edge_hits(triangles_uv: np.ndarray, values: np.ndarray, frame: RasterFrame
               ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Cells crossed by triangle edges, sampled at most half a cell apart, with the value
    interpolated along the edge. Yields ``(flat cell index, value)`` chunks."""
    starts_uv = triangles_uv.reshape(-1, 2)
    ends_uv = triangles_uv[:, [1, 2, 0]].reshape(-1, 2)
    starts_z, ends_z = values.reshape(-1), values[:, [1, 2, 0]].reshape(-1)
    length = np.hypot(*(ends_uv - starts_uv).T)
    counts = np.ceil(2 * length).astype(np.int64) + 1  # samples per edge, both ends included
    for chunk in _chunks(counts, _CHUNK_PAIRS):
        owner, rank = _expand(counts[chunk])
        edge = chunk[owner]
        t = rank / np.maximum(counts[edge] - 1, 1)
        point = starts_uv[edge] + t[:, None] * (ends_uv[edge] - starts_uv[edge])
        value = starts_z[edge] + t * (ends_z[edge] - starts_z[edge])
        yield frame.flat_index(point[:, 0], point[:, 1]), value


def rasterise_triangle_coverage(triangles_xy: np.ndarray, frame: RasterFrame) -> np.ndarray:
    """Polygon fill: cells whose centre lies in one of the triangles (xy projection).

    Args:
        triangles_xy: float ``(N, 3, 2)`` world ``(x, y)`` metres (``(N, 3, 3)`` also
            accepted; z is ignored).
        frame: the raster.

    Returns:
        bool ``(rows, cols)``.
    """
    triangles_uv = frame.to_grid(np.asarray(triangles_xy, np.float64)[:, :, :2])
    covered = np.zeros(frame.rows * frame.cols, dtype=bool)
    for index, _ in _centre_hits(triangles_uv, np.zeros(triangles_uv.shape[:2]), frame):
        covered[index] = True
    return covered.reshape(frame.shape)


def rasterise_triangle_max_height(triangles: np.ndarray, frame: RasterFrame) -> np.ndarray:
    """Per cell, the largest z of the triangles over it (face planes at covered cell centres,
    plus edge samples so that vertical faces mark their footprint).

    Args:
        triangles: float ``(N, 3, 3)`` world coordinates, metres.
        frame: the raster.

    Returns:
        float64 ``(rows, cols)``; ``-inf`` where no triangle reaches.
    """
    triangles = np.asarray(triangles, np.float64).reshape(-1, 3, 3)
    triangles_uv, heights = frame.to_grid(triangles[:, :, :2]), triangles[:, :, 2]
    best = np.full(frame.rows * frame.cols, -np.inf)
    for hits in (_centre_hits(triangles_uv, heights, frame),
                 _edge_hits(triangles_uv, heights, frame)):
        for index, value in hits:
            np.maximum.at(best, index, value)
    return best.reshape(frame.shape)


# --------------------------------------------------------------------------- scene


def fill_valid(floor: np.ndarray, obstacle: np.ndarray) -> np.ndarray:
    """Validity of a 3D scene: floor or obstacle, with enclosed holes filled (bool)."""
    return ndimage.binary_fill_holes(floor | obstacle)


def requested_labels(geometry: ScanGeometry, config: MeshSourceConfig, path: Path,
                     elements: tuple[str, ...] = ("face", "vertex"),
                     what: str = "fields") -> LabelField | None:
    """The semantic label field ``config`` asks for, ``None`` when floor comes from height.

    Raises:
        FlatLandsDataError: ``floor_from="labels"`` and no listed field is present.
    """
    if config.floor_from == "height":
        return None
    labels = find_label_field(geometry, config.label_fields, elements=elements)
    if labels is None and config.floor_from == "labels":
        raise FlatLandsDataError(
            path, f"labels requested (floor_from='labels') but none of the {what} "
                  f"{list(config.label_fields)} is present ({describe_properties(geometry)})")
    return labels


def _floor_faces(geometry: ScanGeometry, vertices: np.ndarray, config: MeshSourceConfig,
                 path: Path) -> tuple[np.ndarray, float, dict[str, Any]]:
    """``(floor face mask (M,), floor height, metadata facts)`` for a transformed mesh."""
    faces = geometry.faces
    labels = requested_labels(geometry, config, path)
    if labels is not None:
        floor_ids = floor_label_ids(config.floor_labels, config.label_names)
        if labels.element == "face":
            is_floor = np.isin(labels.values, list(floor_ids))
            floor_vertices = np.unique(faces[is_floor])
        else:
            floor_vertex = np.isin(labels.values, list(floor_ids))
            is_floor = floor_vertex[faces].all(axis=1)
            floor_vertices = np.flatnonzero(floor_vertex)
        if len(floor_vertices) == 0:
            raise FlatLandsDataError(path, no_floor_label_rule(labels, floor_ids))
        floor_height = float(np.median(vertices[floor_vertices, 2]))
        facts = {"label_source": f"{labels.element}:{labels.name}",
                 "floor_label_ids": sorted(floor_ids)}
        return is_floor, floor_height, facts
    used = np.unique(faces)
    floor_height = percentile_floor_height(vertices[used, 2], config.floor_percentile)
    near = np.abs(vertices[:, 2] - floor_height) <= config.floor_tolerance_m
    facts = {"label_source": "height_percentile", "floor_percentile": config.floor_percentile,
             "floor_tolerance_m": config.floor_tolerance_m}
    return near[faces].all(axis=1), floor_height, facts


def load_mesh_scene(path: str | Path, config: MeshSourceConfig | None = None) -> BEVScene:
    """Build the BEV scene of a mesh file (see the module doc for the steps).

    Args:
        path: a PLY, OBJ or other trimesh-readable mesh, metres.
        config: source settings; defaults to ``MeshSourceConfig()``.

    Returns:
        A checked :class:`BEVScene` at ``config.resolution_m``.

    Raises:
        FlatLandsDataError: unreadable or corrupt file, a point cloud (no faces), labels
            requested but missing, no floor found, or an implausibly large extent.
    """
    config = config or MeshSourceConfig()
    path = Path(path)
    geometry = read_scan(path)
    if len(geometry.faces) == 0:
        raise FlatLandsDataError(
            path, f"not a mesh: {len(geometry.vertices)} vertices and no faces (a point "
                  "cloud?); load it with the point-cloud source (load_pointcloud_scene)")
    vertices = apply_axis_transform(geometry.vertices, config.axis_transform)
    is_floor, floor_height, facts = _floor_faces(geometry, vertices, config, path)
    triangles = vertices[geometry.faces]  # (M, 3, 3)
    floor_triangles = triangles[is_floor]

    ceiling = floor_height + config.ceiling_m
    obstacles = clip_triangles_below(triangles[~is_floor], ceiling)
    obstacles = obstacles[obstacles[:, :, 2].max(axis=1) > floor_height + config.floor_tolerance_m]
    if len(floor_triangles) == 0:
        raise FlatLandsDataError(path, "no floor found: no face is floor "
                                       f"({facts['label_source']})")

    extent = np.concatenate([floor_triangles[:, :, :2].reshape(-1, 2),
                             obstacles[:, :, :2].reshape(-1, 2)])
    frame = RasterFrame.covering(extent.min(axis=0), extent.max(axis=0), config.resolution_m,
                                 config.max_cells, path)
    covered = rasterise_triangle_coverage(floor_triangles, frame)
    height_above = rasterise_triangle_max_height(obstacles, frame) - floor_height
    obstacle = height_above > config.floor_tolerance_m
    floor = covered & ~obstacle
    if not floor.any():
        raise FlatLandsDataError(path, f"no floor found: the floor faces cover no cell "
                                       f"centre at {config.resolution_m} m")
    height = np.where(obstacle, np.minimum(height_above, config.ceiling_m), 0).astype(np.float32)
    scene = BEVScene(
        floor=floor, height=height, valid=fill_valid(floor, obstacle),
        resolution_m=config.resolution_m, origin_m=frame.origin_m,
        metadata=SceneMetadata(
            source=config.source, scene_id=config.scene_id or path.stem,
            source_path=str(path), floor_height_m=floor_height,
            axis_transform=config.axis_transform,
            extra={"file_format": geometry.file_format,
                   "n_vertices": len(geometry.vertices), "n_faces": len(geometry.faces),
                   "n_floor_faces": int(is_floor.sum()), "ceiling_m": config.ceiling_m,
                   **facts}))
    scene.check()
    return scene
