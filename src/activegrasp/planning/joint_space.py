"""Planning in the robot's joints, as the paper does: MAP inference over x = the arm's 7 joints and the hand's 8
preshape joints, within their limits (bounded L-BFGS-B).

The palm pose is the forward kinematics of the arm's joints (MuJoCo), put in the object frame as the 14-D
configuration the networks take (:mod:`activegrasp.geometry.grasp`), so a model's inputs keep their meaning and any
model plans on any robot. The objective's gradient reaches the arm's joints through the palm site's Jacobian
(``mj_jacSite``) and the rates of the configuration's Euler angles; the palm-space planner's box around the object
(where the networks have seen grasps) is kept as a penalty. Starts are the prior's samples mapped to joints by a
damped least-squares IK on the same Jacobians (:meth:`~activegrasp.sim.robot.RobotKinematics.dls`, to 1 mm: a start
need only be near its sample)."""

from __future__ import annotations

import time

import numpy as np
import torch
from scipy.optimize import minimize

from activegrasp.geometry.grasp import CONFIG_DIM, PALM_R_GRASP, config_bounds, pose_from_config
from activegrasp.geometry.transforms import invert_transform
from activegrasp.planning.map_inference import MapPlanner, MapResult, one_thread

ARM_DOF = 7
DIM = ARM_DOF + CONFIG_DIM - 6  # 7 arm joints + 8 preshape joints
BOX_PENALTY = 1e3  # per m^2 outside the palm box: far larger than the objective's slopes
START_IK_ITERS, START_IK_DAMPING = 30, 1e-3
START_TOLERANCE = (1e-3, 1e-2)  # [m], [rad]: a start need only be near its sample; the optimiser takes it from there


class ArmConfigMap:
    """x (n, 15) -> the (n, 14) configurations in the object frame ``world_T_object`` and their (n, 14, 15) Jacobians."""

    def __init__(self, kin, world_T_object: np.ndarray) -> None:
        self.kin = kin
        self.object_T_world = invert_transform(np.asarray(world_T_object, dtype=float))

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.atleast_2d(x)
        n = len(x)
        p, R = np.zeros((n, 3)), np.zeros((n, 3, 3))
        jp, jr = np.zeros((n, 3, ARM_DOF)), np.zeros((n, 3, ARM_DOF))
        for i in range(n):  # MuJoCo's FK and Jacobian, one arm configuration at a time
            p[i], R[i], jp[i], jr[i] = self.kin.palm_jacobian(x[i, :ARM_DOF])
        R_ow, t_ow = self.object_T_world[:3, :3], self.object_T_world[:3, 3]
        c, jac = np.zeros((n, CONFIG_DIM)), np.zeros((n, CONFIG_DIM, DIM))
        c[:, :3] = p @ R_ow.T + t_ow
        rpy = euler_xyz(R_ow @ R @ PALM_R_GRASP)  # the grasp frame turns with the palm
        c[:, 3:6] = rpy
        c[:, 6:] = x[:, ARM_DOF:]
        jac[:, :3, :ARM_DOF] = R_ow @ jp
        jac[:, 3:6, :ARM_DOF] = euler_rates(rpy, R_ow @ jr)
        jac[:, 6:, ARM_DOF:] = np.eye(DIM - ARM_DOF)
        return c, jac


