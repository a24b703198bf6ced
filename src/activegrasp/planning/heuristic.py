"""The data-generating heuristic planner of the paper (METHOD section 7, ref section 6).

It works from the perceived object only (point cloud + bounding box in the object frame):

1. Faces of the object-frame box: the top one, and two side faces: of the four, the one farthest from
   the camera and then the one farthest from the robot are dropped. Objects lower than
   ``min_side_height`` keep only the top face. Grasp k of a scene uses face ``k mod n_faces``.
2. Palm position = point + d * n + N(0, pos_std^2): for the top face the face centre, its normal and
   d ~ N(0.10, 0.03^2); for a side face the cloud point nearest the face centre, that point's
   estimated surface normal (pointing out) and d ~ N(0.07, 0.03^2). The palm frame is the centre of the
   palm's front face (:data:`activegrasp.hand_spec.PALM_SITE_POS`).
3. Palm x = -n tilted by N(0, approach_tilt_std^2) per axis (0.05 rad, about 3 degrees: a real
   arm's placement error; without it every top grasp has the palm normal exactly vertical). Thumb (palm y) hint: top face, the diagonal of the face's two box axes, pointing away
   from the camera; side face, the box axis of the face with the larger |z|, pointing up; plus
   N(0, 0.005^2) noise, made orthogonal to x; z = x cross y.
4. "Mount height": when the palm's lowest corner would be less than ``min_clearance`` above the table,
   the palm is raised so that it is ``U(min_clearance, max_clearance)`` above it (the original redraws
   the mount height in [table + 0.02, table + 0.05]).
5. **Low objects** (lower than ``low_height``, 4 cm): a top grasp is a fingertip pinch, as a person
   pinches a flat block: palm down, the fingers flexed (j1 ~ U(``pinch_finger_j1``), chosen with the
   clearance on 8 generated low boxes and discs that are in no test set: 54 of 144 grasps against 14
   with the first guess) and the thumb opposed, the pinch axis (palm z) along the object's shorter horizontal side, the palm at the height
   that puts the lowest fingertip ``U(pinch_clearance)`` above the table (stand-off from the object's
   height and the hand's kinematics, :func:`activegrasp.hand_spec.fingertip_points`), centred between
   fingertips and thumb tip. A palm 10 cm over a 24 mm block closes its fingers in the air: 1 of 78
   such grasps succeeded on the test objects. ``low_pinch=False`` keeps the paper's top grasp.
6. Joints uniform: j0 of index/middle/ring in [-0.30, 0.28], j1 in [-0.296, 0.207], thumb j0 in
   [1.1, 1.396], thumb j1 in [0.162, 0.896], joints 2 and 3 zero; all clipped to the hand model's
   limits. The original pins thumb j0 at 1.55, beyond the model's 1.396 limit, so every one of its
   grasps has the thumb at full opposition and a learned prior degenerates in that dimension; here
   it is drawn from the upper quarter of its range (0.263-1.396), opposed enough to pinch against
   the fingers, never at one value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from activegrasp.geometry.grasp import config_from_pose, grasp_type
from activegrasp.geometry.transforms import invert_transform, make_transform, transform_points
from activegrasp.hand_spec import (
    FINGERTIP_CAPSULE,
    JOINT_LOWER,
    JOINT_UPPER,
    PALM_BOX,
    PALM_SITE_POS,
    THUMBTIP_CAPSULE,
    fingertip_points,
)
from activegrasp.perception.observation import ObjectObservation
from activegrasp.rng import Seed, make_rng
from activegrasp.types import Preshape


@dataclass(frozen=True)
class HeuristicConfig:
    """Distances [m], angles [rad]."""

    top_standoff: float = 0.10
    side_standoff: float = 0.07
    standoff_std: float = 0.03
    pos_std: float = 0.005
    thumb_hint_std: float = 0.005
    approach_tilt_std: float = 0.05
    min_side_height: float = 0.03
    min_clearance: float = 0.02
    max_clearance: float = 0.05
    finger_j0: tuple[float, float] = (-0.30, 0.28)
    finger_j1: tuple[float, float] = (-0.296, 0.207)
    thumb_j0: tuple[float, float] = (1.1, 1.396)
    thumb_j1: tuple[float, float] = (0.162, 0.896)
    normal_neighbours: int = 20
    low_pinch: bool = True
    low_height: float = 0.04
    pinch_clearance: tuple[float, float] = (0.001, 0.004)
    pinch_finger_j1: tuple[float, float] = (1.3, 1.6)
    pinch_thumb_j0: tuple[float, float] = (1.2, 1.396)


def _palm_box_corners_site() -> np.ndarray:
    """(8, 3) corners of the palm collision box in the palm (site) frame."""
    c, h = np.asarray(PALM_BOX[0]), np.asarray(PALM_BOX[1])
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return c + signs * h - np.asarray(PALM_SITE_POS)


class HeuristicPlanner:
    """Plans preshapes for one perceived object."""

    name = "heuristic"

    def __init__(self, config: HeuristicConfig | None = None, camera_position: np.ndarray | None = None,
                 robot_base_xy: np.ndarray | None = None) -> None:
        self.config = config or HeuristicConfig()
        self.camera_position = np.asarray(camera_position if camera_position is not None else (-0.7, 0.0, 1.15), dtype=float)
        self.robot_base_xy = np.asarray(robot_base_xy if robot_base_xy is not None else (0.0, 0.8), dtype=float)
        self._corners = _palm_box_corners_site()

    def faces(self, obs: ObjectObservation) -> list[tuple[str, np.ndarray, np.ndarray, int]]:
        """Candidate faces as (name, world centre, world outward normal, box-axis index)."""
        R, c = obs.world_T_object[:3, :3], obs.world_T_object[:3, 3]
        h = obs.size / 2
        faces = []
        for axis in range(3):
            for sign in (1, -1):
                n = sign * R[:, axis]
                faces.append((f"{'+' if sign > 0 else '-'}{'xyz'[axis]}", c + n * h[axis], n, axis))
        faces.sort(key=lambda f: f[1][2])
        top, sides = faces[-1], faces[1:-1]
        if obs.size[2] < self.config.min_side_height:
            return [("top", top[1], top[2], top[3])]
        sides = sorted(sides, key=lambda f: np.linalg.norm(f[1] - self.camera_position))[:-1]
        robot = np.array([*self.robot_base_xy, c[2]])
        sides = sorted(sides, key=lambda f: np.linalg.norm(f[1] - robot))[:-1]
        return [("top", top[1], top[2], top[3])] + [(f"side{f[0]}", f[1], f[2], f[3]) for f in sides]

    def plan(self, obs: ObjectObservation, n_grasps: int, seed: Seed = None) -> list[Preshape]:
        """``n_grasps`` preshapes, grasp k on face ``k mod n_faces``."""
        rng = make_rng(seed)
        faces = self.faces(obs)
        tree = cKDTree(obs.points_world)
        return [self._grasp(obs, faces[k % len(faces)], tree, rng) for k in range(n_grasps)]

    def plan_one(self, obs: ObjectObservation, seed: Seed = None) -> Preshape:
        """One preshape on a face drawn uniformly from the candidates (for evaluation)."""
        rng = make_rng(seed)
        faces = self.faces(obs)
        return self._grasp(obs, faces[int(rng.integers(len(faces)))], cKDTree(obs.points_world), rng)

    def _grasp(self, obs: ObjectObservation, face, tree: cKDTree, rng: np.random.Generator) -> Preshape:
        cfg = self.config
        pts = obs.points_world
        R = obs.world_T_object[:3, :3]
        name, centre, face_n, axis = face
        if name == "top" and cfg.low_pinch and obs.size[2] < cfg.low_height:
            return self.pinch(obs, rng)
        if name == "top":
            point, n = centre, face_n
            d = cfg.top_standoff + rng.normal(0, cfg.standoff_std)
            a1, a2 = [R[:, i] for i in range(3) if i != axis]
            hint = -(a1 + a2)
            away = centre - self.camera_position
            away[2] = 0.0
            if hint @ away < 0:
                hint = -hint
        else:
            _, i = tree.query(centre)
            point = pts[i]
            n = self._normal(pts, tree, point, face_n)
            d = cfg.side_standoff + rng.normal(0, cfg.standoff_std)
            in_plane = [R[:, j] for j in range(3) if j != axis]
            hint = max(in_plane, key=lambda v: abs(v[2]))
            if hint[2] < 0:
                hint = -hint
        pos = point + d * n + rng.normal(0, cfg.pos_std, 3)
        x = -n / np.linalg.norm(n) + rng.normal(0, cfg.approach_tilt_std, 3)
        x /= np.linalg.norm(x)
        y = hint + rng.normal(0, cfg.thumb_hint_std, 3)
        y -= (y @ x) * x
        y /= np.linalg.norm(y)
        z = np.cross(x, y)
        world_T_palm = make_transform(np.column_stack([x, y, z]), pos)
        table_z = obs.table_offset / obs.table_normal[2]
        low = transform_points(world_T_palm, self._corners)[:, 2].min()
        if low < table_z + cfg.min_clearance:
            world_T_palm[2, 3] += table_z + rng.uniform(cfg.min_clearance, cfg.max_clearance) - low
        joints = np.zeros(16)
        for f in range(3):
            joints[4 * f] = rng.uniform(*cfg.finger_j0)
            joints[4 * f + 1] = rng.uniform(*cfg.finger_j1)
        joints[12] = rng.uniform(*cfg.thumb_j0)
        joints[13] = rng.uniform(*cfg.thumb_j1)
        joints = np.clip(joints, JOINT_LOWER, JOINT_UPPER)
        q = config_from_pose(invert_transform(obs.world_T_object) @ world_T_palm, joints)
        return Preshape(world_T_palm, joints, q, self.name, grasp_type(world_T_palm), {"face": name})

    def pinch(self, obs: ObjectObservation, rng: np.random.Generator) -> Preshape:
        """A top fingertip pinch of a low object (module docstring, point 5)."""
        cfg = self.config
        R, c = obs.world_T_object[:3, :3], obs.world_T_object[:3, 3]
        joints = np.zeros(16)
        for f in range(3):
            joints[4 * f] = rng.uniform(-0.1, 0.1)
            joints[4 * f + 1] = rng.uniform(*cfg.pinch_finger_j1)
        joints[12] = rng.uniform(*cfg.pinch_thumb_j0)
        joints[13] = rng.uniform(*cfg.thumb_j1)
        joints = np.clip(joints, JOINT_LOWER, JOINT_UPPER)
        tips = fingertip_points(joints)  # palm frame: x down, z the pinch axis
        radii = np.array([FINGERTIP_CAPSULE[1]] * 3 + [THUMBTIP_CAPSULE[1]])
        short = 0 if obs.size[0] < obs.size[1] else 1  # the object's shorter horizontal box axis
        z = R[:, short] * (1 if rng.random() < 0.5 else -1) + rng.normal(0, cfg.thumb_hint_std, 3)
        x = np.array([0.0, 0.0, -1.0]) + rng.normal(0, cfg.approach_tilt_std, 3)
        x /= np.linalg.norm(x)
        z -= (z @ x) * x
        z /= np.linalg.norm(z)
        rot = np.column_stack([x, np.cross(z, x), z])
        mid = 0.5 * (tips[:3].mean(axis=0) + tips[3])  # between the fingertips and the thumb tip
        table_z = obs.table_offset / obs.table_normal[2]
        pos = c - rot @ mid + rng.normal(0, cfg.pos_std, 3)
        low = (pos + tips @ rot.T)[:, 2] - radii  # the fingertips' lowest points in the world
        pos[2] += table_z + rng.uniform(*cfg.pinch_clearance) - low.min()
        world_T_palm = make_transform(rot, pos)
        q = config_from_pose(invert_transform(obs.world_T_object) @ world_T_palm, joints)
        return Preshape(world_T_palm, joints, q, self.name, grasp_type(world_T_palm), {"face": "top_pinch"})

    def _normal(self, pts: np.ndarray, tree: cKDTree, point: np.ndarray, outward: np.ndarray) -> np.ndarray:
        k = min(self.config.normal_neighbours, len(pts))
        _, idx = tree.query(point, k=k)
        nb = pts[np.atleast_1d(idx)]
        if len(nb) < 3:
            return outward
        _, _, vt = np.linalg.svd(nb - nb.mean(axis=0), full_matrices=False)
        n = vt[2]
        return n if n @ outward >= 0 else -n
