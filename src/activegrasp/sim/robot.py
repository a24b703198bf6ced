"""The paper's robot from real models: MuJoCo Menagerie's Allegro hand on the flange of its KUKA LBR iiwa 14 (the
paper's LBR4 has no permissively licensed model; the iiwa 14 is its successor with the same 7R layout), the arm's
base beside the table on the robot's side. Forward kinematics of the palm and inverse kinematics of the arm by
``mink`` (differential IK on MuJoCo: a frame task on the palm, a posture task, joint limits)."""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field

import numpy as np

from activegrasp.errors import InputError
from activegrasp.sim.hand_description import ALLEGRO, HandDescription
from activegrasp.sim.robot_models import load_spec, model_file

HAND_PREFIX = "hand/"
FLIP_ELBOW = np.array([1.0, -1.0, 1.0, 1.0, 1.0, 1.0, 1.0])  # joint 2 mirrored: the same palm height, the elbow over


@dataclass(frozen=True)
class ArmDescription:
    name: str
    menagerie: str
    file: str
    flange_site: str
    joints: tuple[str, ...]
    nominal: tuple[float, ...]
    """A configuration clear of the table that IK starts from and the posture task pulls towards: the arm
    leaning over the table, elbow up, the palm facing down."""
    armature: float = 0.1
    """[kg m^2] each joint's reflected rotor inertia, which the file leaves out: with none, its stiff servos (kp 2000)
    on the wrist's small inertia ring at the 2 ms step and shake grasps loose (9 of 107 executed heuristic grasps
    held, 19 at 0.05-1.0 kg m^2, 21 on the floating wrist: benchmarks/results/arm_vs_floating.json). A harmonic-drive
    joint of this size reflects about 0.1-1 kg m^2."""


IIWA14 = ArmDescription(
    name="iiwa14", menagerie="kuka_iiwa_14", file="iiwa14.xml", flange_site="attachment_site",
    joints=tuple(f"joint{k}" for k in range(1, 8)),
    nominal=(-np.pi / 2, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0),
)
"""The KUKA LBR iiwa 14 R820 as Menagerie models it (BSD-3-Clause, Drake / MIT CSAIL)."""


@dataclass(frozen=True)
class RobotSpec:
    """A robot: an arm, a hand on its flange, and where the arm's base stands (world frame, z up; the table top is
    at the scene's table height, the camera on the table's -x side)."""

    name: str
    arm: ArmDescription
    hand: HandDescription
    base_pos: tuple[float, float, float] = (0.0, 0.62, 0.7)  # 0.1 m above the table top: benchmarks/results/robot_base_scan.json
    base_yaw: float = -np.pi / 2  # the arm's x axis towards the table (-y)


ROBOTS = {"allegro-iiwa14": RobotSpec("allegro-iiwa14", IIWA14, ALLEGRO)}
"""``--robot NAME``: the robots there are."""


