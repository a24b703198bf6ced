"""The grasp trial on the paper's robot (:class:`~activegrasp.sim.robot_scene.RobotWorld`): the trial of
:mod:`activegrasp.sim.trial` with the arm doing what the floating wrist did. Feasibility is an arm path: a
collision-free arm configuration at every point of the approach and at the preshape (:func:`plan_arm`), else the
grasp is *unreachable* or *collides*, with its reason, never a success. The arm then moves along the approach under
its position control (gravity compensated), the hand closes as on the floating wrist, and the arm lifts the palm
0.15 m straight up (its joints from IK at the lift's heights, interpolated) and holds; the success rule is the same."""

from __future__ import annotations

import time

import mujoco
import numpy as np

from activegrasp.sim.robot_scene import ArmPlan, RobotWorld, _robot_hits, plan_arm
from activegrasp.sim.trial import SHAKE_AMPLITUDE, GraspTrial, TrialConfig, TrialOutcome

APPROACH_TIME = 0.5  # [s] along the approach's 10 cm, then the arm settles
APPROACH_SETTLE = 0.1
LIFT_KNOTS = 6  # IK solves along the lift; the joints between them interpolated
PLANS_KEPT = 64  # arm plans remembered per trial (a scene's checked grasps, run after their checks)


class ArmTrial(GraspTrial):
    """Runs grasp trials on the robot in one :class:`RobotWorld`."""

    def __init__(self, world: RobotWorld, config: TrialConfig | None = None) -> None:
        super().__init__(world, config or TrialConfig())
        self.plan: ArmPlan | None = None
        self._plans: dict[tuple, ArmPlan] = {}

    def check_collision(self, world_T_palm: np.ndarray, joints16: np.ndarray, arm_seed: np.ndarray | None = None) -> str:
        """'' when the arm has a collision-free path along the approach to the preshape, else the reason.
        ``arm_seed``: the arm's joints the grasp was planned at (a plan in the robot's joints), the first IK start.
        The last ``PLANS_KEPT`` checks are remembered, keyed by the object's pose and the grasp: a trial executes
        the path its check found (a collection checks a scene's grasps, then runs them) instead of planning again."""
        w, cfg = self.world, self.config
        joints16 = np.clip(np.asarray(joints16, dtype=float), w.hand_joint_range[:, 0], w.hand_joint_range[:, 1])
        a = w.object_qpos_adr  # the scene's state: the object's pose (plan_arm sets the robot's joints itself)
        key = (w.data.qpos[a : a + 7].tobytes(), np.asarray(world_T_palm, dtype=float).tobytes(), joints16.tobytes())
        plan = self._plans.pop(key, None)
        if plan is None:
            plan = plan_arm(w, world_T_palm, joints16, cfg.approach_distance, cfg.approach_checks,
                            cfg.collision_tolerance, arm_seed)
        self._plans[key] = plan  # the newest last
        while len(self._plans) > PLANS_KEPT:
            self._plans.pop(next(iter(self._plans)))
        self.plan = plan
        return plan.reason

    def _set_hand(self, world_T_body: np.ndarray, joints16: np.ndarray) -> None:
        """(For pictures of an infeasible preshape) the robot as far along its planned path as it got."""
        w = self.world
        q = self.plan.path[-1] if self.plan is not None and self.plan.path else np.asarray(w.kin.nominal)
        w.set_robot(q, joints16)

    def _place(self, world_T_palm: np.ndarray, joints16: np.ndarray) -> tuple[float, float]:
        """The robot at the approach's start, then its arm driven along the checked path to the preshape."""
        w = self.world
        m, d = w.model, w.data
        path = np.array(self.plan.path)
        w.set_robot(path[0], joints16)
        mujoco.mj_forward(m, d)
        n_sub = max(1, int(round(self.config.control_dt / m.opt.timestep)))
        dt = n_sub * m.opt.timestep
        ticks = max(1, int(round(APPROACH_TIME / dt)))
        u = np.linspace(0.0, len(path) - 1, ticks + 1)[1:]
        phys = 0.0
        for x in u:
            i = min(int(x), len(path) - 2)
            d.ctrl[w.arm_actuators] = path[i] + (x - i) * (path[i + 1] - path[i])
            t0 = time.perf_counter()
            mujoco.mj_step(m, d, n_sub)
            phys += time.perf_counter() - t0
        settle = max(1, int(round(APPROACH_SETTLE / dt)))
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, n_sub * settle)
        phys += time.perf_counter() - t0
        return phys, (ticks + settle) * dt

    def _lifter(self, rise: np.ndarray):
        """(lift_to(k), sideways(dx)): the arm's joints for the palm ``rise[k]`` above the preshape (IK at
        ``LIFT_KNOTS`` heights from the preshape's joints on, linear in joints between them), and for the lifted palm
        moved ``dx`` along world x (IK at the shake's two extremes, made on the first call, linear in joints between
        them and the top: off the line by 0.12 mm median, 0.2 mm at the 90th percentile over 49 reachable poses).
        Under its position control the arm's palm follows a 2 Hz shake at about three quarters of its amplitude,
        0.1 s late; the shake on the arm is the arm's, not the floating wrist's rigid one."""
        w = self.world
        d = w.data
        q_pre = np.array(self.plan.path[-1])
        T0 = w.kin.palm_pose(q_pre)
        heights = np.linspace(0.0, float(rise[-1]), LIFT_KNOTS)
        knots = [q_pre]
        for h in heights[1:]:
            T = T0.copy()
            T[2, 3] += h
            r = w.kin.ik(T, knots[-1])
            knots.append(r.q)  # (the nearest the arm gets: an unreachable lift lifts less, and the label says so)
        knots = np.array(knots)

        def lift_to(k: int) -> None:
            d.ctrl[w.arm_actuators] = [np.interp(rise[k], heights, knots[:, j]) for j in range(knots.shape[1])]

        side: list[np.ndarray] = []

        def sideways(dx: float) -> None:
            if not side:
                for a in (-SHAKE_AMPLITUDE, SHAKE_AMPLITUDE):
                    T = T0.copy()
                    T[:3, 3] += [a, 0.0, heights[-1]]
                    side.append(w.kin.ik(T, knots[-1]).q)
                side.insert(1, knots[-1])
            x = (-SHAKE_AMPLITUDE, 0.0, SHAKE_AMPLITUDE)
            d.ctrl[w.arm_actuators] = [np.interp(dx, x, [q[j] for q in side]) for j in range(knots.shape[1])]

        return lift_to, sideways

    def run(self, scene, world_T_palm, joints16, on_moment=None) -> TrialOutcome:
        out = super().run(scene, world_T_palm, joints16, on_moment)
        plan = self.plan
        out.extras = {**out.extras, "reachable": bool(plan is not None and plan.feasible),
                      "arm_joints": [float(x) for x in plan.path[-1]] if plan is not None and plan.path else [],
                      "arm_contacts": [h for h in _robot_hits(self.world, self.config.collision_tolerance)
                                       if h.startswith("arm_")] if out.feasible else list(plan.contacts if plan else [])}
        return out
