"""The robot world: the table-top scene of :mod:`activegrasp.sim.scene` (table, one object, the camera's world) with
the paper's robot standing beside the table in place of the free-floating hand, and the feasibility of a grasp on
it: an arm configuration for the preshape and for every point of the approach (inverse kinematics, joint limits),
none of which puts the arm or the hand into the table, the floor or the object."""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field

import mujoco
import numpy as np

from activegrasp.errors import SimulationError
from activegrasp.sim.objects import ObjectSpec
from activegrasp.sim.robot import HAND_PREFIX, ROBOTS, robot_spec, shared_kinematics
from activegrasp.sim.scene import SceneConfig, SimWorld, build_scene_xml

ROBOT_PREFIX = "robot/"
VISUAL_GROUP = 2  # Menagerie's visual meshes (its collision geoms are group 3)
PARK = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
"""Where the arm waits while a scene settles: straight up, clear of the table and the object."""


class RobotWorld(SimWorld):
    """One compiled model (table + object + robot) for every scene of that object; the robot's bodies are
    gravity-compensated (as its controller would) and its joints position-controlled by the files' actuators."""

    def __init__(self, obj: ObjectSpec, config: SceneConfig | None = None, robot: str = "allegro-iiwa14",
                 robots_dir: str | os.PathLike | None = None, download: bool = True) -> None:
        self.obj, self.config, self.robot = obj, config or SceneConfig(), ROBOTS.get(robot)
        xml, assets = build_scene_xml(obj, self.config, with_hand=False)
        spec = mujoco.MjSpec.from_string(xml, assets=assets)
        rob = robot_spec(robot, robots_dir, download)
        for b in rob.bodies:
            b.gravcomp = 1.0
        rob.option.cone, rob.option.impratio = spec.option.cone, spec.option.impratio  # the scene's (no attach conflict)
        with warnings.catch_warnings():  # "a child without asset dict": the robot's meshes come from its own files
            warnings.filterwarnings("ignore", message="Attaching a child without asset dict")
            spec.attach(rob, prefix=ROBOT_PREFIX, frame=spec.worldbody.add_frame())
        try:
            self.model = spec.compile()
        except ValueError as exc:
            raise SimulationError(f"cannot build the robot world for {obj.name!r}: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        self.kin = shared_kinematics(robot, None if robots_dir is None else str(robots_dir), download)
        m, r = self.model, self.robot
        self.object_body = m.body("object").id
        self.table_geom, self.floor_geom = m.geom("table").id, m.geom("floor").id
        self.object_qpos_adr = int(m.jnt_qposadr[m.joint("object_free").id])
        self.object_dof_adr = int(m.jnt_dofadr[m.joint("object_free").id])
        arm = np.array([m.joint(ROBOT_PREFIX + j).id for j in r.arm.joints])
        hand = np.array([m.joint(ROBOT_PREFIX + HAND_PREFIX + j).id for j in r.hand.joints])
        self.arm_qpos_adr, self.arm_dof_adr = m.jnt_qposadr[arm].copy(), m.jnt_dofadr[arm].copy()
        self.hand_joint_qpos_adr, self.hand_joint_dof_adr = m.jnt_qposadr[hand].copy(), m.jnt_dofadr[hand].copy()
        self.hand_joint_range = m.jnt_range[hand].copy()
        self.palm_body = m.body(ROBOT_PREFIX + HAND_PREFIX + r.hand.palm_body).id
        self.palm_site = m.site(ROBOT_PREFIX + HAND_PREFIX + "palm").id
        base = m.body(ROBOT_PREFIX + "base").id
        in_hand = np.array([_is_under(m.body_parentid, b, self.palm_body) for b in range(m.nbody)])
        in_robot = np.array([_is_under(m.body_parentid, b, base) for b in range(m.nbody)])
        collides = (m.geom_contype > 0) | (m.geom_conaffinity > 0)
        self.hand_geom_mask = in_hand[m.geom_bodyid] & collides
        self.arm_geom_mask = in_robot[m.geom_bodyid] & ~in_hand[m.geom_bodyid] & collides
        self.object_geom_mask = m.geom_bodyid == self.object_body
        self.object_collision_mask = self.object_geom_mask & (m.geom_contype > 0)
        self.arm_actuators = np.array([_actuator_of(m, ROBOT_PREFIX + j) for j in r.arm.joints])
        self.hand_actuators = np.array([_actuator_of(m, ROBOT_PREFIX + HAND_PREFIX + j) for j in r.hand.joints])
        self.body_T_site = np.eye(4)
        self.hand_prefix = ROBOT_PREFIX + HAND_PREFIX  # the trial finds the hand's links and joints by it
        self.picture_groups = (VISUAL_GROUP,)  # the robot's visual meshes in pictures
        self.picture_scale = 2.0  # and the camera twice as far back: the hand and most of the arm
        self.picture_target_geoms = in_hand[m.geom_bodyid] | self.object_geom_mask  # what the arm must not hide

    def park_hand(self) -> None:
        """The arm straight up, the fingers open at zero (clipped to their limits), the controls holding them."""
        d = self.data
        d.qpos[self.arm_qpos_adr] = PARK
        d.qpos[self.hand_joint_qpos_adr] = np.clip(0.0, self.hand_joint_range[:, 0], self.hand_joint_range[:, 1])
        d.qvel[self.arm_dof_adr] = 0.0
        d.qvel[self.hand_joint_dof_adr] = 0.0
        d.ctrl[self.arm_actuators] = PARK
        d.ctrl[self.hand_actuators] = d.qpos[self.hand_joint_qpos_adr]

    def set_robot(self, q_arm: np.ndarray, joints16: np.ndarray) -> None:
        """The robot at the arm's joints ``q_arm`` and the hand's ``joints16``, the controls holding them."""
        d = self.data
        d.qpos[self.arm_qpos_adr] = q_arm
        d.qpos[self.hand_joint_qpos_adr] = joints16
        d.qvel[self.arm_dof_adr] = 0.0
        d.qvel[self.hand_joint_dof_adr] = 0.0
        d.ctrl[self.arm_actuators] = q_arm
        d.ctrl[self.hand_actuators] = joints16


@dataclass
class ArmPlan:
    """The arm's way to a preshape: ``reason`` is '' when it is feasible, else why not (``unreachable_preshape``,
    ``unreachable_approach``, ``preshape_hand_collides_with_object``, ``approach_arm_collides_with_table``,
    ...); ``path`` holds the arm's joints from the start of the approach to the preshape."""

    reason: str
    path: list[np.ndarray] = field(default_factory=list)
    contacts: list[str] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        return not self.reason


def plan_arm(world: RobotWorld, world_T_palm: np.ndarray, joints16: np.ndarray, approach_distance: float = 0.10,
             checks: int = 6, tolerance: float = 0.0005, arm_seed: np.ndarray | None = None) -> ArmPlan:
    """The arm along the straight approach (``approach_distance`` back along the palm normal) to the preshape: the
    start by IK with restarts (the first from ``arm_seed``, the joints a plan in the arm's joints found for the
    preshape, where there is one), each next point from the one before (so the path stays on one branch of the arm),
    every point checked against the joint limits and for contact of the arm or the hand with table, floor and
    object (the scene as it is in ``world.data``: restore the settled scene first)."""
    m, d = world.model, world.data
    world_T_palm = np.asarray(world_T_palm, dtype=float)
    offsets = np.linspace(approach_distance, 0.0, max(2, checks))
    qpos0 = d.qpos.copy()
    path: list[np.ndarray] = []
    try:
        for k, off in enumerate(offsets):
            T = world_T_palm.copy()
            T[:3, 3] -= off * world_T_palm[:3, 0]
            r = world.kin.solve(T, arm_seed) if k == 0 else world.kin.ik(T, path[-1])
            where = "preshape" if k == len(offsets) - 1 else "approach"
            if not r.converged:
                return ArmPlan(f"unreachable_{where}", path)
            path.append(r.q)
            world.set_robot(r.q, joints16)
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            hit = _robot_hits(world, tolerance)
            if hit:
                return ArmPlan(f"{where}_{hit[0]}", path, hit)
    finally:
        d.qpos[:] = qpos0
        mujoco.mj_forward(m, d)
    return ArmPlan("", path)


def _robot_hits(world: RobotWorld, tolerance: float) -> list[str]:
    """What the robot touches beyond ``tolerance``: ``hand_collides_with_object``, ``arm_collides_with_table``, ..."""
    d = world.data
    n = d.ncon
    if not n:
        return []
    g1, g2, dist = d.contact.geom1[:n], d.contact.geom2[:n], d.contact.dist[:n]
    env = world.object_geom_mask.copy()
    env[[world.table_geom, world.floor_geom]] = True
    out = []
    for part, mask in (("hand", world.hand_geom_mask), ("arm", world.arm_geom_mask)):
        hit = ((mask[g1] & env[g2]) | (mask[g2] & env[g1])) & (dist < -tolerance)
        for g in np.unique(np.where(mask[g1], g2, g1)[hit]):
            what = "object" if world.object_geom_mask[g] else "table" if g == world.table_geom else "floor"
            out.append(f"{part}_collides_with_{what}")
    return sorted(set(out))


def _is_under(parent: np.ndarray, b: int, ancestor: int) -> bool:
    while True:
        if b == ancestor:
            return True
        if b == 0:
            return False
        b = int(parent[b])


def _actuator_of(m, joint: str) -> int:
    jid = m.joint(joint).id
    hits = [a for a in range(m.nu) if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and m.actuator_trnid[a, 0] == jid]
    if not hits:
        raise SimulationError(f"the robot's joint {joint} has no position actuator in its model file")
    return hits[0]
