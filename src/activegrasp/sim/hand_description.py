"""A hand as a model file and a short description: which body is the palm (the grasp frame), which joints shape
the preshape (the paper's 8 for the Allegro: the first two of each finger), which close the grasp, which bodies
are the fingertips. Everything else (kinematics, limits, collision geometry, masses) comes from the file."""

from __future__ import annotations

from dataclasses import dataclass

from activegrasp.errors import InputError


@dataclass(frozen=True)
class HandDescription:
    name: str
    menagerie: str  # Menagerie's folder
    file: str
    palm_body: str
    """The grasp frame is this body's frame (for the Allegro: +x palm normal, +y thumb side, +z the middle finger)."""
    joints: tuple[str, ...]
    """Every hand joint in the order of the package's 16-vectors (index, middle, ring, thumb; base to tip)."""
    preshape_joints: tuple[str, ...]
    closing_joints: tuple[str, ...]
    fingertip_bodies: tuple[str, ...]
    wrist_offset: float
    """How far the palm frame lies ahead of the hand's wrist plane along its +z [m]: the palm body stands this far out
    from the arm's flange, so that the wrist sits on it."""
    kp: float = 3.0
    """The joints' position gain [N m / rad] and ``torque_limit`` [N m], ``damping`` [N m s / rad], ``armature``, and the contact
    stiffness of the hand's collision geoms (``solref``, ``condim``): the floating hand's (hand_spec.py), so that the
    hand closes and squeezes as it does there. The file's own (kp 1, no torque limit, MuJoCo's default soft contacts)
    are a simulation default, not the hand's; a realistic Allegro joint gives about 0.7 N m continuous."""
    torque_limit: float = 0.7
    damping: float = 0.15
    armature: float = 0.002  # [kg m^2], reflected rotor inertia (the file has none)
    solref: tuple[float, float] = (0.004, 1.0)
    condim: int = 4

    def check(self, spec, path) -> None:
        """Every body and joint the description names is in the model ``spec`` read from ``path``: else a one-line
        error naming what is missing."""
        bodies = {b.name for b in spec.bodies}
        joints = {j.name for j in spec.joints}
        for kind, names, have in (("body", (self.palm_body, *self.fingertip_bodies), bodies),
                                  ("joint", (*self.joints, *self.preshape_joints, *self.closing_joints), joints)):
            missing = [n for n in names if n not in have]
            if missing:
                raise InputError(f"{path} has no {kind} {missing[0]!r}, which the {self.name} hand description names; "
                                 f"give the {self.menagerie} model it describes")


ALLEGRO = HandDescription(
    name="allegro",
    menagerie="wonik_allegro",
    file="right_hand.xml",
    palm_body="palm",
    joints=tuple(f"{f}j{k}" for f in ("ff", "mf", "rf", "th") for k in range(4)),
    preshape_joints=("ffj0", "ffj1", "mfj0", "mfj1", "rfj0", "rfj1", "thj0", "thj1"),
    closing_joints=("ffj1", "ffj2", "ffj3", "mfj1", "mfj2", "mfj3", "rfj1", "rfj2", "rfj3", "thj2", "thj3"),
    fingertip_bodies=("ff_tip", "mf_tip", "rf_tip", "th_tip"),
    wrist_offset=0.11,  # the wrist 0.095 m behind the knuckle line, on a 15 mm mount plate: with none, 32 of 144
    # thumb configurations across its range touch the flange's link (the thumb's preshape then cannot be reached)
)
"""Wonik's Allegro hand V3 (right) as MuJoCo Menagerie models it (BSD-2-Clause, (c) 2016 SimLab)."""

HANDS = {h.name: h for h in (ALLEGRO,)}
