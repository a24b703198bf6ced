"""The table-top world: table, one object, the free-floating hand; placement and settling.

World frame: z up, the table top is the plane z = ``table_height``; the depth camera stands on the
-x side of the table looking at its centre, the (virtual) robot stands on the +y side.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field

import mujoco
import numpy as np
import trimesh

from activegrasp.errors import InputError, SimulationError
from activegrasp.geometry.transforms import matrix_to_quat_wxyz, rot_z
from activegrasp.hand_spec import JOINT_NAMES
from activegrasp.rng import Seed, make_rng
from activegrasp.sim.hand import (
    hand_actuator_xml,
    hand_body_xml,
    hand_contact_xml,
    hand_default_xml,
    hand_mocap_xml,
)
from activegrasp.sim.objects import ObjectSpec

TABLE_GROUP = 0
OBJECT_SEEN_GROUP = 1  # what the camera sees: the object's true surface
OBJECT_COLLISION_GROUP = 3  # convex collision pieces of mesh objects (invisible to the camera)
PARK_HEIGHT = 1.0  # [m] above the table, where the hand waits while the scene settles


@dataclass(frozen=True)
class SceneConfig:
    """Physical scene parameters. Lengths [m], times [s]."""

    table_height: float = 0.6
    table_half_size: tuple[float, float] = (0.5, 0.5)
    table_center_xy: tuple[float, float] = (0.0, 0.0)
    """Centre of the table top. Placement, camera and robot stay in world coordinates; only the proxy
    world of a real cloud moves the table (under the seen object)."""
    workspace_half_size: tuple[float, float] = (0.12, 0.12)
    """Objects are placed uniformly in this box around the table centre, at a uniform yaw."""
    timestep: float = 0.002
    settle_max_time: float = 2.0
    settle_speed_tol: float = 0.005  # [m/s] and [rad/s] (scaled by 0.05 m)
    impratio: float = 5.0
    robot_base_xy: tuple[float, float] = (0.0, 0.8)
    """Where the robot stands (the heuristic planner drops the side face farthest from it)."""

    def __post_init__(self) -> None:
        if self.timestep <= 0 or self.timestep > 0.01:
            raise InputError(f"timestep must be in (0, 0.01] s, got {self.timestep}")
        if any(w < 0 for w in self.workspace_half_size):
            raise InputError("workspace_half_size must be non-negative")


def _stl_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    buf = io.BytesIO()
    trimesh.Trimesh(vertices, faces, process=False).export(buf, file_type="stl")
    return buf.getvalue()


def _v(x) -> str:
    return " ".join(f"{float(a):.9g}" for a in x)


def object_inertial(obj: ObjectSpec) -> tuple[np.ndarray, np.ndarray]:
    """(COM (3,), full inertia [ixx, iyy, izz, ixy, ixz, iyz]) of ``obj`` at its mass, canonical frame."""
    surf = obj.surface
    if surf is not None and surf.is_watertight and surf.volume > 1e-9:
        m = surf
    else:
        m = trimesh.util.concatenate(list(obj.part_meshes))
    vol = abs(float(m.volume))
    if vol < 1e-12:
        raise InputError(f"object {obj.name!r} has no volume")
    props = m.mass_properties
    inertia_tensor = np.asarray(props["inertia"]) * (obj.mass / props["mass"]) * np.sign(props["mass"])
    com = np.asarray(props["center_mass"])
    i = inertia_tensor
    return com, np.array([i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


def build_scene_xml(obj: ObjectSpec, config: SceneConfig, with_hand: bool = True) -> tuple[str, dict[str, bytes]]:
    """MJCF of table + ``obj`` + hand (the free-floating one; ``with_hand=False``: none, for a robot attached
    to it), and the mesh assets it references.

    Contact friction: MuJoCo takes the coefficients of the geom with the higher ``priority`` (the
    element-wise maximum between equals). Object and table have priority 1, the hand 0, so a
    hand-object contact has the object's own sliding friction (``ObjectSpec.friction``, 0.5-1.0;
    torsional 0.02, rolling 1e-4), a hand-table contact the table's, and object-table contacts the
    larger of the two, as before.
    """
    assets: dict[str, bytes] = {}
    mesh_xml = []
    geoms = []
    seen_by_parts = obj.surface is None
    part_group = OBJECT_SEEN_GROUP if seen_by_parts else OBJECT_COLLISION_GROUP
    for i, p in enumerate(obj.parts):
        if p.kind == "mesh":
            fname = f"part_{i}.stl"
            assets[fname] = _stl_bytes(p.vertices, p.faces)
            mesh_xml.append(f'<mesh name="part_{i}" file="{fname}" inertia="shell"/>')
            geoms.append(f'<geom name="object_part_{i}" class="object" group="{part_group}" type="mesh" mesh="part_{i}"/>')
        else:
            geoms.append(
                f'<geom name="object_part_{i}" class="object" group="{part_group}" type="{p.kind}" '
                f'pos="{_v(p.pos)}" quat="{_v(p.quat)}" size="{_v(p.size)}"/>'
            )
    if not seen_by_parts:
        s = obj.surface
        assets["surface.stl"] = _stl_bytes(np.asarray(s.vertices), np.asarray(s.faces))
        mesh_xml.append('<mesh name="surface" file="surface.stl" inertia="shell"/>')
        geoms.append(
            f'<geom name="object_surface" type="mesh" mesh="surface" group="{OBJECT_SEEN_GROUP}" contype="0" '
            'conaffinity="0" mass="0" rgba="0.85 0.55 0.25 1"/>'
        )
    com, inertia = object_inertial(obj)
    mocap_body, weld = hand_mocap_xml() if with_hand else ("", "")
    hand = {"default": hand_default_xml(), "body": hand_body_xml(), "contact": hand_contact_xml(),
            "actuator": hand_actuator_xml()} if with_hand else dict.fromkeys(("default", "body", "contact", "actuator"), "")
    tz = config.table_height
    hx, hy = config.table_half_size
    cx, cy = config.table_center_xy
    xml = f"""
