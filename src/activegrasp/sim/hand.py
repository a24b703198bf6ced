"""The right Allegro hand as MJCF, written from :mod:`activegrasp.hand_spec`.

The wrist is free-floating: the ``palm`` body has a free joint and is welded (a stiff, soft
equality constraint) to the mocap body ``palm_target``. Moving the mocap body moves the hand, so one
model serves every grasp: place the palm at any 6-D pose, move it along a path, lift it. The hand's
bodies are gravity-compensated, as an arm's controller would do.

Collision geometry only (boxes and fingertip capsules of the menagerie model); hand geoms do not
collide with each other (speed; fingers of the preshape never cross).
"""

from __future__ import annotations

from activegrasp.hand_spec import (
    FINGER_BOXES,
    FINGERS,
    FINGERTIP_CAPSULE,
    JOINT_ARMATURE,
    JOINT_DAMPING,
    JOINT_KP,
    JOINT_TORQUE_LIMIT,
    JOINTS,
    PALM_BOX,
    PALM_MASS,
    PALM_SITE_POS,
    THUMB_BOXES,
    THUMBTIP_CAPSULE,
)

HAND_GEOM_GROUP = 4
TIP_MASS = 0.0168


def _v(x) -> str:
    return " ".join(f"{float(a):.7g}" for a in x)


def hand_body_xml() -> str:
    """The ``palm`` body subtree (worldbody child) with free joint, geoms, joints and the palm site."""
    by_body = {j.body: j for j in JOINTS}
    children: dict[str, list[str]] = {}
    for j in JOINTS:
        children.setdefault(j.parent, []).append(j.body)

    def geoms(body: str) -> str:
        finger, link = body.split("_")
        boxes = THUMB_BOXES if finger == "th" else FINGER_BOXES
        pos, half = boxes[link]
        j = by_body[body]
        out = []
        box_mass = j.mass - (TIP_MASS if link == "distal" else 0.0)
        out.append(f'<geom name="{body}_col" class="hand" type="box" pos="{_v(pos)}" size="{_v(half)}" mass="{box_mass:.5g}"/>')
        if link == "distal":
            cpos, r, hl = THUMBTIP_CAPSULE if finger == "th" else FINGERTIP_CAPSULE
            out.append(
                f'<geom name="{finger}_tip" class="hand" type="capsule" pos="{_v(cpos)}" size="{r} {hl}" mass="{TIP_MASS}"/>'
            )
            out.append(f'<site name="{finger}_tip" pos="{_v((cpos[0], cpos[1], cpos[2] + hl + r))}" size="0.004"/>')
        return "".join(out)

    def body(name: str) -> str:
        j = by_body[name]
        inner = "".join(body(c) for c in children.get(name, []))
        return (
            f'<body name="{name}" pos="{_v(j.pos)}" quat="{_v(j.quat)}" gravcomp="1">'
            f'<joint name="{j.name}" class="hand" axis="{_v(j.axis)}" range="{_v(j.range)}"/>'
            f"{geoms(name)}{inner}</body>"
        )

    ppos, phalf = PALM_BOX
    fingers = "".join(body(c) for c in children["palm"])
    return (
        '<body name="palm" pos="0 0 1" gravcomp="1">'
        '<freejoint name="palm_free"/>'
        f'<geom name="palm_col" class="hand" type="box" pos="{_v(ppos)}" size="{_v(phalf)}" mass="{PALM_MASS}"/>'
        f'<site name="palm" pos="{_v(PALM_SITE_POS)}" size="0.005"/>'
        f"{fingers}</body>"
    )


def hand_default_xml() -> str:
    """``<default class="hand">`` for the hand's joints and geoms."""
    return (
        '<default class="hand">'
        f'<joint damping="{JOINT_DAMPING}" armature="{JOINT_ARMATURE}" limited="true"/>'
        f'<geom contype="2" conaffinity="1" group="{HAND_GEOM_GROUP}" condim="4" friction="1.0 0.02 0.0001" '
        'solref="0.004 1" rgba="0.2 0.2 0.22 1"/>'
        f'<position kp="{JOINT_KP}" forcerange="{-JOINT_TORQUE_LIMIT} {JOINT_TORQUE_LIMIT}"/>'
        "</default>"
    )


def hand_actuator_xml() -> str:
    """One torque-limited position actuator per joint, in :data:`JOINTS` order."""
    return "".join(
        f'<position name="{j.name}_act" class="hand" joint="{j.name}" ctrlrange="{_v(j.range)}"/>' for j in JOINTS
    )


def hand_contact_xml() -> str:
    """Palm-to-base exclusions of the menagerie model (others are parent-child, excluded anyway)."""
    return "".join(f'<exclude body1="palm" body2="{f}_base"/>' for f in FINGERS) + '<exclude body1="palm" body2="th_proximal"/>'


def hand_mocap_xml() -> tuple[str, str]:
    """(worldbody part, equality part) of the mocap body that drives the wrist."""
    return (
        '<body name="palm_target" mocap="true" pos="0 0 1"/>',
        '<weld name="wrist" body1="palm_target" body2="palm" relpose="0 0 0 1 0 0 0" solref="0.01 1" solimp="0.95 0.99 0.001"/>',
    )
