"""The 14-D grasp configuration and its bounds (METHOD section 1).

``q = [x, y, z, roll, pitch, yaw, ffj0, ffj1, mfj0, mfj1, rfj0, rfj1, thj0, thj1]``: the palm
frame (see :data:`activegrasp.hand_spec.PALM_SITE_POS`) in the **object frame** as position [m] and
three angles [rad], then the first two joints of each finger [rad]. Joints 2 and 3 of every finger
are 0 in the preshape; the grasp controller closes them.

The angles are the static-frame x-y-z Euler angles (``R = Rz(yaw) Ry(pitch) Rx(roll)``) of the
*grasp frame* G, the palm frame with its axes renamed: G's x is the palm's +z (along the middle
finger), G's y the palm's +x (the palm normal), G's z the palm's +y (thumb side). Euler angles are
singular (gimbal lock) where G's x points along object z, i.e. where the fingers point straight up
or down. Taking the palm frame itself, as the paper does, puts the singularity where the palm normal
is vertical: exactly on every top grasp, whose roll and yaw then collapse into one angle. With G the
singularity lies where neither planner puts a grasp (both heuristic families keep the fingers
along a face, near horizontal): side grasps have pitch ~ 0 and roll ~ 0, top grasps pitch ~ 0 and
roll ~ +-pi/2.
"""

from __future__ import annotations

import numpy as np

from activegrasp.geometry.transforms import euler_xyz_to_matrix, make_transform, matrix_to_euler_xyz
from activegrasp.hand_spec import JOINT_LOWER, JOINT_NAMES, JOINT_UPPER

CONFIG_DIM = 14
CONFIG_NAMES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw", "ffj0", "ffj1", "mfj0", "mfj1", "rfj0", "rfj1", "thj0", "thj1")
PALM_R_GRASP = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
"""(3, 3) rotation palm <- grasp frame: its columns are G's x, y, z axes in the palm frame
(palm +z, +x, +y)."""
PRESHAPE_JOINT_INDEX = np.array([JOINT_NAMES.index(n) for n in CONFIG_NAMES[6:]])
"""Indices into the 16-joint vector of the 8 preshape joints of q."""


def joints16_from_preshape(preshape8: np.ndarray) -> np.ndarray:
    """(8,) preshape joints -> (16,) hand joints with joints 2 and 3 of every finger at 0."""
    j = np.zeros(16)
    j[PRESHAPE_JOINT_INDEX] = preshape8
    return j


def config_from_pose(object_T_palm: np.ndarray, joints16: np.ndarray) -> np.ndarray:
    """(4, 4) palm pose in the object frame + (16,) joints -> (14,) configuration q."""
    q = np.empty(CONFIG_DIM)
    q[:3] = object_T_palm[:3, 3]
    q[3:6] = matrix_to_euler_xyz(object_T_palm[:3, :3] @ PALM_R_GRASP)
    q[6:] = np.asarray(joints16)[PRESHAPE_JOINT_INDEX]
    return q


def pose_from_config(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(14,) q -> ((4, 4) object_T_palm, (16,) joints)."""
    q = np.asarray(q, dtype=float)
    return make_transform(euler_xyz_to_matrix(q[3:6]) @ PALM_R_GRASP.T, q[:3]), joints16_from_preshape(q[6:])


def config_bounds(object_extents: np.ndarray, margin: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper (14,) bounds: a palm box of half-size ``extents / 2 + margin`` [m] around the
    object-frame origin, Euler angles in [-pi, pi], the hand model's joint limits."""
    half = np.asarray(object_extents, dtype=float) / 2.0 + margin
    lo = np.concatenate([-half, [-np.pi] * 3, JOINT_LOWER[PRESHAPE_JOINT_INDEX]])
    hi = np.concatenate([half, [np.pi] * 3, JOINT_UPPER[PRESHAPE_JOINT_INDEX]])
    return lo, hi


CONFIG_WIDTH = np.concatenate([[0.30] * 3, [2 * np.pi] * 3, (JOINT_UPPER - JOINT_LOWER)[PRESHAPE_JOINT_INDEX]])
"""(14,) a fixed width per dimension of q: 0.30 m for the palm position (twice the default
position margin), 2 pi for the angles, the joint ranges. The model's standardisation floors each
standard deviation at a share of it, so a dimension the data hardly vary cannot blow up the prior."""

OVERHEAD_COS = np.cos(np.deg2rad(45.0))


def grasp_type(world_T_palm: np.ndarray) -> str:
    """``"overhead"`` when the palm normal (palm +x, the approach direction) points down within 45
    degrees of world -z, else ``"side"``."""
    approach = np.asarray(world_T_palm)[:3, 0]
    return "overhead" if -approach[2] >= OVERHEAD_COS else "side"