<mujoco model="activegrasp_scene">
  <compiler angle="radian" autolimits="true" balanceinertia="true"/>
  <option timestep="{config.timestep}" integrator="implicitfast" cone="elliptic" impratio="{config.impratio}"
          iterations="30" ls_iterations="10"/>
  <size memory="20M"/>
  <visual><global offwidth="1280" offheight="960"/><quality shadowsize="2048"/></visual>
  <default>
    {hand['default']}
    <default class="object">
      <geom contype="1" conaffinity="1" condim="4" priority="1" friction="{obj.friction} 0.02 0.0001" solref="0.004 1"
            rgba="0.85 0.55 0.25 1" density="0"/>
    </default>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.8 0.8 0.8" rgb2="0.7 0.7 0.7" width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="8 8" reflectance="0.05"/>
    {"".join(mesh_xml)}
  </asset>
  <worldbody>
    <light pos="0 -0.5 {tz + 1.5}" dir="0 0.3 -1" directional="true" diffuse="0.8 0.8 0.8"/>
    <light pos="-1 0 {tz + 1.0}" dir="1 0 -0.6" directional="true" diffuse="0.3 0.3 0.3"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="{cx} {cy} {tz - 0.6}" group="{TABLE_GROUP}" rgba="0.4 0.4 0.45 1"/>
    <geom name="table" type="box" pos="{cx} {cy} {tz - 0.025}" size="{hx} {hy} 0.025" group="{TABLE_GROUP}"
          material="table" condim="6" priority="1" friction="0.6 0.005 0.0005"/>
    <body name="object" pos="0 0 {tz}">
      <freejoint name="object_free"/>
      <inertial pos="{_v(com)}" mass="{obj.mass}" fullinertia="{_v(inertia)}"/>
      {"".join(geoms)}
    </body>
    {mocap_body}
    {hand['body']}
  </worldbody>
  <contact>{hand['contact']}</contact>
  <equality>{weld}</equality>
  <actuator>{hand['actuator']}</actuator>
