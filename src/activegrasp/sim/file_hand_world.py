"""The table-top world with a hand from its model file (Menagerie's Allegro) on the floating wrist: the robot world's
hand without its arm. It separates what the hand's file changes (collision geometry, masses, inertias) from what
the arm changes (reach, collisions, tracking), each measured against the built-in hand on the same grasps
(``benchmarks/hand_models.py``). The wrist is welded to a mocap body as the built-in hand's is."""

from __future__ import annotations

import os
import warnings

import mujoco
import numpy as np

from activegrasp.errors import SimulationError
from activegrasp.sim.hand_description import HANDS
from activegrasp.sim.objects import ObjectSpec
from activegrasp.sim.robot import HAND_PREFIX, _actuate
from activegrasp.sim.robot_models import load_spec, model_file
from activegrasp.sim.robot_scene import VISUAL_GROUP, _actuator_of, _is_under
from activegrasp.sim.scene import SceneConfig, SimWorld, build_scene_xml
from activegrasp.sim.trial import GraspTrial

WELD_SOLREF, WELD_SOLIMP = (0.01, 1.0), (0.95, 0.99, 0.001, 0.5, 2.0)  # the built-in hand's weld (sim/hand.py)


class FileHandWorld(SimWorld):
    """Table + object + the hand of ``hand`` (a :data:`HANDS` name) from its model file, its palm body free and
    welded to the mocap body ``palm_target``; the palm site at the palm body's frame (the description's grasp
    frame), the hand gravity-compensated and actuated as the robot's hand is."""

    def __init__(self, obj: ObjectSpec, config: SceneConfig | None = None, hand: str = "allegro",
                 robots_dir: str | os.PathLike | None = None, download: bool = True) -> None:
        self.obj, self.config = obj, config or SceneConfig()
        desc = HANDS[hand]
        xml, assets = build_scene_xml(obj, self.config, with_hand=False)
        spec = mujoco.MjSpec.from_string(xml, assets=assets)
        path = model_file(desc.menagerie, desc.file, robots_dir, download)
        h = load_spec(path)
        desc.check(h, path)
        palm = h.body(desc.palm_body)
        palm.quat, palm.pos = [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        palm.add_freejoint(name="palm_free")
        palm.add_site(name="palm", size=[0.005, 0, 0])
        for b in h.bodies:
            b.gravcomp = 1.0
        _actuate(h, desc)
        h.option.cone, h.option.impratio = spec.option.cone, spec.option.impratio  # the scene's, as the robot world's
        with warnings.catch_warnings():  # "a child without asset dict": the hand's meshes come from its own file
            warnings.filterwarnings("ignore", message="Attaching a child without asset dict")
            spec.attach(h, prefix=HAND_PREFIX, frame=spec.worldbody.add_frame())
        spec.worldbody.add_body(name="palm_target", mocap=True, pos=[0.0, 0.0, 1.0])
        eq = spec.add_equality(name="wrist", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                               name1="palm_target", name2=HAND_PREFIX + desc.palm_body)
        eq.data[:] = 0.0  # (the spec's default anchor is not the origin)
        eq.data[6] = eq.data[10] = 1.0  # relpose: identity quaternion; torquescale 1
        eq.solref, eq.solimp = list(WELD_SOLREF), list(WELD_SOLIMP)
        try:
            self.model = spec.compile()
        except ValueError as exc:
            raise SimulationError(f"cannot build the {hand} hand's world for {obj.name!r}: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.object_body = m.body("object").id
        self.palm_body = m.body(HAND_PREFIX + desc.palm_body).id
        self.mocap_id = int(m.body_mocapid[m.body("palm_target").id])
        self.palm_site = m.site(HAND_PREFIX + "palm").id
        self.table_geom, self.floor_geom = m.geom("table").id, m.geom("floor").id
        self.object_qpos_adr = int(m.jnt_qposadr[m.joint("object_free").id])
        self.object_dof_adr = int(m.jnt_dofadr[m.joint("object_free").id])
        self.palm_qpos_adr = int(m.jnt_qposadr[m.joint(HAND_PREFIX + "palm_free").id])
        self.palm_dof_adr = int(m.jnt_dofadr[m.joint(HAND_PREFIX + "palm_free").id])
        hand = np.array([m.joint(HAND_PREFIX + j).id for j in desc.joints])
        self.hand_joint_qpos_adr, self.hand_joint_dof_adr = m.jnt_qposadr[hand].copy(), m.jnt_dofadr[hand].copy()
        self.hand_joint_range = m.jnt_range[hand].copy()
        in_hand = np.array([_is_under(m.body_parentid, b, self.palm_body) for b in range(m.nbody)])
        self.hand_geom_mask = in_hand[m.geom_bodyid] & ((m.geom_contype > 0) | (m.geom_conaffinity > 0))
        self.object_geom_mask = m.geom_bodyid == self.object_body
        self.object_collision_mask = self.object_geom_mask & (m.geom_contype > 0)
        self.hand_actuators = np.array([_actuator_of(m, HAND_PREFIX + j) for j in desc.joints])
        self.body_T_site = np.eye(4)
        self.hand_prefix = HAND_PREFIX
        self.picture_groups = (VISUAL_GROUP,)  # the hand's visual meshes in pictures

    def park_hand(self) -> None:
        super().park_hand()
        self.data.ctrl[self.hand_actuators] = self.data.qpos[self.hand_joint_qpos_adr]


class FileHandTrial(GraspTrial):
    """The floating trial of :mod:`activegrasp.sim.trial` in a :class:`FileHandWorld` (its controls by joint)."""

    def _set_hand(self, world_T_body: np.ndarray, joints16: np.ndarray) -> None:
        super()._set_hand(world_T_body, joints16)
        self.world.data.ctrl[self.world.hand_actuators] = joints16
