"""Table plane by RANSAC, refined by least squares on the inliers.

Written here (a few lines of numpy) rather than pulling in Open3D or PCL for one plane fit.
"""

from __future__ import annotations

import numpy as np

from activegrasp.errors import PerceptionError
from activegrasp.rng import Seed, make_rng


def fit_table_plane(
    points: np.ndarray,
    threshold: float = 0.006,
    iterations: int = 200,
    min_inlier_fraction: float = 0.2,
    seed: Seed = 0,
) -> tuple[np.ndarray, float, np.ndarray]:
    """Fit the dominant plane ``n . p = offset`` to (N, 3) points [m].

    Returns the unit normal (3,) oriented towards +z of the cloud's frame, the offset [m] and the (N,)
    inlier mask. Raises :class:`PerceptionError` when no plane holds ``min_inlier_fraction`` of them.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) < 3:
        raise PerceptionError(f"need at least 3 points to find the table, got {len(pts)}")
    rng = make_rng(seed)
    idx = rng.integers(0, len(pts), size=(iterations, 3))
    a, b, c = pts[idx[:, 0]], pts[idx[:, 1]], pts[idx[:, 2]]
    normals = np.cross(b - a, c - a)
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-9
    if not ok.any():
        raise PerceptionError("no table plane found: all points are collinear")
    normals = normals[ok] / norm[ok, None]
    offsets = np.einsum("ij,ij->i", normals, a[ok])
    # score hypotheses on a subsample for speed, then take the best on all points
    sub = pts[rng.choice(len(pts), size=min(len(pts), 5000), replace=False)]
    counts = (np.abs(sub @ normals.T - offsets) < threshold).sum(axis=0)
    best = int(np.argmax(counts))
    inliers = np.abs(pts @ normals[best] - offsets[best]) < threshold
    if inliers.mean() < min_inlier_fraction:
        raise PerceptionError(
            f"no table plane found: the best plane holds {inliers.mean():.0%} of the points (need {min_inlier_fraction:.0%})"
        )
    centroid = pts[inliers].mean(axis=0)
    _, _, vt = np.linalg.svd(pts[inliers] - centroid, full_matrices=False)
    n = vt[2]
    if n[2] < 0:
        n = -n
    off = float(n @ centroid)
    inliers = np.abs(pts @ n - off) < threshold
    return n, off, inliers
