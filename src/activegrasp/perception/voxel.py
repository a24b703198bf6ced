"""The 32^3 binary occupancy grid of the object (ref section 2).

A point p in the object frame falls in voxel ``floor((p + 13 s) / s) + 3`` per axis with voxel edge
``s = max(extents) / 26``: the object's largest side spans the central 26^3 block, leaving a 3-voxel
empty margin.
"""

from __future__ import annotations

import numpy as np

GRID_SIZE = 32
BLOCK = 26
MARGIN = (GRID_SIZE - BLOCK) // 2


def voxel_edge(extents: np.ndarray) -> float:
    """Voxel edge [m] for an object of (3,) extents [m]."""
    return float(np.max(extents)) / BLOCK


def voxelize(points_obj: np.ndarray, edge: float, full_grid: bool = False) -> np.ndarray:
    """(N, 3) object-frame points [m] -> (32, 32, 32) bool occupancy.

    With ``full_grid=False`` (the partial view, as in the original) points outside the central 26^3
    block are dropped; with ``full_grid=True`` (the full-object grid) the 3-voxel margin is used too.
    """
    p = np.asarray(points_obj, dtype=float)
    idx = np.floor((p + (BLOCK / 2) * edge) / edge).astype(np.int64)
    if full_grid:
        idx += MARGIN
        keep = np.all((idx >= 0) & (idx < GRID_SIZE), axis=1)
    else:
        idx = np.where(np.isclose(p, (BLOCK / 2) * edge, atol=1e-9), BLOCK - 1, idx)
        keep = np.all((idx >= 0) & (idx < BLOCK), axis=1)
        idx += MARGIN
    grid = np.zeros((GRID_SIZE,) * 3, dtype=bool)
    i = idx[keep]
    grid[i[:, 0], i[:, 1], i[:, 2]] = True
    return grid
