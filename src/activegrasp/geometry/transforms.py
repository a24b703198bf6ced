"""SE(3) helpers.

Conventions, stated once for the whole package:

* Quaternions are MuJoCo order **(w, x, y, z)**, unit norm.
* Euler angles are static-frame x-y-z (ROS ``tf`` default): ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``,
  i.e. SciPy ``Rotation.from_euler("xyz", [roll, pitch, yaw])``.
* A transform ``a_T_b`` is a (4, 4) homogeneous matrix mapping points in frame ``b`` to frame ``a``.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation


def quat_wxyz_to_matrix(quat: np.ndarray) -> np.ndarray:
    """(4,) quaternion (w, x, y, z) -> (3, 3) rotation matrix."""
    w, x, y, z = np.asarray(quat, dtype=float)
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def matrix_to_quat_wxyz(rot: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> (4,) quaternion (w, x, y, z) with w >= 0 (MuJoCo's ``mju_mat2Quat``:
    a trial converts a dozen poses, and SciPy's general path costs more than the physics around it)."""
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=float).reshape(9))
    return q if q[0] >= 0 else -q


def euler_xyz_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """(3,) static-frame (roll, pitch, yaw) [rad] -> (3, 3) rotation ``Rz @ Ry @ Rx``."""
    return Rotation.from_euler("xyz", np.asarray(rpy, dtype=float)).as_matrix()


def matrix_to_euler_xyz(rot: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (3,) static-frame (roll, pitch, yaw) [rad], each in [-pi, pi].

    At pitch = +-pi/2 (gimbal lock) roll and yaw are not unique; SciPy then sets yaw to 0, which still
    gives the same rotation back.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return Rotation.from_matrix(np.asarray(rot, dtype=float)).as_euler("xyz")


def make_transform(rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """(3, 3) rotation and (3,) translation [m] -> (4, 4) transform."""
    T = np.eye(4)
    T[:3, :3] = rot
    T[:3, 3] = pos
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a (4, 4) rigid transform."""
    R, p = T[:3, :3], T[:3, 3]
    return make_transform(R.T, -R.T @ p)


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply (4, 4) ``a_T_b`` to (N, 3) points in frame b; returns (N, 3) points in frame a."""
    pts = np.asarray(points, dtype=float)
    return pts @ T[:3, :3].T + T[:3, 3]


def pose_to_transform(pos: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    """Position (3,) [m] + quaternion (4,) (w, x, y, z) -> (4, 4)."""
    return make_transform(quat_wxyz_to_matrix(quat_wxyz), pos)


def rot_z(angle: float) -> np.ndarray:
    """(3, 3) rotation about z by ``angle`` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