def robot_spec(name: str = "allegro-iiwa14", robots_dir: str | os.PathLike | None = None, download: bool = True):
    """The robot's ``mujoco.MjSpec``: the arm file with the hand file attached at its flange site (the hand's wrist
    on the flange, its fingers along the flange's axis), the hand's contact options (elliptic cones, impratio 10),
    the base placed. Bad or missing files are one-line errors."""
    if name not in ROBOTS:
        raise InputError(f"--robot {name!r} is not a robot here; the robots: {', '.join(ROBOTS)}")
    r = ROBOTS[name]
    arm_path = model_file(r.arm.menagerie, r.arm.file, robots_dir, download)
    hand_path = model_file(r.hand.menagerie, r.hand.file, robots_dir, download)
    arm, hand = load_spec(arm_path), load_spec(hand_path)
    r.hand.check(hand, hand_path)
    missing = [j for j in r.arm.joints if j not in {x.name for x in arm.joints}]
    if missing:
        raise InputError(f"{arm_path} has no joint {missing[0]!r}, which the {r.arm.name} arm description names")
    for j in r.arm.joints:
        arm.joint(j).armature = r.arm.armature
    site = next((s for s in arm.sites if s.name == r.arm.flange_site), None)
    if site is None:
        raise InputError(f"{arm_path} has no site {r.arm.flange_site!r} on its flange to attach the hand to; give "
                         f"Menagerie's {r.arm.menagerie}/{r.arm.file}")
    hand.body(r.hand.palm_body).quat = [1.0, 0.0, 0.0, 0.0]  # the file's own mounting turns the fingers sideways
    hand.body(r.hand.palm_body).pos = [0.0, 0.0, r.hand.wrist_offset]  # the wrist on the flange, not the palm inside it
    hand.body(r.hand.palm_body).add_site(name="palm", size=[0.005, 0, 0])
    _actuate(hand, r.hand)
    # the hand's contact options on the arm's spec before the attach, which would keep the arm's (and log a conflict)
    arm.option.cone, arm.option.impratio = hand.option.cone, hand.option.impratio
    arm.attach(hand, prefix=HAND_PREFIX, site=site)
    base = arm.body("base")
    base.pos = list(r.base_pos)
    base.quat = [np.cos(r.base_yaw / 2), 0.0, 0.0, np.sin(r.base_yaw / 2)]
    return arm


def _actuate(hand, desc: HandDescription) -> None:
    """The description's actuation and contact stiffness on the hand's spec (see :class:`HandDescription`)."""
    import mujoco

    for a in hand.actuators:
        a.gainprm[0], a.biasprm[1] = desc.kp, -desc.kp
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-desc.torque_limit, desc.torque_limit]
    for j in hand.joints:
        j.damping = [desc.damping, 0.0, 0.0]  # (MjSpec keeps a 3-vector per joint; a hinge reads the first)
        j.armature = desc.armature
    for g in hand.geoms:
        if g.contype or g.conaffinity:
            g.solref = list(desc.solref)
            g.condim = desc.condim
            g.contype, g.conaffinity = 2, 1  # the hand's links touch the world, not each other (as the built-in hand)


@functools.lru_cache(maxsize=4)
def shared_kinematics(name: str = "allegro-iiwa14", robots_dir: str | None = None, download: bool = True) -> RobotKinematics:
    """One :class:`RobotKinematics` per robot and process, for every world and planner of it: its model does not
    depend on the object, and a copy per object's world (16 MB of meshes each) filled a worker's memory."""
    return RobotKinematics(name, robots_dir, download)


@dataclass
class IKResult:
    q: np.ndarray  # the arm's joints
    converged: bool
    position_error: float  # [m]
    rotation_error: float  # [rad]
    iterations: int


