"""Graspable objects: a value type, the built-in training and test sets, and the registry.

Every object is described in its *canonical frame*: resting upright on the plane z = 0 with the
centre of its bounding box on the z axis. Its collision geometry is a list of convex :class:`Part`
s (MuJoCo primitives or convex meshes); its true surface (:meth:`ObjectSpec.surface_mesh`) is used
by the camera, the full-object voxel grid and the pictures.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import trimesh

from activegrasp.errors import InputError
from activegrasp.geometry.transforms import quat_wxyz_to_matrix

OBJECT_SETS = ("train", "test", "novel", "dir")


@dataclass(frozen=True)
class Part:
    """One convex collision piece in the object's canonical frame.

    ``kind`` is a MuJoCo geom type (``box``, ``cylinder``, ``sphere``, ``ellipsoid``, ``capsule``) with
    MuJoCo ``size`` semantics (half-sizes, radius + half-height, ...) or ``mesh`` with (V, 3)
    ``vertices`` [m] and (F, 3) ``faces``.
    """

    kind: str
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    size: tuple[float, ...] = ()
    vertices: np.ndarray | None = field(default=None, compare=False, repr=False)
    faces: np.ndarray | None = field(default=None, compare=False, repr=False)

    def to_trimesh(self) -> trimesh.Trimesh:
        """This part as a closed triangle mesh in the canonical frame."""
        if self.kind == "box":
            m = trimesh.creation.box(extents=2 * np.asarray(self.size))
        elif self.kind == "cylinder":
            m = trimesh.creation.cylinder(radius=self.size[0], height=2 * self.size[1], sections=40)
        elif self.kind == "sphere":
            m = trimesh.creation.icosphere(subdivisions=3, radius=self.size[0])
        elif self.kind == "ellipsoid":
            m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
            m.apply_scale(np.asarray(self.size))
        elif self.kind == "capsule":
            m = trimesh.creation.capsule(height=2 * self.size[1], radius=self.size[0], count=[24, 12])
        elif self.kind == "mesh":
            return trimesh.Trimesh(self.vertices, self.faces, process=False)
        else:  # pragma: no cover - guarded by constructors
            raise ValueError(f"unknown part kind {self.kind!r}")
        T = np.eye(4)
        T[:3, :3] = quat_wxyz_to_matrix(self.quat)
        T[:3, 3] = self.pos
        m.apply_transform(T)
        return m


@dataclass(frozen=True)
class ObjectSpec:
    """A graspable object. ``mass`` [kg], ``friction`` = sliding coefficient, ``set`` one of
    ``train``, ``test``, ``novel``, ``dir``; ``category`` names the shape family; ``source`` a file path for
    mesh objects. ``surface`` is the true surface (mesh objects) or None (the union of the parts)."""

    name: str
    set: str
    category: str
    parts: tuple[Part, ...]
    mass: float
    friction: float = 0.7
    surface: trimesh.Trimesh | None = field(default=None, compare=False, repr=False)
    source: str = ""

    def __post_init__(self) -> None:
        if self.set not in OBJECT_SETS:
            raise InputError(f"object set {self.set!r} is not one of {OBJECT_SETS}")
        if not self.parts:
            raise InputError(f"object {self.name!r} has no collision parts")
        if not (self.mass > 0):
            raise InputError(f"object {self.name!r} needs a positive mass, got {self.mass}")

    @cached_property
    def part_meshes(self) -> tuple[trimesh.Trimesh, ...]:
        return tuple(p.to_trimesh() for p in self.parts)

    def surface_mesh(self) -> trimesh.Trimesh:
        """The object's true surface in the canonical frame (for meshes the given mesh)."""
        if self.surface is not None:
            return self.surface
        return trimesh.util.concatenate(list(self.part_meshes))

    @cached_property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds of the true surface in the canonical frame [m]."""
        return self.surface_mesh().bounds.copy()

    @cached_property
    def collision_bottom(self) -> float:
        """Lowest z of the collision pieces in the canonical frame [m] (may differ from the surface's 0)."""
        return float(min(m.bounds[0, 2] for m in self.part_meshes))

    @property
    def extents(self) -> np.ndarray:
        """(3,) true extents along the canonical x, y, z [m]."""
        return self.bounds[1] - self.bounds[0]

    def sample_surface(self, spacing: float, seed: int = 0) -> np.ndarray:
        """(N, 3) points on the *outer* surface with about ``spacing`` [m] between them.

        For objects made of overlapping primitives, points of one part that lie inside another part
        are dropped, so the result is the surface of the union.
        """
        rng = np.random.default_rng(seed)
        if self.surface is not None:
            meshes = [self.surface]
        else:
            meshes = list(self.part_meshes)
        pts = []
        for i, m in enumerate(meshes):
            n = max(200, int(np.ceil(m.area / spacing**2)))
            p, _ = trimesh.sample.sample_surface(m, n, seed=int(rng.integers(2**31)))
            p = np.asarray(p)
            if self.surface is None and len(meshes) > 1:
                inside = np.zeros(len(p), dtype=bool)
                for j, other in enumerate(meshes):
                    if j != i:
                        inside |= _inside_convex(other, p, tol=1e-4)
                p = p[~inside]
            pts.append(p)
        return np.concatenate(pts, axis=0)

    def summary(self) -> dict:
        """JSON-ready description (used by ``activegrasp objects --json``)."""
        return {
            "name": self.name,
            "set": self.set,
            "category": self.category,
            "extents_m": [round(float(e), 5) for e in self.extents],
            "mass_kg": round(float(self.mass), 5),
            "friction": round(float(self.friction), 3),
            "n_collision_parts": len(self.parts),
            "source": self.source,
        }


def _inside_convex(mesh: trimesh.Trimesh, points: np.ndarray, tol: float) -> np.ndarray:
    """Points strictly inside a convex mesh (all face planes), (N,) bool."""
    normals = mesh.face_normals
    offsets = np.einsum("ij,ij->i", normals, mesh.triangles[:, 0])
    return np.all(points @ normals.T - offsets < -tol, axis=1)


# ----------------------------------------------------------------------------------------------
# Built-in shape families (each returns parts in the canonical frame, bottom at z = 0).


def box_parts(sx: float, sy: float, sz: float) -> tuple[Part, ...]:
    return (Part("box", (0, 0, sz / 2), size=(sx / 2, sy / 2, sz / 2)),)


def cylinder_parts(radius: float, height: float) -> tuple[Part, ...]:
    return (Part("cylinder", (0, 0, height / 2), size=(radius, height / 2)),)


def bottle_parts(radius: float, height: float, neck_radius: float, neck_height: float) -> tuple[Part, ...]:
    body_h = height - neck_height
    shoulder_h = min(0.3 * body_h, 2.0 * (radius - neck_radius) + 1e-3)
    straight = body_h - shoulder_h
    rings = [Part("cylinder", (0, 0, straight / 2), size=(radius, straight / 2))]
    n_steps = 3  # a stepped shoulder: three shrinking cylinders
    for k in range(n_steps):
        r = radius - (radius - neck_radius) * (k + 1) / (n_steps + 1)
        h = shoulder_h / n_steps
        rings.append(Part("cylinder", (0, 0, straight + h * (k + 0.5)), size=(r, h / 2)))
    rings.append(Part("cylinder", (0, 0, body_h + neck_height / 2), size=(neck_radius, neck_height / 2)))
    return tuple(rings)


def jar_parts(radius: float, height: float, lid_height: float) -> tuple[Part, ...]:
    body = Part("cylinder", (0, 0, (height - lid_height) / 2), size=(radius * 0.96, (height - lid_height) / 2))
    lid = Part("cylinder", (0, 0, height - lid_height / 2), size=(radius, lid_height / 2))
    return (body, lid)


def sphere_parts(radius: float) -> tuple[Part, ...]:
    return (Part("sphere", (0, 0, radius), size=(radius,)),)


def ellipsoid_parts(a: float, b: float, c: float) -> tuple[Part, ...]:
    return (Part("ellipsoid", (0, 0, c), size=(a, b, c)),)


def _ring(radius_bottom: float, radius_top: float, z0: float, z1: float, wall: float, n: int) -> list[Part]:
    """A thin-walled (possibly flared) ring of ``n`` boxes from z0 to z1 [m]."""
    parts = []
    r_mid = 0.5 * (radius_bottom + radius_top) - wall / 2
    h = z1 - z0
    slope = np.arctan2(radius_top - radius_bottom, h)
    seg = 2 * np.pi * (r_mid + wall) / n * 0.55
    for k in range(n):
        phi = 2 * np.pi * k / n
        # rotate about z by phi, then tilt outwards about the local tangent (y) by slope
        qz = np.array([np.cos(phi / 2), 0, 0, np.sin(phi / 2)])
        qy = np.array([np.cos(slope / 2), 0, np.sin(slope / 2), 0])
        q = _qmul(qz, qy)
        parts.append(
            Part(
                "box",
                (r_mid * np.cos(phi), r_mid * np.sin(phi), z0 + h / 2),
                tuple(q),
                size=(wall / 2, seg, h / 2 / np.cos(slope)),
            )
        )
    return parts


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def bowl_parts(radius: float, height: float, wall: float = 0.006) -> tuple[Part, ...]:
    base_r = 0.55 * radius
    parts = [Part("cylinder", (0, 0, wall / 2), size=(base_r, wall / 2))]
    parts += _ring(base_r, radius, 0.0, height, wall, 14)
    return tuple(parts)


def mug_parts(radius: float, height: float, wall: float = 0.006, reach: float | None = None) -> tuple[Part, ...]:
    """A thin-walled cup with a closed bottom and a handle sticking out ``reach`` [m] along +x."""
    parts = [Part("cylinder", (0, 0, wall / 2), size=(radius, wall / 2))]
    parts += _ring(radius, radius, 0.0, height, wall, 14)
    if reach is None or reach > 0:
        hw, hd = 0.006, 0.008  # handle bar thickness, depth (along y)
        reach = min(0.035, 0.5 * radius + 0.012) if reach is None else reach
        z_lo, z_hi = 0.25 * height, 0.8 * height
        x_out = radius + reach
        parts.append(Part("box", (x_out - hw / 2, 0, (z_lo + z_hi) / 2), size=(hw / 2, hd, (z_hi - z_lo) / 2 + hw / 2)))
        for z in (z_lo, z_hi):
            parts.append(Part("box", (radius + reach / 2 - 0.002, 0, z), size=(reach / 2 + 0.002, hd, hw / 2)))
    return tuple(parts)


def convex_parts(points: np.ndarray, extents: np.ndarray | None = None) -> tuple[Part, ...]:
    """One convex mesh part: the hull of ``points``, scaled to ``extents`` [m] when given, turned onto
    its most probable stable face, resting on z = 0 and centred in x, y."""
    hull = trimesh.convex.convex_hull(points)
    if extents is not None:
        hull.apply_scale(np.asarray(extents) / hull.extents)
    transforms, probs = trimesh.poses.compute_stable_poses(hull, n_samples=1)
    if len(transforms):
        hull.apply_transform(transforms[int(np.argmax(probs))])
    v = np.asarray(hull.vertices)
    lo, hi = v.min(0), v.max(0)
    v = v - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    return (Part("mesh", vertices=v, faces=np.asarray(hull.faces)),)


def _mass_from_density(parts: tuple[Part, ...], density: float, lo: float = 0.05, hi: float = 1.0,
                       meshes: list[trimesh.Trimesh] | None = None) -> float:
    """``density`` [kg/m^3] times the parts' volume, clipped to [lo, hi]; ``meshes``: the parts' meshes
    when the caller has them already."""
    vol = float(sum(abs(m.volume) for m in (meshes or [p.to_trimesh() for p in parts])))
    return float(np.clip(density * vol, lo, hi))


# ----------------------------------------------------------------------------------------------
# Built-in sets.

TRAIN_SEED = 2020
"""Seed of the built-in training set: the set is the same on every machine and in every version."""


TRAIN_EXTRA_SEED = 2022
"""Seed of the training catalogue's extension (issue 17): drawn after, and apart from, the first 44, so
that those keep their definitions."""


def builtin_train_objects(seed: int = TRAIN_SEED, extra_seed: int = TRAIN_EXTRA_SEED) -> list[ObjectSpec]:
    """The training set: 216 generated household-like objects, seeded (the same on every machine).

    The first 44 (from ``seed``, in the spirit of BigBird): box (10), can (6), bottle (6), jar (4),
    sphere (3), ellipsoid (4), bowl (3), mug (4), irregular convex (4); sizes 4-25 cm, 0.05-1 kg.
    Then 172 from ``extra_seed`` (:func:`extra_train_objects`): more of those families and the kinds a
    world of tall objects lacks: low and flat ones (plates, discs, blocks, trays; with the bars and pans
    30 % of the set is under 40 mm, 26 objects 15-25 mm), bars, objects with handles (pans, T-shapes,
    mugs), concave ones (trays, U-channels, bowls) and irregular compounds; 3.3-28 cm, 0.03-1.5 kg,
    friction 0.3-1.0.
    """
    first = _first_train_objects(seed)
    return first + extra_train_objects(extra_seed, first)


def _first_train_objects(seed: int) -> list[ObjectSpec]:
    rng = np.random.default_rng(seed)
    objs: list[ObjectSpec] = []
    u = rng.uniform

    def add(cat: str, parts: tuple[Part, ...], density: float) -> None:
        idx = sum(o.category == cat for o in objs)
        objs.append(
            ObjectSpec(
                name=f"{cat}_{idx:02d}",
                set="train",
                category=cat,
                parts=parts,
                mass=_mass_from_density(parts, density),
                friction=round(float(u(0.5, 1.0)), 3),
            )
        )

    # boxes of many aspect ratios: cereal boxes, cubes, flat packs, tall thin boxes
    aspects = [(1, 1, 1), (1, 0.5, 1.6), (1, 0.35, 1.4), (1, 0.6, 0.5), (1, 0.8, 2.2),
               (1, 0.4, 2.5), (1, 0.7, 1.0), (1, 0.3, 0.9), (1, 1, 1.8), (1, 0.55, 0.7)]
    for a in aspects:
        w = u(0.05, 0.10)
        sx, sy, sz = w * a[0], max(0.04, w * a[1]), float(np.clip(w * a[2], 0.04, 0.25))
        add("box", box_parts(sx, sy, sz), u(200, 600))
    for cat, count in (("can", 6), ("bottle", 6), ("jar", 4), ("sphere", 3), ("ellipsoid", 4), ("bowl", 3), ("mug", 4),
                       ("convex", 4)):
        for _ in range(count):
            add(cat, *_draw_family(cat, rng))
    return objs


def pan_parts(radius: float, height: float, handle_length: float, handle_width: float) -> tuple[Part, ...]:
    """A flat disc with a handle bar sticking out along +x (a pan, a brush, a ladle lying down)."""
    hh = min(height, 0.02) / 2
    return (Part("cylinder", (0, 0, height / 2), size=(radius, height / 2)),
            Part("box", (radius + handle_length / 2 - 0.005, 0, hh), size=(handle_length / 2 + 0.005, handle_width / 2, hh)))


def t_shape_parts(length: float, width: float, height: float, head: float) -> tuple[Part, ...]:
    """A bar lying along x with a block across its +x end (a hammer, a T-square)."""
    return (Part("box", (-head / 2, 0, height / 2), size=(length / 2 - head / 2, width / 2, height / 2)),
            Part("box", (length / 2 - head / 2, 0, height * 0.75), size=(head / 2, 2.5 * width / 2, height * 0.75)))


def channel_parts(length: float, width: float, height: float, wall: float, base: float = 0.012) -> tuple[Part, ...]:
    """A U-channel lying open side up (a gutter, a drawer insert): a base ``base`` [m] thick and two walls
    along x. (Perception keeps the largest cluster of points more than 8 mm above the table: a thinner
    base would leave two walls it cannot join.)"""
    return (Part("box", (0, 0, base / 2), size=(length / 2, width / 2, base / 2)),
            Part("box", (0, width / 2 - wall / 2, height / 2), size=(length / 2, wall / 2, height / 2)),
            Part("box", (0, -width / 2 + wall / 2, height / 2), size=(length / 2, wall / 2, height / 2)))


def compound_parts(rng: np.random.Generator) -> tuple[Part, ...]:
    """An irregular object of 2-3 boxes and cylinders stacked off-centre, the widest at the bottom so that
    it stands (a toy, a tool, a gadget)."""
    u = rng.uniform
    drawn = []
    for _ in range(int(rng.integers(2, 4))):
        h = u(0.015, 0.06)
        kind = "box" if rng.random() < 0.5 else "cylinder"
        half = (u(0.015, 0.05), u(0.012, 0.035)) if kind == "box" else (u(0.012, 0.04),)
        drawn.append((kind, half, h, (u(-0.02, 0.02), u(-0.02, 0.02))))
    drawn.sort(key=lambda d: -np.prod(d[1]) * (1 if d[0] == "box" else np.pi * d[1][0] / 4))
    parts, z = [], 0.0
    for k, (kind, half, h, xy) in enumerate(drawn):
        xy = xy if k else (0.0, 0.0)
        parts.append(Part(kind, (xy[0], xy[1], z + h / 2), size=(*half, h / 2)))
        z += h * 0.9  # a little overlap: one rigid body
    lo = np.min([p.to_trimesh().bounds[0] for p in parts], axis=0)
    hi = np.max([p.to_trimesh().bounds[1] for p in parts], axis=0)
    dx, dy = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2  # the canonical frame: the bounding box centred on z
    return tuple(Part(p.kind, (p.pos[0] - dx, p.pos[1] - dy, p.pos[2]), p.quat, p.size) for p in parts)


EXTRA_TRAIN_COUNTS = (("box", 24), ("can", 16), ("bottle", 10), ("jar", 8), ("sphere", 6), ("ellipsoid", 8), ("bowl", 6),
                      ("mug", 8), ("convex", 16), ("plate", 12), ("disc", 8), ("block", 8), ("tray", 6), ("bar", 8),
                      ("pan", 6), ("tshape", 6), ("channel", 6), ("compound", 10))
"""Families and counts of the training catalogue's extension (172 objects)."""


def extra_train_objects(seed: int = TRAIN_EXTRA_SEED, first: list[ObjectSpec] | None = None) -> list[ObjectSpec]:
    """The 172 training objects after the first 44 (:func:`builtin_train_objects`; ``first``, when the
    caller has made them), named ``<family>_NN`` with numbers after the first 44's (``box_10`` ...)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform
    counts: dict[str, int] = {}
    for o in first if first is not None else _first_train_objects(TRAIN_SEED):
        counts[o.category] = counts.get(o.category, 0) + 1
    objs: list[ObjectSpec] = []
    held_out = [(o.category, np.sort(o.extents)) for o in builtin_test_objects() + builtin_novel_objects()]

    def add(cat: str, parts: tuple[Part, ...], density: float) -> bool:
        meshes = [p.to_trimesh() for p in parts]
        ext = np.sort(np.max([m.bounds[1] for m in meshes], axis=0) - np.min([m.bounds[0] for m in meshes], axis=0))
        if any(c == cat and np.abs(e - ext).max() < 0.005 for c, e in held_out):
            return False  # a near-copy of a test object (same family, every extent within 5 mm): drawn again
        idx = counts.get(cat, 0) + sum(o.category == cat for o in objs)
        objs.append(ObjectSpec(name=f"{cat}_{idx:02d}", set="train", category=cat, parts=parts,
                               mass=_mass_from_density(parts, density, lo=0.03, hi=1.5, meshes=meshes),
                               friction=round(float(u(0.3, 1.0)), 3)))
        return True

    for cat, count in EXTRA_TRAIN_COUNTS:
        for _ in range(count):
            while not _draw_extra(cat, rng, add):
                pass
    return objs


def _draw_extra(cat: str, rng: np.random.Generator, add) -> bool:
    """One draw of the catalogue extension's family ``cat``, handed to ``add`` (False: refused, draw again)."""
    u = rng.uniform
    if cat == "box":  # 2-30 cm along x, any aspect; some flat packs 20-40 mm tall
        w = u(0.02, 0.30) if rng.random() < 0.2 else u(0.04, 0.14)
        return add(cat, box_parts(w, float(np.clip(w * u(0.3, 1.0), 0.02, 0.15)), float(np.clip(w * u(0.3, 2.5), 0.02, 0.28))),
            u(150, 700))
    if cat in ("can", "bottle", "jar", "sphere", "ellipsoid", "bowl", "mug", "convex"):
        return add(cat, *_draw_family(cat, rng))
    if cat == "plate":
        return add(cat, box_parts(u(0.06, 0.20), u(0.04, 0.14), u(0.015, 0.035)), u(300, 1200))
    if cat == "disc":
        return add(cat, cylinder_parts(u(0.02, 0.07), u(0.012, 0.03)), u(300, 1200))
    if cat == "block":  # small low blocks, the Lego's kind (15-25 mm)
        return add(cat, box_parts(u(0.03, 0.08), u(0.02, 0.05), u(0.015, 0.025)), u(300, 1000))
    if cat == "tray":
        return add(cat, bowl_parts(u(0.05, 0.09), u(0.02, 0.035), wall=0.005), u(1500, 2500))
    if cat == "bar":
        return add(cat, box_parts(u(0.10, 0.25), u(0.015, 0.035), u(0.015, 0.035)), u(300, 1500))
    if cat == "pan":
        return add(cat, pan_parts(u(0.04, 0.08), u(0.02, 0.045), u(0.06, 0.12), u(0.015, 0.025)), u(500, 1500))
    if cat == "tshape":
        return add(cat, t_shape_parts(u(0.12, 0.25), u(0.015, 0.03), u(0.015, 0.03), u(0.02, 0.04)), u(400, 1500))
    if cat == "channel":
        return add(cat, channel_parts(u(0.08, 0.20), u(0.04, 0.08), u(0.025, 0.05), u(0.004, 0.008)), u(1000, 2500))
    if cat == "compound":
        return add(cat, compound_parts(rng), u(200, 900))
    raise ValueError(f"no catalogue family {cat!r}")


def _draw_family(cat: str, rng: np.random.Generator) -> tuple[tuple[Part, ...], float]:
    """One random instance of a built-in family: its parts and density [kg/m^3] (the draws in a fixed
    order, so that a set generated from a seed is the same in every version)."""
    u = rng.uniform
    if cat == "can":
        return cylinder_parts(u(0.025, 0.045), u(0.07, 0.20)), u(400, 900)
    if cat == "bottle":
        r = u(0.028, 0.045)
        return bottle_parts(r, u(0.15, 0.25), r * u(0.3, 0.5), u(0.025, 0.05)), u(250, 600)
    if cat == "jar":
        return jar_parts(u(0.035, 0.055), u(0.08, 0.15), u(0.01, 0.02)), u(300, 700)
    if cat == "sphere":
        return sphere_parts(u(0.03, 0.06)), u(150, 500)
    if cat == "ellipsoid":
        a, b = u(0.025, 0.06), u(0.025, 0.05)
        return ellipsoid_parts(a, b, u(0.025, 0.08)), u(200, 600)
    if cat == "bowl":
        return bowl_parts(u(0.05, 0.075), u(0.045, 0.07)), u(1500, 2500)
    if cat == "mug":
        return mug_parts(u(0.035, 0.048), u(0.075, 0.11)), u(1500, 2500)
    if cat == "convex":
        pts = rng.normal(size=(14, 3))
        return convex_parts(pts, np.array([u(0.05, 0.12), u(0.04, 0.09), u(0.05, 0.15)])), u(300, 800)
    raise ValueError(f"no built-in family {cat!r}")


def builtin_test_objects() -> list[ObjectSpec]:
    """The paper's 8 test objects from primitives with the real YCB dimensions and masses
    (Calli et al. 2015; dimensions as measured on the YCB google_16k scans)."""
    t = []
    t.append(ObjectSpec("pringles_can", "test", "can", cylinder_parts(0.0377, 0.2444), 0.205, 0.6))
    # body, a handle on -x and a spout on +x: 0.148 x 0.140 x 0.242 overall
    pitcher = [*cylinder_parts(0.0700, 0.2424)]
    pitcher.append(Part("box", (-0.0735, 0, 0.15), size=(0.004, 0.010, 0.060)))
    pitcher.append(Part("box", (-0.0715, 0, 0.205), size=(0.004, 0.010, 0.006)))
    pitcher.append(Part("box", (-0.0715, 0, 0.095), size=(0.004, 0.010, 0.006)))
    pitcher.append(Part("box", (0.0660, 0, 0.230), size=(0.006, 0.018, 0.0124)))
    t.append(ObjectSpec("pitcher", "test", "pitcher", tuple(pitcher), 0.178, 0.5))
    scrub = [*box_parts(0.0983, 0.0677, 0.205)]
    scrub.append(Part("cylinder", (0.012, 0, 0.2278), size=(0.0165, 0.0228)))
    t.append(ObjectSpec("soft_scrub", "test", "bottle", tuple(scrub), 1.131, 0.5))
    t.append(ObjectSpec("sugar_box", "test", "box", box_parts(0.0921, 0.0452, 0.1762), 0.514, 0.6))
    # elliptic lower body (a hull: a y-scaled cylinder is no MuJoCo primitive), rounded shoulder, cap
    ell = trimesh.creation.cylinder(radius=1.0, height=0.08, sections=32)
    ell.apply_scale([0.0479, 0.0289, 1.0])
    ell.apply_translation([0, 0, 0.040])
    mustard = [
        Part("mesh", vertices=np.asarray(ell.vertices), faces=np.asarray(ell.faces)),
        Part("ellipsoid", (0, 0, 0.080), size=(0.0479, 0.0289, 0.070)),
        Part("cylinder", (0.010, 0, 0.1700), size=(0.0120, 0.0214)),
    ]
    t.append(ObjectSpec("mustard_bottle", "test", "bottle", tuple(mustard), 0.603, 0.5))
    lego = [*box_parts(0.0640, 0.0322, 0.0190)]
    for i in range(4):
        for j in range(2):
            lego.append(Part("cylinder", (-0.024 + 0.016 * i, -0.008 + 0.016 * j, 0.0215), size=(0.0048, 0.0025)))
    t.append(ObjectSpec("lego", "test", "box", tuple(lego), 0.0372, 0.5))
    t.append(ObjectSpec("soccer_ball", "test", "sphere", sphere_parts(0.0630), 0.123, 0.8))
    t.append(ObjectSpec("mug", "test", "mug", mug_parts(0.0465, 0.0813, reach=0.0245), 0.118, 0.5))
    return t


NOVEL_SEED = 2021
"""Seed of the built-in novel test set (another draw than the training set's)."""


def capsule_lying_parts(radius: float, length: float) -> tuple[Part, ...]:
    """A capsule lying along x (a rolling pin, a marker): ``length`` is the straight part [m]."""
    q = (np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0)
    return (Part("capsule", (0, 0, radius), q, size=(radius, length / 2)),)


def prism_parts(n_sides: int, radius: float, height: float) -> tuple[Part, ...]:
    """A regular ``n_sides``-gon prism standing on a face (a hexagonal tin, a triangular bar)."""
    phi = 2 * np.pi * np.arange(n_sides) / n_sides
    ring = np.column_stack([radius * np.cos(phi), radius * np.sin(phi), np.zeros(n_sides)])
    pts = np.concatenate([ring, ring + [0, 0, height]])
    hull = trimesh.convex.convex_hull(pts)
    return (Part("mesh", vertices=np.asarray(hull.vertices), faces=np.asarray(hull.faces)),)


def frustum_parts(r_bottom: float, r_top: float, height: float) -> tuple[Part, ...]:
    """A truncated cone (a cup, a lamp shade): one convex mesh."""
    phi = 2 * np.pi * np.arange(32) / 32
    lo = np.column_stack([r_bottom * np.cos(phi), r_bottom * np.sin(phi), np.zeros(32)])
    hi = np.column_stack([r_top * np.cos(phi), r_top * np.sin(phi), np.full(32, height)])
    hull = trimesh.convex.convex_hull(np.concatenate([lo, hi]))
    return (Part("mesh", vertices=np.asarray(hull.vertices), faces=np.asarray(hull.faces)),)


def l_block_parts(sx: float, sy: float, sz: float, step: float) -> tuple[Part, ...]:
    """An L-shaped block: a slab of height ``step`` [m] with a tower of height ``sz`` on its -x half."""
    return (Part("box", (0, 0, step / 2), size=(sx / 2, sy / 2, step / 2)),
            Part("box", (-sx / 4, 0, sz / 2), size=(sx / 4, sy / 2, sz / 2)))


def dumbbell_parts(radius: float, bar_radius: float, length: float) -> tuple[Part, ...]:
    """Two spheres joined by a bar, lying along x."""
    q = (np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0)
    return (Part("sphere", (-length / 2, 0, radius), size=(radius,)), Part("sphere", (length / 2, 0, radius), size=(radius,)),
            Part("cylinder", (0, 0, radius), q, size=(bar_radius, length / 2)))


def plunger_parts(base_radius: float, base_height: float, handle_radius: float, height: float) -> tuple[Part, ...]:
    """A flat disc with an upright handle (a plunger, a candlestick)."""
    return (Part("cylinder", (0, 0, base_height / 2), size=(base_radius, base_height / 2)),
            Part("cylinder", (0, 0, base_height + (height - base_height) / 2), size=(handle_radius, (height - base_height) / 2)))


def builtin_novel_objects(seed: int = NOVEL_SEED) -> list[ObjectSpec]:
    """The novel test set: 44 generated objects that are not in training, from ``seed``.

    Other instances of the training families (24: box 4, can 3, bottle 3, jar 2, sphere 2, ellipsoid 2,
    bowl 2, mug 2, convex 4), flat plates 15-35 mm tall (4) and bars lying down (3), which have had
    training kin since the catalogue grew to 216, and 13 of kinds the training set lacks: lying capsules
    (3), prisms (2), frustums (2), L-blocks (2), dumbbells (2) and plungers (2). Named
    ``novel_<family>_NN``; sizes 1.5-25 cm, masses 0.03-1 kg, friction 0.3-1.0.
    """
    rng = np.random.default_rng(seed)
    objs: list[ObjectSpec] = []
    u = rng.uniform

    def add(cat: str, parts: tuple[Part, ...], density: float) -> None:
        idx = sum(o.category == cat for o in objs)
        objs.append(ObjectSpec(name=f"novel_{cat}_{idx:02d}", set="novel", category=cat, parts=parts,
                               mass=_mass_from_density(parts, density, lo=0.03), friction=round(float(u(0.3, 1.0)), 3)))

    for _ in range(4):
        w = u(0.05, 0.10)
        add("box", box_parts(w, max(0.04, w * u(0.3, 1.0)), float(np.clip(w * u(0.6, 2.4), 0.045, 0.25))), u(200, 600))
    for cat, count in (("can", 3), ("bottle", 3), ("jar", 2), ("sphere", 2), ("ellipsoid", 2), ("bowl", 2), ("mug", 2),
                       ("convex", 4)):
        for _ in range(count):
            add(cat, *_draw_family(cat, rng))
    # the kinds the training set lacks
    for _ in range(4):
        add("plate", box_parts(u(0.06, 0.12), u(0.04, 0.09), u(0.015, 0.035)), u(300, 800))
    for _ in range(3):
        add("bar", box_parts(u(0.12, 0.22), u(0.02, 0.035), u(0.02, 0.035)), u(300, 900))
    for _ in range(3):
        add("capsule", capsule_lying_parts(u(0.012, 0.03), u(0.06, 0.15)), u(300, 900))
    for n in (6, 3):
        add("prism", prism_parts(n, u(0.03, 0.05), u(0.06, 0.16)), u(300, 700))
    for _ in range(2):
        r = u(0.03, 0.05)
        add("frustum", frustum_parts(r, r * u(0.5, 0.8), u(0.07, 0.14)), u(300, 700))
    for _ in range(2):
        add("lblock", l_block_parts(u(0.08, 0.12), u(0.04, 0.07), u(0.07, 0.14), u(0.025, 0.04)), u(300, 700))
    for _ in range(2):
        add("dumbbell", dumbbell_parts(u(0.018, 0.03), u(0.008, 0.012), u(0.08, 0.14)), u(1000, 3000))
    for _ in range(2):
        add("plunger", plunger_parts(u(0.04, 0.06), u(0.01, 0.02), u(0.012, 0.02), u(0.12, 0.22)), u(300, 900))
    return objs


@functools.lru_cache(maxsize=1)
def _builtin_objects() -> tuple[ObjectSpec, ...]:
    """The built-in sets, made once per process (0.7 s; every command, worker and stage asks for them)."""
    return (*builtin_train_objects(), *builtin_test_objects(), *builtin_novel_objects())