def euler_xyz(R: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations -> (n, 3) static-frame x-y-z Euler angles (R = Rz(yaw) Ry(pitch) Rx(roll)), as
    :func:`~activegrasp.geometry.transforms.matrix_to_euler_xyz` gives them away from gimbal lock, in closed form
    (SciPy's Rotation was 45 % of a plan's time)."""
    pitch = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
    return np.stack([np.arctan2(R[:, 2, 1], R[:, 2, 2]), pitch, np.arctan2(R[:, 1, 0], R[:, 0, 0])], axis=1)


def euler_rates(rpy: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """The rates of static-frame x-y-z Euler angles ``rpy`` (n, 3) for (n, 3, k) angular velocities (static frame):
    omega = roll' Rz Ry x + pitch' Rz y + yaw' z, solved; singular at pitch +-pi/2, where neither planner puts a grasp."""
    _, b, g = rpy.T
    cb = np.cos(b)
    cb = np.where(np.abs(cb) > 1e-6, cb, 1e-6)
    sb, cg, sg = np.sin(b), np.cos(g), np.sin(g)
    wx, wy, wz = omega[:, 0], omega[:, 1], omega[:, 2]
    roll = (cg[:, None] * wx + sg[:, None] * wy) / cb[:, None]
    return np.stack([roll, -sg[:, None] * wx + cg[:, None] * wy, wz + sb[:, None] * roll], axis=1)


def starts_from_configs(cmap: ArmConfigMap, configs: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(n, 15) joint starts for (n, 14) configurations: the arm's joints by damped least squares from its nominal pose
    towards each palm pose (clipped to the limits; the closest reached), the preshape joints as given."""
    kin = cmap.kin
    world_T_object = invert_transform(cmap.object_T_world)
    targets = []
    for c in configs:
        object_T_palm, _ = pose_from_config(c)
        targets.append(world_T_object @ object_T_palm)
    x = np.zeros((len(configs), DIM))
    x[:, ARM_DOF:] = configs[:, 6:]
    for i, T in enumerate(targets):
        x[i, :ARM_DOF] = kin.dls(T, kin.nominal, START_IK_ITERS, *START_TOLERANCE, damping=START_IK_DAMPING).q
    return np.clip(x, lo, hi)


class JointSpaceMap:
    """The MAP planner in a robot's joints: ``plan(obj, size, world_T_object, seed)`` -> a :class:`MapResult` whose
    ``q`` are the 14-D configurations of the optimised joints (for the networks and the preshape) and ``arm_q`` their
    arm joints, ranked best first."""

    def __init__(self, planner: MapPlanner, kin) -> None:
        self.planner, self.kin = planner, kin

    def bounds(self, size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo14, hi14 = config_bounds(size, self.planner.config.position_margin)
        lo = np.concatenate([self.kin.arm_lower, lo14[6:]])
        hi = np.concatenate([self.kin.arm_upper, hi14[6:]])
        return lo, hi

    def plan(self, obj: torch.Tensor, size: np.ndarray, world_T_object: np.ndarray, seed: int = 0,
             objective=None, max_evaluations: int | None = None) -> MapResult:
        t0 = time.perf_counter()
        c = self.planner.config
        objective = objective or self.planner.objective
        cmap = ArmConfigMap(self.kin, world_T_object)
        lo, hi = self.bounds(size)
        box_lo, box_hi = (b[:3] for b in config_bounds(size, c.position_margin))
        configs = self.planner.starts(obj, size, seed, objective)
        obj64 = obj.detach().to("cpu", torch.float64)
        with one_thread():
            x0 = starts_from_configs(cmap, configs, lo, hi)
            at = objective.bind(obj64) if hasattr(objective, "bind") else (lambda q: objective(q, obj64))
            fast = objective.bind_numpy(obj64) if hasattr(objective, "bind_numpy") else None
            n, n_eval = len(x0), 0

            def value_grad_c(cfg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                if fast is not None:
                    return fast(cfg)
                q = torch.from_numpy(cfg).requires_grad_(True)
                v = at(q).value
                (g,) = torch.autograd.grad(v.sum(), q)
                return v.detach().numpy(), g.numpy()

            def box(cfg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                over = np.maximum(cfg[:, :3] - box_hi, 0.0) - np.maximum(box_lo - cfg[:, :3], 0.0)
                g = np.zeros_like(cfg)
                g[:, :3] = -2.0 * BOX_PENALTY * over
                return -BOX_PENALTY * (over * over).sum(1), g

            def f(flat: np.ndarray) -> tuple[float, np.ndarray]:
                nonlocal n_eval
                n_eval += 1
                cfg, jac = cmap(flat.reshape(n, DIM))
                v, g = value_grad_c(cfg)
                bv, bg = box(cfg)
                gx = np.einsum("nij,ni->nj", jac, g + bg)
                return -float((v + bv).sum()), -gx.reshape(-1)

            def total(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                cfg, _ = cmap(x)
                with torch.no_grad():
                    v = at(torch.from_numpy(cfg)).value.numpy()
                return v + box(cfg)[0], cfg

            start_val, _ = total(x0)
            res = minimize(f, x0.reshape(-1), jac=True, method="L-BFGS-B",
                           bounds=list(zip(np.tile(lo, n), np.tile(hi, n), strict=True)),
                           options={"maxiter": c.max_iter, "maxfun": max_evaluations or 15000, "ftol": 1e-9 / n, "gtol": 1e-6})
            x = np.clip(res.x.reshape(n, DIM), lo, hi)
            val, cfg = total(x)
            worse = val < start_val
            if worse.any():  # a start that did not improve keeps its initial value
                x[worse] = x0[worse]
                val, cfg = total(x)
            with torch.no_grad():
                terms = at(torch.from_numpy(cfg)).terms
        order = np.argsort(-val, kind="stable")
        return MapResult(q=cfg[order].copy(), value=val[order].copy(), terms={k: t.numpy()[order].copy() for k, t in terms.items()},
                         start_value=start_val[order].copy(), n_evaluations=n_eval, time_s=time.perf_counter() - t0,
                         message=str(res.message), arm_q=x[order, :ARM_DOF].copy())


class JointSpacePlanner:
    """:class:`~activegrasp.planning.model_planner.ModelPlanner`'s interface (``plan_one(obs, seed)``) planning in the
    robot's joints; each preshape's ``meta["arm_joints"]`` holds the arm's joints it was planned at."""

    name = "model"

    def __init__(self, model, config, kin) -> None:
        from activegrasp.planning.model_planner import ObjectFeatures

        self.model = model
        self.map = MapPlanner(model, config)
        self.joints = JointSpaceMap(self.map, kin)
        self.object_features = ObjectFeatures(model)

    def plan_one(self, obs, seed: int):
        from activegrasp.planning.model_planner import preshapes_from_result

        r = self.joints.plan(self.object_features(obs), obs.size, obs.world_T_object, seed)
        p = preshapes_from_result(obs, r, self.name)
        for k, s in enumerate((p, *p.alternatives)):
            s.meta["arm_joints"] = [float(v) for v in r.arm_q[k]]
            s.meta["planned_in"] = "joints"
        return p