@dataclass
class RobotKinematics:
    """The robot's model for kinematics: palm and fingertip poses at joint vectors, and the arm's IK."""

    name: str = "allegro-iiwa14"
    robots_dir: str | None = None
    download: bool = True
    model: object = field(init=False)

    def __post_init__(self) -> None:
        import mujoco

        spec = robot_spec(self.name, self.robots_dir, self.download)  # (an unknown name is refused here)
        self.robot = ROBOTS[self.name]
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.arm_qpos = np.array([m.joint(j).qposadr[0] for j in self.robot.arm.joints])
        self.hand_qpos = np.array([m.joint(HAND_PREFIX + j).qposadr[0] for j in self.robot.hand.joints])
        self.palm_site = m.site(HAND_PREFIX + "palm").id
        self.tip_bodies = [m.body(HAND_PREFIX + b).id for b in self.robot.hand.fingertip_bodies]
        lo, hi = m.jnt_range[[m.joint(j).id for j in self.robot.arm.joints]].T
        self.arm_lower, self.arm_upper = lo.copy(), hi.copy()
        self.nominal = np.array(self.robot.arm.nominal)
        self.arm_dof = np.array([m.jnt_dofadr[m.joint(j).id] for j in self.robot.arm.joints])
        self._jp, self._jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        self._mink = None  # mink's configuration, tasks and limits, made at the first mink_ik

    def set(self, q_arm: np.ndarray, q_hand: np.ndarray | None = None) -> None:
        import mujoco

        self.data.qpos[:] = 0.0
        self.data.qpos[self.arm_qpos] = q_arm
        if q_hand is not None:
            self.data.qpos[self.hand_qpos] = q_hand
        mujoco.mj_kinematics(self.model, self.data)

    def palm_pose(self, q_arm: np.ndarray) -> np.ndarray:
        """(4, 4) world pose of the palm (grasp) frame at the arm's joints."""
        self.set(q_arm)
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[self.palm_site].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[self.palm_site]
        return T

    def palm_jacobian(self, q_arm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The palm's world position (3,), rotation (3, 3) and its site's (3, 7) position and rotation Jacobians in
        the arm's joints at ``q_arm`` (the hand's joints at 0: they do not move the palm)."""
        import mujoco

        m, d = self.model, self.data
        d.qpos[:] = 0.0
        d.qpos[self.arm_qpos] = q_arm
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, self._jp, self._jr, self.palm_site)
        s = self.palm_site
        return (d.site_xpos[s].copy(), d.site_xmat[s].reshape(3, 3).copy(), self._jp[:, self.arm_dof].copy(),
                self._jr[:, self.arm_dof].copy())

    def dls(self, world_T_palm: np.ndarray, q_start: np.ndarray | None = None, max_iters: int = 60,
            pos_tol: float = 1e-4, rot_tol: float = 1e-3, damping: float = 1e-3) -> IKResult:
        """Damped least squares on MuJoCo's site Jacobian, each step clipped to the joint limits: about 40 us an
        iteration against mink's 0.5 ms (a QP in Python each), and the same answer where no limit binds; :meth:`ik`
        takes mink's where it does not converge."""
        import mujoco

        m, d, s = self.model, self.data, self.palm_site
        q = (self.nominal if q_start is None else np.asarray(q_start, dtype=float)).copy()
        T = np.asarray(world_T_palm, dtype=float)
        target, R_target = T[:3, 3], T[:3, :3]
        J, err, reg = np.empty((6, len(q))), np.full(6, np.inf), damping * np.eye(6)
        d.qpos[:] = 0.0
        used = 0
        for used in range(1, max_iters + 1):  # noqa: B007 - the count is the result's
            d.qpos[self.arm_qpos] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, self._jp, self._jr, s)
            err[:3] = target - d.site_xpos[s]
            err[3:] = rotation_error(R_target, d.site_xmat[s].reshape(3, 3))
            if err[:3] @ err[:3] < pos_tol * pos_tol and err[3:] @ err[3:] < rot_tol * rot_tol:
                break
            J[:3], J[3:] = self._jp[:, self.arm_dof], self._jr[:, self.arm_dof]
            q = np.minimum(np.maximum(q + J.T @ np.linalg.solve(J @ J.T + reg, err), self.arm_lower), self.arm_upper)
        pe, re = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
        return IKResult(q, pe < pos_tol and re < rot_tol, pe, re, used)

    def solve(self, world_T_palm: np.ndarray, q_start: np.ndarray | None = None, restarts: int = 8,
              mink_starts: int = 2) -> IKResult:
        """IK from ``q_start`` where given, then from the nominal pose, then from the nominal pose with the elbow the
        other way, then from ``restarts`` starts drawn in the joint limits (a fixed seed: the answer depends on the
        pose and ``q_start`` alone). Differential IK finds the solution its start leads to; a palm turned back
        towards the robot needs the arm in another branch. :meth:`dls` runs from every start first (2.5 ms each);
        ``mink`` (30 ms each) only from the first ``mink_starts`` of them, where no DLS converged: a pose out of
        reach then costs about 30 ms, not 90 (``benchmarks/robot_reach.py --mink-starts`` measures that and the reach).
        The first that converges, else the closest."""
        starts = ([] if q_start is None else [np.asarray(q_start, float)]) + [self.nominal, self.nominal * FLIP_ELBOW]
        rng = np.random.default_rng(0)
        starts += [rng.uniform(self.arm_lower, self.arm_upper) for _ in range(restarts)]
        best = None
        for k in range(len(starts) + min(mink_starts, len(starts))):
            r = self.dls(world_T_palm, starts[k]) if k < len(starts) else self.mink_ik(world_T_palm, starts[k - len(starts)])
            if r.converged:
                return r
            if best is None or r.position_error + 0.1 * r.rotation_error < best.position_error + 0.1 * best.rotation_error:
                best = r
        return best

    def ik(self, world_T_palm: np.ndarray, q_start: np.ndarray | None = None, max_iters: int = 60,
           pos_tol: float = 1e-4, rot_tol: float = 1e-3) -> IKResult:
        """Arm joints that put the palm at ``world_T_palm``, within the joint limits, from ``q_start`` (default the
        nominal pose): :meth:`dls` first, then, where it does not converge, ``mink``'s differential IK (frame task on
        the palm site, a light posture task towards the start, configuration limits, solver daqp)."""
        fast = self.dls(world_T_palm, q_start, max_iters, pos_tol, rot_tol)
        if fast.converged:
            return fast
        return self.mink_ik(world_T_palm, q_start, max_iters, pos_tol, rot_tol)

    def mink_ik(self, world_T_palm: np.ndarray, q_start: np.ndarray | None = None, max_iters: int = 60,
                pos_tol: float = 1e-4, rot_tol: float = 1e-3) -> IKResult:
        """``mink``'s differential IK alone (see :meth:`ik`)."""
        import mink

        if self._mink is None:  # made once: a configuration's MjData and the limits' matrices are a third of a solve
            self._mink = (mink.Configuration(self.model),
                          mink.FrameTask(HAND_PREFIX + "palm", "site", position_cost=1.0, orientation_cost=0.5),
                          mink.PostureTask(self.model, cost=1e-3), [mink.ConfigurationLimit(self.model)])
        cfg, task, posture, limits = self._mink
        q0 = np.zeros(self.model.nq)
        q0[self.arm_qpos] = self.nominal if q_start is None else q_start
        cfg.update(q0)
        task.set_target(mink.SE3.from_matrix(np.asarray(world_T_palm, dtype=float)))
        posture.set_target(q0)
        dt = 0.05
        err, used = np.full(6, np.inf), 0
        for used in range(1, max_iters + 1):  # noqa: B007 - the count is the result's
            v = mink.solve_ik(cfg, [task, posture], dt, "daqp", damping=1e-3, limits=limits)
            cfg.integrate_inplace(v, dt)
            err = task.compute_error(cfg)
            if np.linalg.norm(err[:3]) < pos_tol and np.linalg.norm(err[3:]) < rot_tol:
                break
        q = cfg.q[self.arm_qpos].copy()
        pe, re = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
        return IKResult(q, pe < pos_tol and re < rot_tol, pe, re, used)


def rotation_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The world-frame rotation vector that turns ``R`` into ``R_target`` (the log map in closed form: the angle from
    its sine and cosine, stable near 0; near a half turn the axis from the symmetric part)."""
    E = R_target @ R.T
    w = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
    sin, cos = float(np.sqrt(w @ w)), 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
    angle = float(np.arctan2(sin, cos))
    if sin < 1e-6 and cos < 0.0:  # a half turn: E + I = 2 a a^T, its largest column along the axis a
        k = int(np.argmax(np.diag(E)))
        v = E[:, k].copy()
        v[k] += 1.0
        return angle * v / np.linalg.norm(v)
    return w if sin < 1e-12 else w * (angle / sin)