</mujoco>
"""
    return xml, assets


@dataclass
class SettledScene:
    """A scene after placement and settling: the physics state to start every trial from."""

    object_name: str
    seed: int
    qpos: np.ndarray
    qvel: np.ndarray
    world_T_object: np.ndarray  # (4, 4) pose of the object's canonical frame after settling
    placed_xy_yaw: np.ndarray  # (3,) where it was placed: x, y [m], yaw [rad]
    settle_time: float  # simulated [s]
    settled: bool
    extras: dict = field(default_factory=dict)


class SimWorld:
    """One compiled MuJoCo model (table + object + hand) reused for every scene of that object."""

    def __init__(self, obj: ObjectSpec, config: SceneConfig | None = None) -> None:
        self.obj = obj
        self.config = config or SceneConfig()
        xml, assets = build_scene_xml(obj, self.config)
        try:
            self.model = mujoco.MjModel.from_xml_string(xml, assets)
        except ValueError as exc:  # MuJoCo compile errors
            raise SimulationError(f"cannot build the scene for {obj.name!r}: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.object_body = m.body("object").id
        self.palm_body = m.body("palm").id
        self.mocap_id = int(m.body_mocapid[m.body("palm_target").id])
        self.palm_site = m.site("palm").id
        self.table_geom = m.geom("table").id
        self.floor_geom = m.geom("floor").id
        self.object_qpos_adr = int(m.jnt_qposadr[m.joint("object_free").id])
        self.object_dof_adr = int(m.jnt_dofadr[m.joint("object_free").id])
        self.palm_qpos_adr = int(m.jnt_qposadr[m.joint("palm_free").id])
        self.palm_dof_adr = int(m.jnt_dofadr[m.joint("palm_free").id])
        hand_joint_ids = np.array([m.joint(j).id for j in JOINT_NAMES])
        self.hand_joint_qpos_adr = m.jnt_qposadr[hand_joint_ids].copy()
        self.hand_joint_dof_adr = m.jnt_dofadr[hand_joint_ids].copy()
        self.hand_joint_range = m.jnt_range[hand_joint_ids].copy()
        body_root = m.body_rootid
        self.hand_geom_mask = body_root[m.geom_bodyid] == self.palm_body
        self.object_geom_mask = m.geom_bodyid == self.object_body
        self.object_collision_mask = self.object_geom_mask & (m.geom_contype > 0)
        # palm site offset in the palm body frame, for placing the body from a palm-site pose
        self.body_T_site = np.eye(4)
        self.body_T_site[:3, 3] = m.site_pos[self.palm_site]

    # ----------------------------------------------------------------------------------------
    def park_hand(self) -> None:
        """Put the hand (and its mocap target) high above the table, fingers open at zero."""
        d = self.data
        pos = np.array([0.0, 0.0, self.config.table_height + PARK_HEIGHT])
        d.qpos[self.palm_qpos_adr : self.palm_qpos_adr + 3] = pos
        d.qpos[self.palm_qpos_adr + 3 : self.palm_qpos_adr + 7] = (1, 0, 0, 0)
        d.mocap_pos[self.mocap_id] = pos
        d.mocap_quat[self.mocap_id] = (1, 0, 0, 0)
        d.qpos[self.hand_joint_qpos_adr] = np.clip(0.0, self.hand_joint_range[:, 0], self.hand_joint_range[:, 1])
        d.ctrl[:] = d.qpos[self.hand_joint_qpos_adr]

    def object_pose(self) -> np.ndarray:
        """(4, 4) world_T_object of the object's canonical frame now."""
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[self.object_body].reshape(3, 3)
        T[:3, 3] = self.data.xpos[self.object_body]
        return T

    def settle(self, seed: Seed, xy_yaw: np.ndarray | None = None) -> SettledScene:
        """Place the object upright at a random (x, y, yaw) from ``seed`` (or the given one) and
        simulate until it rests. The same seed gives the same state, bit for bit."""
        rng = make_rng(seed)
        cfg = self.config
        m, d = self.model, self.data
        if xy_yaw is None:
            wx, wy = cfg.workspace_half_size
            xy_yaw = np.array([rng.uniform(-wx, wx), rng.uniform(-wy, wy), rng.uniform(0, 2 * np.pi)])
        mujoco.mj_resetData(m, d)
        self.park_hand()
        a = self.object_qpos_adr
        d.qpos[a : a + 3] = (xy_yaw[0], xy_yaw[1], cfg.table_height + 0.0005 - self.obj.collision_bottom)
        d.qpos[a + 3 : a + 7] = matrix_to_quat_wxyz(rot_z(xy_yaw[2]))
        mujoco.mj_forward(m, d)
        steps_per_check = max(1, int(round(0.02 / cfg.timestep)))
        quiet = 0
        t = 0.0
        settled = False
        while t < cfg.settle_max_time:
            mujoco.mj_step(m, d, steps_per_check)
            t += steps_per_check * cfg.timestep
            v = d.qvel[self.object_dof_adr : self.object_dof_adr + 6]
            speed = max(np.linalg.norm(v[:3]), 0.05 * np.linalg.norm(v[3:]))
            if not np.all(np.isfinite(d.qpos)):
                raise SimulationError(f"object {self.obj.name!r} blew up while settling")
            quiet = quiet + 1 if speed < cfg.settle_speed_tol else 0
            if quiet >= 5 and t > 0.1:
                settled = True
                break
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        return SettledScene(
            object_name=self.obj.name,
            seed=int(seed) if isinstance(seed, (int, np.integer)) else -1,
            qpos=d.qpos.copy(),
            qvel=d.qvel.copy(),
            world_T_object=self.object_pose(),
            placed_xy_yaw=np.asarray(xy_yaw, dtype=float),
            settle_time=t,
            settled=settled,
        )

    def place(self, world_T_object: np.ndarray) -> SettledScene:
        """Put the object at a given pose without simulating (e.g. a proxy built from a real cloud)."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.park_hand()
        a = self.object_qpos_adr
        d.qpos[a : a + 3] = world_T_object[:3, 3]
        d.qpos[a + 3 : a + 7] = matrix_to_quat_wxyz(world_T_object[:3, :3])
        mujoco.mj_forward(m, d)
        return SettledScene(self.obj.name, -1, d.qpos.copy(), d.qvel.copy(), self.object_pose(),
                            np.zeros(3), 0.0, True)

    def restore(self, scene: SettledScene) -> None:
        """Reset the physics to the settled state (hand parked)."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = scene.qpos
        d.qvel[:] = scene.qvel
        self.park_hand()
        mujoco.mj_forward(m, d)
