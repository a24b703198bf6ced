"""The 14-D grasp configuration and its bounds (METHOD section 1).

``q = [x, y, z, roll, pitch, yaw, ffj0, ffj1, mfj0, mfj1, rfj0, rfj1, thj0, thj1]``: the palm
frame (see :data:`activegrasp.hand_spec.PALM_SITE_POS`) in the **object frame** as position [m] and
static-frame x-y-z Euler angles [rad], then the first two joints of each finger [rad]. Joints 2 and 3
of every finger are 0 in the preshape; the grasp controller closes them.
"""

from __future__ import annotations

import numpy as np

from activegrasp.geometry.transforms import euler_xyz_to_matrix, make_transform, matrix_to_euler_xyz
from activegrasp.hand_spec import JOINT_LOWER, JOINT_NAMES, JOINT_UPPER

CONFIG_DIM = 14
CONFIG_NAMES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw", "ffj0", "ffj1", "mfj0", "mfj1", "rfj0", "rfj1", "thj0", "thj1")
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
    q[3:6] = matrix_to_euler_xyz(object_T_palm[:3, :3])
    q[6:] = np.asarray(joints16)[PRESHAPE_JOINT_INDEX]
    return q


def pose_from_config(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(14,) q -> ((4, 4) object_T_palm, (16,) joints)."""
    q = np.asarray(q, dtype=float)
    return make_transform(euler_xyz_to_matrix(q[3:6]), q[:3]), joints16_from_preshape(q[6:])


def config_bounds(object_extents: np.ndarray, margin: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper (14,) bounds: a palm box of half-size ``extents / 2 + margin`` [m] around the
    object-frame origin, Euler angles in [-pi, pi], the hand model's joint limits."""
    half = np.asarray(object_extents, dtype=float) / 2.0 + margin
    lo = np.concatenate([-half, [-np.pi] * 3, JOINT_LOWER[PRESHAPE_JOINT_INDEX]])
    hi = np.concatenate([half, [np.pi] * 3, JOINT_UPPER[PRESHAPE_JOINT_INDEX]])
    return lo, hi


OVERHEAD_COS = np.cos(np.deg2rad(45.0))


def grasp_type(world_T_palm: np.ndarray) -> str:
    """``"overhead"`` when the palm normal (palm +x, the approach direction) points down within 45
    degrees of world -z, else ``"side"``."""
    approach = np.asarray(world_T_palm)[:3, 0]
    return "overhead" if -approach[2] >= OVERHEAD_COS else "side"
