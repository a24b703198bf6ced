"""Perception pipeline: cloud -> table plane -> object points -> object frame, size, voxel grid.

Object frame rule (deterministic): z = table normal (up); x = first principal axis of the object's
footprint (the points projected on the table plane, one per 4 mm cell), its sign chosen so that x has a non-negative component along the
cloud frame's x axis (along its y axis when x is perpendicular to it); y = z cross x. Origin = centre of
the bounding box in that frame, whose bottom is the table plane (the object stands on it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from activegrasp.errors import PerceptionError
from activegrasp.geometry.transforms import invert_transform, make_transform, transform_points
from activegrasp.perception.table import fit_table_plane
from activegrasp.perception.voxel import voxel_edge, voxelize


@dataclass(frozen=True)
class PerceptionConfig:
    """Lengths [m]."""

    crop_radius: float = 0.45  # object search radius around the table inliers' centre (horizontal)
    max_depth: float = 1.5  # points farther from the camera are ignored (needs camera position)
    plane_threshold: float = 0.006
    min_height: float = 0.008  # points closer to the table than this belong to it, unless...
    low_band_height: float = 0.003  # ...they are above this and within low_band_reach of the object
    low_band_reach: float = 0.004  # (horizontally): the lower band of a low object's side faces
    cluster_radius: float = 0.025
    footprint_cell: float = 0.004
    min_object_points: int = 30
    max_extent: float = 0.40  # larger "objects" are rejected


@dataclass
class ObjectObservation:
    """What the robot knows about the object from one view."""

    world_T_object: np.ndarray  # (4, 4) perceived object frame
    size: np.ndarray  # (3,) extents along the object frame's x, y, z [m]
    voxel: np.ndarray  # (32, 32, 32) bool, partial view
    points_object: np.ndarray  # (N, 3) object points in the object frame [m]
    table_normal: np.ndarray  # (3,)
    table_offset: float  # table plane n . p = offset [m]
    voxel_edge: float  # [m]

    @property
    def points_world(self) -> np.ndarray:
        return transform_points(self.world_T_object, self.points_object)


def perceive(
    cloud: np.ndarray,
    camera_position: np.ndarray | None = None,
    config: PerceptionConfig | None = None,
    seed: int = 0,
) -> ObjectObservation:
    """Build the object representation from an (N, 3) point cloud [m] whose frame's z axis points up
    from the table (e.g. the world frame)."""
    cfg = config or PerceptionConfig()
    pts = np.asarray(cloud, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise PerceptionError(f"a point cloud is an (N, 3) array, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise PerceptionError(f"the point cloud has {int((~np.isfinite(pts)).any(axis=1).sum())} points with NaN or inf")
    if camera_position is not None:
        pts = pts[np.linalg.norm(pts - np.asarray(camera_position), axis=1) <= cfg.max_depth]
    n, off, inliers = fit_table_plane(pts, threshold=cfg.plane_threshold, seed=seed)
    if n[2] < 0.7:
        raise PerceptionError("no table found: the dominant plane is not horizontal (is z up in this cloud?)")
    height = pts @ n - off
    centre = pts[inliers].mean(axis=0)
    horiz = pts - centre
    horiz -= np.outer(horiz @ n, n)
    cand = pts[(height > cfg.min_height) & (np.linalg.norm(horiz, axis=1) < cfg.crop_radius)]
    if len(cand) < cfg.min_object_points:
        raise PerceptionError(f"no object on the table: {len(cand)} points above it (need {cfg.min_object_points})")
    # keep the largest connected cluster (drops sensor speckle and stray points)
    # (on 5 mm cells, so the cost does not grow with the cloud's density)
    cell_idx = np.floor(cand / 0.005).astype(np.int64)
    cells, inverse = np.unique(cell_idx, axis=0, return_inverse=True)
    tree = cKDTree((cells + 0.5) * 0.005)
    graph = tree.sparse_distance_matrix(tree, cfg.cluster_radius, output_type="coo_matrix")
    _, labels = connected_components(graph, directed=False)
    point_labels = labels[inverse.reshape(-1)]
    big = np.argmax(np.bincount(point_labels))
    obj = cand[point_labels == big]
    if len(obj) < cfg.min_object_points:
        raise PerceptionError(f"no object on the table: largest cluster has {len(obj)} points")
    obj = _with_low_band(pts, height, obj, n, cfg)

    z = n
    ref = np.array([1.0, 0.0, 0.0])
    # PCA of the footprint: unique 4 mm cells of the points projected on the table, so densely seen
    # side faces (which project onto lines) do not pull the axis away from the object's long side
    u = np.cross(z, ref if abs(z @ ref) < 0.9 else np.array([0.0, 1.0, 0.0]))
    u /= np.linalg.norm(u)
    v = np.cross(z, u)
    uv = np.column_stack([obj @ u, obj @ v])
    cells = np.unique(np.floor(uv / cfg.footprint_cell).astype(np.int64), axis=0) * cfg.footprint_cell
    _, _, vt = np.linalg.svd(cells - cells.mean(axis=0), full_matrices=False)
    x = vt[0, 0] * u + vt[0, 1] * v
    x /= np.linalg.norm(x)
    s = x @ ref
    if abs(s) < 1e-9:
        s = x @ np.array([0.0, 1.0, 0.0])
    if s < 0:
        x = -x
    y = np.cross(z, x)
    R = np.column_stack([x, y, z])
    # bounding box in that frame, bottom on the table plane
    local = obj @ R
    lo, hi = local.min(axis=0), local.max(axis=0)
    table_z_local = off  # plane n . p = off, and z = n
    lo[2] = table_z_local
    size = hi - lo
    if np.max(size) > cfg.max_extent:
        raise PerceptionError(f"the object is {np.max(size):.2f} m across; at most {cfg.max_extent:.2f} m fits the hand")
    centre_local = (lo + hi) / 2
    world_T_object = make_transform(R, R @ centre_local)
    points_object = transform_points(invert_transform(world_T_object), obj)
    edge = voxel_edge(size)
    return ObjectObservation(
        world_T_object=world_T_object,
        size=size,
        voxel=voxelize(points_object, edge),
        points_object=points_object,
        table_normal=n,
        table_offset=off,
        voxel_edge=edge,
    )


def _with_low_band(pts: np.ndarray, height: np.ndarray, obj: np.ndarray, n: np.ndarray, cfg: PerceptionConfig) -> np.ndarray:
    """The object's points plus those of its lowest ``min_height`` that stand right below them (a third
    of a 24 mm block lies there): points above ``low_band_height`` within ``low_band_reach`` of an
    object point, measured along the table. Table points that far from the object rarely pass the noise
    band, so the table does not join."""
    band = pts[(height > cfg.low_band_height) & (height <= cfg.min_height)]
    if cfg.low_band_height >= cfg.min_height or not len(band):
        return obj
    flat = np.eye(3) - np.outer(n, n)  # project along the table normal
    dist, _ = cKDTree(obj @ flat).query(band @ flat, distance_upper_bound=cfg.low_band_reach)
    return np.concatenate([obj, band[np.isfinite(dist)]])


def full_object_grid(surface_points_world: np.ndarray, observation: ObjectObservation) -> np.ndarray:
    """(32, 32, 32) grid of the object's true surface in the *perceived* frame and voxel edge."""
    p = transform_points(invert_transform(observation.world_T_object), surface_points_world)
    return voxelize(p, observation.voxel_edge, full_grid=True)
