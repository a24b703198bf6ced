"""Kinematic facts of the right Allegro hand (V3), shared by the MuJoCo model and the grasp vector.

Numbers are the SimLab / MuJoCo Menagerie ``wonik_allegro`` kinematics (BSD-2-Clause, (c) 2016
SimLab), written here from the published table, not copied from any file. Lengths [m], angles [rad],
quaternions (w, x, y, z), masses [kg] (ManiSkill 3 URDF values, made consistent across the three
identical fingers).

Palm frame (the ``palm`` body): +x palm normal (the side the fingers flex towards), +y thumb side,
+z along the middle finger; the knuckle plane is at z ~ 0, the wrist at z = -0.095.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class JointSpec:
    name: str
    body: str
    parent: str
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    axis: tuple[float, float, float]
    range: tuple[float, float]
    mass: float


FINGERS = ("ff", "mf", "rf", "th")
"""First (index), middle, ring finger and thumb; joint order in every 16-vector."""

_Q_ID = (1.0, 0.0, 0.0, 0.0)
_J0 = (-0.47, 0.47)
_J1 = (-0.196, 1.61)
_J2 = (-0.174, 1.709)
_J3 = (-0.227, 1.618)
_BASE_POS = {"ff": (0.0, 0.0435, -0.001542), "mf": (0.0, 0.0, 0.0007), "rf": (0.0, -0.0435, -0.001542)}
_BASE_QUAT = {
    "ff": (0.999048, -0.0436194, 0.0, 0.0),
    "mf": _Q_ID,
    "rf": (0.999048, 0.0436194, 0.0, 0.0),
}


def _finger(f: str) -> list[JointSpec]:
    return [
        JointSpec(f"{f}j0", f"{f}_base", "palm", _BASE_POS[f], _BASE_QUAT[f], (0, 0, 1), _J0, 0.0119),
        JointSpec(f"{f}j1", f"{f}_proximal", f"{f}_base", (0, 0, 0.0164), _Q_ID, (0, 1, 0), _J1, 0.065),
        JointSpec(f"{f}j2", f"{f}_medial", f"{f}_proximal", (0, 0, 0.054), _Q_ID, (0, 1, 0), _J2, 0.0355),
        JointSpec(f"{f}j3", f"{f}_distal", f"{f}_medial", (0, 0, 0.0384), _Q_ID, (0, 1, 0), _J3, 0.0368),
    ]


JOINTS: tuple[JointSpec, ...] = (
    *_finger("ff"),
    *_finger("mf"),
    *_finger("rf"),
    JointSpec(
        "thj0", "th_base", "palm", (-0.0182, 0.019333, -0.045987),
        (0.477714, -0.521334, -0.521334, -0.477714), (-1, 0, 0), (0.263, 1.396), 0.0176,
    ),
    JointSpec("thj1", "th_proximal", "th_base", (-0.027, 0.005, 0.0399), _Q_ID, (0, 0, 1), (-0.105, 1.163), 0.0119),
    JointSpec("thj2", "th_medial", "th_proximal", (0, 0, 0.0177), _Q_ID, (0, 1, 0), (-0.189, 1.644), 0.038),
    JointSpec("thj3", "th_distal", "th_medial", (0, 0, 0.0514), _Q_ID, (0, 1, 0), (-0.162, 1.719), 0.0556),
)
"""The 16 joints in the order index 0-3, middle 0-3, ring 0-3, thumb 0-3."""

JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in JOINTS)
JOINT_LOWER = np.array([j.range[0] for j in JOINTS])
JOINT_UPPER = np.array([j.range[1] for j in JOINTS])
PALM_MASS = 0.4154

# Collision geometry, per body: (type, centre, half-sizes) in the body frame.
PALM_BOX = ((-0.0093, 0.0, -0.0475), (0.0204, 0.0565, 0.0475))
FINGER_BOXES = {
    "base": ((0.0, 0.0, 0.0082), (0.0098, 0.01375, 0.0082)),
    "proximal": ((0.0, 0.0, 0.027), (0.0098, 0.01375, 0.027)),
    "medial": ((0.0, 0.0, 0.0192), (0.0098, 0.01375, 0.0192)),
    "distal": ((0.0, 0.0, 0.008), (0.0098, 0.01375, 0.008)),
}
THUMB_BOXES = {
    "base": ((-0.0179, 0.009, 0.0145), (0.0179, 0.017, 0.02275)),
    "proximal": ((0.0, 0.0, 0.00885), (0.0098, 0.01375, 0.00885)),
    "medial": ((0.0, 0.0, 0.0257), (0.0098, 0.01375, 0.0257)),
    "distal": ((0.0, 0.0, 0.0157), (0.0098, 0.01375, 0.0157)),
}
FINGERTIP_CAPSULE = ((0.0, 0.0, 0.019), 0.012, 0.01)  # centre, radius, half-length (along z)
THUMBTIP_CAPSULE = ((0.0, 0.0, 0.035), 0.012, 0.008)

PALM_SITE_POS = (0.0, 0.0, 0.0)
"""The grasp frame ("palm link"): the Allegro base_link origin, at the centre of the knuckle line,
inside the palm (its front face is at x = +0.0111, the thumb base 7.5 cm towards the wrist), with the
palm-body axes. Every palm pose in this package (grasp configuration, heuristic stand-off, stored
``world_T_palm``) refers to it."""

# Actuation: realistic Allegro limits (about 0.7 N m continuous per joint) with a stiff position loop.
JOINT_KP = 3.0  # [N m / rad]
JOINT_DAMPING = 0.15  # [N m s / rad]
JOINT_ARMATURE = 0.002  # [kg m^2], reflected rotor inertia
JOINT_TORQUE_LIMIT = 0.7  # [N m]


def _axis_rotation(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def fingertip_points(joints16: np.ndarray) -> np.ndarray:
    """(4, 3) centres of the far spheres of the index, middle, ring and thumb tip capsules in the palm
    (site) frame at ``joints16`` [m]: forward kinematics of :data:`JOINTS` in numpy, so that planners
    place fingertips without a simulator (checked against MuJoCo in tests/test_hand.py)."""
    from activegrasp.geometry.transforms import quat_wxyz_to_matrix

    q = np.asarray(joints16, dtype=float)
    frames = {"palm": (np.eye(3), np.zeros(3))}
    for k, j in enumerate(JOINTS):
        Rp, tp = frames[j.parent]
        R = Rp @ quat_wxyz_to_matrix(np.asarray(j.quat)) @ _axis_rotation(j.axis, q[k])
        frames[j.body] = (R, tp + Rp @ np.asarray(j.pos))
    out = []
    for f in FINGERS:
        (c, _r, hl) = THUMBTIP_CAPSULE if f == "th" else FINGERTIP_CAPSULE
        R, t = frames[f"{f}_distal"]
        out.append(t + R @ (np.asarray(c) + [0.0, 0.0, hl]) - np.asarray(PALM_SITE_POS))
    return np.array(out)
