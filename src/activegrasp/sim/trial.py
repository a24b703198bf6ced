"""The grasp trial: the robot as its own oracle (METHOD section 6).

A trial starts from a settled scene and a preshape (palm pose in the world + 16 joint angles):

1. **Feasibility.** The preshape, and the straight approach path that ends in it (``approach_distance``
   back along the palm normal), are checked for collision of the hand with table, floor and object.
   A collision makes the trial *infeasible*, like a failed motion plan: nothing is simulated.
2. **Preshape.** The hand is placed at the preshape (the checked approach is collision-free, so
   moving there cannot disturb the object).
3. **Close.** The closing joints (j1-j3 of index, middle, ring; j2, j3 of the thumb) move towards
   their upper limits at ``close_speed``. A joint stops when a link at or beyond it touches the object
   or the table (a fingertip that reaches the table pinches along it, it does not grind into it) or
   when it stalls; it then squeezes: its target is set ``squeeze_offset`` ahead of where it stopped,
   so the torque-limited (0.7 N m) actuator presses. Then ``squeeze_time`` to build the grip.
4. **Lift** the palm 0.15 m straight up (minimum-jerk profile, ``lift_time``), then **hold**.

**Success rule** (strict, explicit): at the end of the hold the object's centre of mass is at least
``success_lift`` (0.10 m) above where it was before the trial, *and* at least one hand link still
touches it, *and* the physics stayed stable. An object that stays put, is pushed up a little or is
thrown is never a success. Unstable physics (non-finite state, penetration beyond
``unstable_penetration``, solver blow-up) is reported as ``unstable``, a trial whose simulated time
would pass ``sim_time_budget`` is stopped there and reported as ``over_budget``: both are labelled
failure and named in ``TrialOutcome.fault`` (the executors add ``worker_died`` for a trial whose
process died).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np

from activegrasp.errors import InputError
from activegrasp.geometry.grasp import grasp_type
from activegrasp.geometry.transforms import invert_transform, matrix_to_quat_wxyz
from activegrasp.hand_spec import JOINT_NAMES
from activegrasp.sim.scene import SettledScene, SimWorld

CLOSING_JOINTS = ("ffj1", "ffj2", "ffj3", "mfj1", "mfj2", "mfj3", "rfj1", "rfj2", "rfj3", "thj2", "thj3")
HAND_LINKS = ("palm",) + tuple(f"{f}_{link}" for f in ("ff", "mf", "rf", "th") for link in ("base", "proximal", "medial", "distal"))
"""Bit i of ``TrialOutcome.contact_links`` is set when link ``HAND_LINKS[i]`` touches the object."""


HOLD_TESTS = ("static", "shake", "2g")
SHAKE_AMPLITUDE, SHAKE_HZ = 0.02, 2.0
EXTRA_TESTS = ("six_direction", "shake")
"""Second labels of the same trial, each from the state its hold ended in (``TrialConfig.extra_tests``):
``six_direction`` (DexGraspBench's test: gravity off, a force of the object's weight along +x, -x, +y, -y, +z, -z
in turn, ``push_time`` each; the grasp holds if the object's centre of mass moves less than ``push_limit`` under
every one) and ``shake`` (the palm oscillates ``SHAKE_AMPLITUDE`` at ``SHAKE_HZ`` sideways for ``hold_time``,
then the success rule). A grasp that fails the lift holds under neither."""
PUSH_DIRECTIONS = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
PUSH_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z")


@dataclass(frozen=True)
class TrialConfig:
    """Grasp-trial parameters. Lengths [m], times [s], speeds [rad/s]."""

    approach_distance: float = 0.10
    approach_checks: int = 6
    close_speed: float = 2.0
    thumb_close_speed: float = 2.5
    close_max_time: float = 1.0
    stall_speed: float = 0.05
    stall_time: float = 0.06
    squeeze_offset: float = 0.35
    squeeze_time: float = 0.2
    lift_height: float = 0.15
    lift_time: float = 0.6
    hold_time: float = 0.5
    success_lift: float = 0.10
    control_dt: float = 0.01
    unstable_penetration: float = 0.02
    collision_tolerance: float = 0.0005
    sim_time_budget: float = 4.0
    """Simulated seconds a trial may take (close, squeeze, lift and hold take at most 2.3 s with the
    defaults); a trial that would run past it is stopped and recorded as ``over_budget``."""
    hold_test: str = "static"
    """How the lifted object is held before the success test: ``static`` (the paper's), ``shake``
    (the palm oscillates 2 cm at 2 Hz sideways for the hold time) or ``2g`` (the object's weight is
    doubled by a downward force for the hold time). Stricter variants, for checking labels."""
    extra_tests: tuple[str, ...] = ()
    """Second labels of the lifted grasp (:data:`EXTRA_TESTS`), in ``TrialOutcome.extras``; the label is ours."""
    push_time: float = 1.0
    push_limit: float = 0.10

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            if k not in ("approach_checks", "hold_test", "extra_tests") and not (v >= 0):
                raise InputError(f"trial config {k} must be >= 0, got {v}")
        if self.success_lift > self.lift_height:
            raise InputError("success_lift cannot exceed lift_height")
        if not self.sim_time_budget > 0:
            raise InputError(f"trial config sim_time_budget must be > 0, got {self.sim_time_budget}")
        if self.hold_test not in HOLD_TESTS:
            raise InputError(f"trial config hold_test must be one of {', '.join(HOLD_TESTS)}, got {self.hold_test!r}")
        bad = [t for t in self.extra_tests if t not in EXTRA_TESTS]
        if bad or len(set(self.extra_tests)) != len(self.extra_tests):
            raise InputError(f"trial config extra_tests must be distinct names of {', '.join(EXTRA_TESTS)}, got "
                             f"{', '.join(self.extra_tests)}")


@dataclass
class TrialOutcome:
    """What one grasp trial did. ``label`` is the success label (bool)."""

    label: bool
    feasible: bool
    infeasible_reason: str = ""
    lift_height: float = 0.0  # object COM rise at the end [m]
    n_contacts: int = 0  # hand-object contacts at the end
    contact_links: int = 0  # bitmask over HAND_LINKS
    slip: float = 0.0  # object displacement in the palm frame between closed and end [m]
    max_penetration: float = 0.0  # deepest contact over the trial [m]
    table_clearance: float = 0.0  # lowest hand point above the table top when the hand has closed [m]
    sim_time: float = 0.0  # simulated [s]
    unstable: bool = False
    fault: str = ""  # "", or why the trial could not be judged: see FAULTS
    grasp_type: str = ""
    physics_time: float = 0.0  # wall [s] inside mj_step
    wall_time: float = 0.0  # wall [s] for the whole trial
    extras: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("extras")
        return d


FAULTS = ("unstable", "over_budget", "worker_died")
"""Why a trial was stopped or lost (``TrialOutcome.fault``): its physics became unstable, it would have
run past its simulated-time budget, or the process running it died. A faulted trial is never a success."""


MomentHook = Callable[[str, SimWorld], None]


class GraspTrial:
    """Runs grasp trials in one :class:`SimWorld`."""

    def __init__(self, world: SimWorld, config: TrialConfig | None = None) -> None:
        self.world = world
        self.config = config or TrialConfig()
        m = world.model
        prefix = getattr(world, "hand_prefix", "")  # a robot world's hand bodies and joints carry its prefix
        self._hand_act = getattr(world, "hand_actuators", np.arange(len(JOINT_NAMES)))  # the hand's 16 controls
        self._close_idx = np.array([JOINT_NAMES.index(j) for j in CLOSING_JOINTS])
        # for every closing joint, the hand bodies at or beyond it (a contact there stops the joint)
        self._joint_subtree: list[np.ndarray] = []
        body_parent = m.body_parentid
        for j in CLOSING_JOINTS:
            b0 = m.jnt_bodyid[m.joint(prefix + j).id]
            sub = [b for b in range(m.nbody) if _is_descendant(body_parent, b, b0)]
            self._joint_subtree.append(np.array(sub))
        self._link_body = np.array([m.body(prefix + n).id for n in HAND_LINKS])
        # (nbody, n_closing) True where a contact on that body stops that closing joint
        self._subtree_mask = np.zeros((m.nbody, len(CLOSING_JOINTS)), dtype=bool)
        for i, sub in enumerate(self._joint_subtree):
            self._subtree_mask[sub, i] = True
        self._thumb_mask = np.array([j.startswith("th") for j in CLOSING_JOINTS])
        self._no_touch = np.zeros(len(CLOSING_JOINTS), dtype=bool)
        self._env_geom_mask = np.zeros(m.ngeom, dtype=bool)
        self._env_geom_mask[[world.table_geom, world.floor_geom]] = True
        self._stop_geom_mask = world.object_geom_mask | self._env_geom_mask  # what a closing link stops on
        self._upper = world.hand_joint_range[:, 1]
        hand_geoms = np.flatnonzero(world.hand_geom_mask)
        self._box_geoms = hand_geoms[m.geom_type[hand_geoms] == mujoco.mjtGeom.mjGEOM_BOX]
        self._capsule_geoms = hand_geoms[m.geom_type[hand_geoms] == mujoco.mjtGeom.mjGEOM_CAPSULE]
        if len(self._box_geoms) + len(self._capsule_geoms) != len(hand_geoms):  # pragma: no cover - hand.py builds both only
            raise InputError("the hand's collision geoms must be boxes and capsules")

    # ------------------------------------------------------------------------------------------
    def _hand_contacts(self) -> tuple[np.ndarray, float, bool]:
        """(bodies of hand geoms touching the object, deepest penetration [m], hand hits table/floor)."""
        m, d = self.world.model, self.world.data
        n = d.ncon
        if n == 0:
            return np.zeros(0, dtype=int), 0.0, False
        g1 = d.contact.geom1[:n]
        g2 = d.contact.geom2[:n]
        dist = d.contact.dist[:n]
        hand = self.world.hand_geom_mask
        obj = self.world.object_geom_mask
        h1, h2 = hand[g1], hand[g2]
        ho = (h1 & obj[g2]) | (h2 & obj[g1])
        hand_geom = np.where(h1, g1, g2)[ho]
        env = self._env_geom_mask[g1] | self._env_geom_mask[g2]
        hand_env = ((h1 | h2) & env).any()
        return m.geom_bodyid[hand_geom], float(max(0.0, -dist.min())), bool(hand_env)

    def _touching(self) -> np.ndarray:
        """(n_closing,) True where a hand body at or beyond that closing joint touches the object or the
        table (the closing loop's per-tick test, mask lookups only)."""
        d, w = self.world.data, self.world
        n = d.ncon
        if n == 0:
            return self._no_touch
        con = d.contact
        g1, g2 = con.geom1[:n], con.geom2[:n]
        h1 = w.hand_geom_mask[g1]
        stop = self._stop_geom_mask
        ho = (h1 & stop[g2]) | (w.hand_geom_mask[g2] & stop[g1])
        if not ho.any():
            return self._no_touch
        bodies = self.world.model.geom_bodyid[np.where(h1, g1, g2)[ho]]
        return self._subtree_mask[bodies].any(axis=0)

    def table_clearance(self) -> float:
        """Height of the hand's lowest collision point above the table top [m] (negative: below it)."""
        m, d = self.world.model, self.world.data
        b, c = self._box_geoms, self._capsule_geoms
        zb = d.geom_xpos[b, 2] - np.einsum("ij,ij->i", np.abs(d.geom_xmat[b, 6:9]), m.geom_size[b])
        zc = d.geom_xpos[c, 2] - np.abs(d.geom_xmat[c, 8]) * m.geom_size[c, 1] - m.geom_size[c, 0]
        return float(min(zb.min(), zc.min()) - self.world.config.table_height)

    def _set_hand(self, world_T_body: np.ndarray, joints16: np.ndarray) -> None:
        w = self.world
        d = w.data
        a = w.palm_qpos_adr
        d.qpos[a : a + 3] = world_T_body[:3, 3]
        d.qpos[a + 3 : a + 7] = matrix_to_quat_wxyz(world_T_body[:3, :3])
        d.qpos[w.hand_joint_qpos_adr] = joints16
        d.qvel[w.palm_dof_adr : w.palm_dof_adr + 6] = 0.0
        d.qvel[w.hand_joint_dof_adr] = 0.0
        d.mocap_pos[w.mocap_id] = world_T_body[:3, 3]
        d.mocap_quat[w.mocap_id] = matrix_to_quat_wxyz(world_T_body[:3, :3])
        d.ctrl[:] = joints16

    def check_collision(self, world_T_palm: np.ndarray, joints16: np.ndarray, arm_seed: np.ndarray | None = None) -> str:
        """'' when the preshape and its approach path are collision-free, else the reason (``arm_seed``: a
        robot's, unused by the floating hand)."""
        w, cfg = self.world, self.config
        m, d = w.model, w.data
        world_T_body = world_T_palm @ invert_transform(w.body_T_site)
        approach = world_T_palm[:3, 0]
        offsets = np.linspace(cfg.approach_distance, 0.0, max(2, cfg.approach_checks))
        for k, off in enumerate(offsets[::-1]):  # the preshape itself first
            T = world_T_body.copy()
            T[:3, 3] -= off * approach
            self._set_hand(T, joints16)
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            n = d.ncon
            if n:
                hand = w.hand_geom_mask
                g1, g2 = d.contact.geom1[:n], d.contact.geom2[:n]
                hit = (hand[g1] | hand[g2]) & (d.contact.dist[:n] < -cfg.collision_tolerance)
                if hit.any():
                    other = np.where(hand[g1], g2, g1)[hit]
                    what = "object" if w.object_geom_mask[other].any() else "table"
                    return f"{'preshape' if k == 0 else 'approach'}_collides_with_{what}"
        return ""

    # ------------------------------------------------------------------------------------------
    def run(
        self,
        scene: SettledScene,
        world_T_palm: np.ndarray,
        joints16: np.ndarray,
        on_moment: MomentHook | None = None,
    ) -> TrialOutcome:
        """Run one trial from ``scene`` with the palm frame at ``world_T_palm`` (4, 4) and the hand at
        ``joints16`` (16,) [rad] (clipped to the joint limits)."""
        t_start = time.perf_counter()
        w, cfg = self.world, self.config
        m, d = w.model, w.data
        world_T_palm = np.asarray(world_T_palm, dtype=float)
        joints16 = np.asarray(joints16, dtype=float)
        if world_T_palm.shape != (4, 4) or joints16.shape != (16,):
            raise InputError(f"a preshape is a (4, 4) palm pose and 16 joints, got {world_T_palm.shape} and {joints16.shape}")
        if not (np.all(np.isfinite(world_T_palm)) and np.all(np.isfinite(joints16))):
            raise InputError("the preshape contains NaN or infinite values")
        joints16 = np.clip(joints16, w.hand_joint_range[:, 0], w.hand_joint_range[:, 1])
        gtype = grasp_type(world_T_palm)

        w.restore(scene)
        reason = self.check_collision(world_T_palm, joints16)
        if reason:
            if on_moment:  # show the colliding preshape
                w.restore(scene)
                self._set_hand(world_T_palm @ invert_transform(w.body_T_site), joints16)
                mujoco.mj_forward(m, d)
                on_moment("infeasible", w)
            w.restore(scene)
            extras = self._extra_labels(False, 0.0, None) if cfg.extra_tests else {}  # holds under none: said so
            return TrialOutcome(label=False, feasible=False, infeasible_reason=reason, grasp_type=gtype,
                                wall_time=time.perf_counter() - t_start, extras=extras)

        w.restore(scene)
        obj_z0 = float(d.xipos[w.object_body][2])
        approach_phys, approach_t = self._place(world_T_palm, joints16)
        if on_moment:
            on_moment("preshape", w)

        n_sub = max(1, int(round(cfg.control_dt / m.opt.timestep)))
        dt = n_sub * m.opt.timestep
        phys = approach_phys
        sim_t = approach_t
        max_pen = 0.0
        unstable = False
        over_budget = False
        budget = cfg.sim_time_budget + 0.5 * dt  # the last tick may end a rounding error past it

        badqacc = d.warning[mujoco.mjtWarning.mjWARN_BADQACC]  # reset by mj_resetData in restore

        def step(n_ticks: int = 1) -> None:
            nonlocal phys, sim_t, max_pen, unstable, over_budget
            if unstable or over_budget:
                return
            if sim_t + dt * n_ticks > budget:
                over_budget = True
                return
            t0 = time.perf_counter()
            mujoco.mj_step(m, d, n_sub * n_ticks)
            phys += time.perf_counter() - t0
            sim_t += dt * n_ticks
            n = d.ncon
            if n:
                pen = -d.contact.dist[:n].min()
                if pen > max_pen:
                    max_pen = float(pen)
            # MuJoCo's own check: a non-finite or huge acceleration resets the state and counts a BADQACC warning
            if max_pen > cfg.unstable_penetration or badqacc.number > 0:
                unstable = True

        # ---- close: move until contact or stall, then squeeze
        ci = self._close_idx
        q_idx = w.hand_joint_qpos_adr[ci]
        v_idx = w.hand_joint_dof_adr[ci]
        hand_act = self._hand_act
        target = d.ctrl[hand_act].copy()
        cur = target[ci].copy()
        moving = np.ones(len(ci), dtype=bool)
        stall_count = np.zeros(len(ci), dtype=int)
        speed = np.where(self._thumb_mask, cfg.thumb_close_speed, cfg.close_speed) * dt
        upper = self._upper[ci]
        stall_ticks = max(1, int(round(cfg.stall_time / dt)))
        t = 0.0
        while moving.any() and t < cfg.close_max_time and not (unstable or over_budget):
            cur = np.where(moving, np.minimum(cur + speed, upper), cur)
            target[ci] = cur
            d.ctrl[hand_act] = target
            step()
            t += dt
            touching = self._touching()
            q = d.qpos[q_idx]
            slow = np.abs(d.qvel[v_idx]) < cfg.stall_speed
            stall_count = np.where(slow & (cur - q > 0.1), stall_count + 1, 0)
            stop = moving & (touching | (stall_count >= stall_ticks) | ((cur >= upper) & slow))
            if stop.any():
                cur = np.where(stop, np.minimum(q + cfg.squeeze_offset, upper + cfg.squeeze_offset), cur)
                moving &= ~stop
        target[ci] = cur
        d.ctrl[hand_act] = np.clip(target, m.actuator_ctrlrange[hand_act, 0], m.actuator_ctrlrange[hand_act, 1])
        chunk = 5  # ticks per step call where nothing is commanded (squeeze, hold)
        for _ in range(max(1, int(round(cfg.squeeze_time / dt / chunk)))):
            step(chunk)
        clearance = self.table_clearance()
        if on_moment:
            on_moment("closed", w)
        palm_T_obj_closed = self._palm_T_object()

        # ---- lift, then hold
        n_lift = max(1, int(round(cfg.lift_time / dt)))
        s = np.arange(1, n_lift + 1) / n_lift
        rise_at = cfg.lift_height * (10 * s**3 - 15 * s**4 + 6 * s**5)  # minimum-jerk profile
        lift_to, sideways = self._lifter(rise_at)
        for k in range(n_lift):
            lift_to(k)
            step()
            if unstable or over_budget:
                break
        n_hold = int(round(cfg.hold_time / dt / chunk))
        if cfg.hold_test == "2g":  # the object's weight once more, straight down
            d.xfrc_applied[w.object_body, 2] = -float(m.body_subtreemass[w.object_body]) * abs(float(m.opt.gravity[2]))
        if cfg.hold_test == "shake":  # one command per control tick
            for k in range(n_hold * chunk):
                if unstable or over_budget:
                    break
                sideways(shake_offset(k, dt))
                step()
        else:
            for _ in range(n_hold):
                if unstable or over_budget:
                    break
                step(chunk)
        d.xfrc_applied[w.object_body] = 0.0
        if on_moment:
            on_moment("lifted", w)

        bodies, _, _ = self._hand_contacts()
        links = 0
        for b in np.unique(bodies):
            links |= 1 << int(np.flatnonzero(self._link_body == b)[0]) if b in self._link_body else 0
        fault = "unstable" if unstable else "over_budget" if over_budget else ""
        rise = float(d.xipos[w.object_body][2]) - obj_z0 if not unstable else 0.0
        slip = float(np.linalg.norm(self._palm_T_object()[:3, 3] - palm_T_obj_closed[:3, 3])) if not unstable else 0.0
        label = success_rule(cfg, rise, bodies.size > 0, fault)
        extras = self._extra_labels(label, obj_z0, sideways) if cfg.extra_tests else {}
        return TrialOutcome(
            label=bool(label),
            feasible=True,
            lift_height=rise,
            n_contacts=int(bodies.size),
            contact_links=int(links),
            slip=slip,
            max_penetration=max_pen,
            table_clearance=clearance,
            sim_time=sim_t,
            unstable=unstable,
            fault=fault,
            grasp_type=gtype,
            physics_time=phys + extras.pop("physics_time", 0.0),
            wall_time=time.perf_counter() - t_start,
            extras=extras,
        )

    def _extra_labels(self, held: bool, obj_z0: float, sideways) -> dict:
        """The second labels (``config.extra_tests``) of the lifted grasp, each run from the state the hold ended in
        (which the world is left in), ``push_moved``: the largest displacement of the six pushes [m] (NaN when
        not pushed) and ``push_failed``: the first push it did not hold ('' none); a grasp that did not hold the lift
        holds under none."""
        cfg, w = self.config, self.world
        m, d = w.model, w.data
        out: dict = {t: False for t in cfg.extra_tests}
        if "six_direction" in cfg.extra_tests:
            out["push_moved"], out["push_failed"] = float("nan"), ""
        if not held:
            return out
        kind = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(m, kind))
        mujoco.mj_getState(m, d, state, kind)
        n_sub = max(1, int(round(cfg.control_dt / m.opt.timestep)))
        t0 = time.perf_counter()
        for test in cfg.extra_tests:
            mujoco.mj_setState(m, d, state, kind)
            if test == "six_direction":
                out["push_moved"], out["push_failed"] = self._pushes(state, kind, n_sub)
                out["six_direction"] = not out["push_failed"]
            else:
                for k in range(int(round(cfg.hold_time / (n_sub * m.opt.timestep)))):
                    sideways(shake_offset(k, n_sub * m.opt.timestep))
                    mujoco.mj_step(m, d, n_sub)
                bodies, pen, _ = self._hand_contacts()
                ok = np.all(np.isfinite(d.qpos)) and pen <= cfg.unstable_penetration
                out["shake"] = bool(ok and success_rule(cfg, float(d.xipos[w.object_body][2]) - obj_z0, bodies.size > 0))
        mujoco.mj_setState(m, d, state, kind)
        out["physics_time"] = time.perf_counter() - t0
        return out

    def _pushes(self, state: np.ndarray, kind, n_sub: int) -> tuple[float, str]:
        """(the largest displacement [m], the push it did not hold or ''): gravity off, the object's weight along each
        direction of :data:`PUSH_DIRECTIONS` for ``push_time``, each from ``state``; stops at the first push that moves
        it ``push_limit``."""
        cfg, w = self.config, self.world
        m, d = w.model, w.data
        body = w.object_body
        weight = float(m.body_subtreemass[body]) * float(np.linalg.norm(m.opt.gravity))
        gravity = m.opt.gravity.copy()
        chunk = 5
        n = max(1, int(round(cfg.push_time / (chunk * n_sub * m.opt.timestep))))
        moved = 0.0
        try:
            m.opt.gravity[:] = 0.0
            for direction, name in zip(PUSH_DIRECTIONS, PUSH_NAMES, strict=True):
                mujoco.mj_setState(m, d, state, kind)
                p0 = d.xipos[body].copy()
                d.xfrc_applied[body, :3] = weight * direction
                for _ in range(n):
                    mujoco.mj_step(m, d, chunk * n_sub)
                    x = float(np.linalg.norm(d.xipos[body] - p0))
                    if not np.isfinite(x) or x >= cfg.push_limit:
                        return max(moved, x if np.isfinite(x) else float("inf")), name
                    moved = max(moved, x)
        finally:
            m.opt.gravity[:] = gravity
            d.xfrc_applied[body] = 0.0
        return moved, ""

    def _place(self, world_T_palm: np.ndarray, joints16: np.ndarray) -> tuple[float, float]:
        """Put the hand at the preshape (its approach was checked free); returns the physics wall time and the
        simulated time it took (none here: the floating hand is placed)."""
        self._set_hand(world_T_palm @ invert_transform(self.world.body_T_site), joints16)
        mujoco.mj_forward(self.world.model, self.world.data)
        return 0.0, 0.0

    def _lifter(self, rise: np.ndarray):
        """(lift_to(k): the wrist commanded ``rise[k]`` above where it closed, sideways(dx): and ``dx`` along x):
        the floating hand's mocap target."""
        d, w = self.world.data, self.world
        mocap = d.mocap_pos[w.mocap_id]
        z0 = mocap.copy()

        def lift_to(k: int) -> None:
            mocap[2] = z0[2] + rise[k]

        def sideways(dx: float) -> None:
            mocap[0] = z0[0] + dx

        return lift_to, sideways

    def _palm_T_object(self) -> np.ndarray:
        w, d = self.world, self.world.data
        world_T_palm = np.eye(4)
        world_T_palm[:3, :3] = d.site_xmat[w.palm_site].reshape(3, 3)
        world_T_palm[:3, 3] = d.site_xpos[w.palm_site]
        return invert_transform(world_T_palm) @ w.object_pose()


def shake_offset(k: int, dt: float) -> float:
    """The shake's sideways palm offset [m] at control tick ``k`` (of ``dt`` s)."""
    return SHAKE_AMPLITUDE * np.sin(2 * np.pi * SHAKE_HZ * (k + 1) * dt)


def success_rule(config: TrialConfig, rise: float, touching: bool, fault: str = "") -> bool:
    """The label: the object's centre of mass rose at least ``config.success_lift`` [m], a hand link
    still touches it and the trial was not faulted."""
    return not fault and rise >= config.success_lift and bool(touching)


def _is_descendant(parent: np.ndarray, b: int, ancestor: int) -> bool:
    while b != 0:
        if b == ancestor:
            return True
        b = int(parent[b])
    return ancestor == 0
