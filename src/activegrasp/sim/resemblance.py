"""Whether a training object resembles a test object by its shape, not its name: a real scan of another brand's
pudding box is the pudding box to a grasp planner. Two objects resemble each other when each of their three
oriented-bounding-box extents (sorted) is within ``EXTENT_TOLERANCE`` of the other's and the share of that box their
convex hull fills differs by at most ``FILL_TOLERANCE`` (the criterion the KIT scans' SOURCES.md used to
flag the KIT scans near a YCB mesh; trimesh computes the boxes and hulls)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from activegrasp.sim.objects import ObjectSpec

EXTENT_TOLERANCE = 0.10
"""relative difference of each sorted box extent"""
FILL_TOLERANCE = 0.06
"""absolute difference of the hull's fill of its oriented box"""


@dataclass(frozen=True)
class Shape:
    name: str
    extents: tuple[float, float, float]  # the oriented bounding box's, largest first [m]
    fill: float  # convex hull volume / box volume


def shape_of_mesh(name: str, mesh: trimesh.Trimesh) -> Shape:
    hull = trimesh.Trimesh(np.asarray(mesh.vertices)).convex_hull
    _, extents = trimesh.bounds.oriented_bounds(hull)
    ext = np.sort(np.asarray(extents, dtype=float))[::-1]
    return Shape(name, tuple(float(e) for e in ext), float(hull.volume / max(np.prod(ext), 1e-12)))


def shape_of(obj: ObjectSpec) -> Shape:
    return shape_of_mesh(obj.name, obj.surface_mesh())


def resembles(a: Shape, b: Shape) -> bool:
    ea, eb = np.asarray(a.extents), np.asarray(b.extents)
    return bool(np.all(np.abs(ea - eb) <= EXTENT_TOLERANCE * np.maximum(ea, eb)) and abs(a.fill - b.fill) <= FILL_TOLERANCE)


def resemblances(train: list[ObjectSpec], test: list[ObjectSpec]) -> dict[str, list[str]]:
    """training object -> the test objects it resembles (only those that resemble one)."""
    tests = [shape_of(o) for o in test]
    out = {}
    for o in train:
        s = shape_of(o)
        near = [t.name for t in tests if resembles(s, t)]
        if near:
            out[o.name] = near
    return out
