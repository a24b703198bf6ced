"""The paper's three query arms (paper Sec. IV, METHOD section 5), and :class:`QueryArms`, which
plays any arm of the registry (:mod:`activegrasp.active.registry`; the ensemble's BALD and Thompson
arms live in files of their own).

Each arm turns one object (its cached object input and size) into a query configuration, its ranked
alternatives, and a reward for the bandit (the paper's recipe; the ensemble recipe rewards the label's
surprise instead, :mod:`activegrasp.active.loop`):

* ``max_success``: MAP inference, argmax log p(success | q, z) + w log p(q | z) (the planner's
  objective); reward = squash(optimised objective) + 0.35.
* ``max_uncertainty``: argmax f(q) + g(q) with f = 0.5 sigmoid(log p(q | z)) (stay near grasps
  the prior has seen) and g = min(p, 1 - p), p = p(success | q, z) (largest at p = 0.5), by bounded
  L-BFGS-B from prior samples; reward = optimised objective - 0.05. The paper's equations, not the
  authors' code's 2(0.5 - p)^2, which is largest for confident grasps.
* ``explore``: of 50 prior samples (clipped into the bounds), the one of lowest prior density;
  reward = squash(-log p(q | z)) + 0.6.

``squash(x) = 1 / (1 + base^-x)``: base e is the paper's "Sigmoid", base 1.1 the authors' code.
The offsets and the base are options (:class:`ArmConfig`): they decide how often each arm is played.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.special import expit

from activegrasp.active import registry
from activegrasp.errors import ParameterError
from activegrasp.models.grasp_model import GraspModel
from activegrasp.planning.map_inference import (
    Float64Heads,
    MapConfig,
    MapPlanner,
    MapResult,
    ObjectiveValue,
    one_thread,
)
from activegrasp.planning.numpy_objective import NumpyGradient, log_mean_p

ARMS = registry.PAPER_ARMS


@dataclass(frozen=True)
class ArmConfig:
    squash_base: float = 1.1
    success_offset: float = 0.35
    uncertainty_offset: float = -0.05
    explore_offset: float = 0.6
    explore_samples: int = 50
    uncertainty_max_evaluations: int = 60
    """g has a kink at p = 0.5 and f saturates where log p(q | z) is large: on a real model 89 % of
    the uncertainty optima sit on the kink and nearly all have f saturated, and there L-BFGS-B's
    line searches spend evaluations without progress (80 evaluations in 40 iterations against 48
    for the smooth MAP objective). Capping them at 60 halves the query time and loses 0.002 of
    objective on average (measured on 18 scenes)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.squash_base) and self.squash_base > 1):
            raise ParameterError("squash_base", f"must be a finite number > 1, got {self.squash_base}")
        for k in ("success_offset", "uncertainty_offset", "explore_offset"):
            if not math.isfinite(getattr(self, k)):
                raise ParameterError(k, f"must be a finite number, got {getattr(self, k)}")
        for k in ("explore_samples", "uncertainty_max_evaluations"):
            if getattr(self, k) < 1:
                raise ParameterError(k, f"must be a positive integer, got {getattr(self, k)}")


def squash(x: float, base: float) -> float:
    """1 / (1 + base^-x) in [0, 1], overflow-safe."""
    z = -x * math.log(base)
    if z > 0:
        e = math.exp(-z)
        return e / (1.0 + e)
    return 1.0 / (1.0 + math.exp(z))


@dataclass
class Query:
    """One arm's query: the configuration, its reward and the numbers it came from, and its ranked
    alternatives (``candidates[0]`` is ``q``) with their objective, log p(success) and log prior."""

    arm: str
    q: np.ndarray  # (14,)
    reward: float
    objective: float  # the arm's own objective at q
    log_p_success: float
    log_prior: float
    time_s: float  # planning only
    candidates: np.ndarray | None = None  # (n, 14), best first
    candidate_objective: np.ndarray | None = None
    candidate_log_p_success: np.ndarray | None = None
    candidate_log_prior: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    arm_q: np.ndarray | None = None  # (7,) a robot's arm joints at q, where it was planned in them
    candidate_arm_q: np.ndarray | None = None  # (n, 7) the same of the alternatives

    @property
    def p_success(self) -> float:
        return math.exp(self.log_p_success)

    def choose(self, i: int) -> Query:
        """The same query with candidate ``i`` as its configuration (its reward is kept)."""
        if i == 0 or self.candidates is None:
            return self
        return dataclasses.replace(self, q=self.candidates[i].copy(), objective=float(self.candidate_objective[i]),
                                   log_p_success=float(self.candidate_log_p_success[i]),
                                   log_prior=float(self.candidate_log_prior[i]),
                                   arm_q=None if self.candidate_arm_q is None else self.candidate_arm_q[i].copy())


def result_query(arm: str, r: MapResult, reward: float, time_s: float) -> Query:
    """The query of an optimisation result: its best configuration, the rest as ranked alternatives."""
    return Query(arm, r.q[0].copy(), reward, float(r.value[0]), float(r.terms["log_p_success"][0]),
                 float(r.terms["log_prior"][0]), time_s, r.q.copy(), r.value.copy(), r.terms["log_p_success"].copy(),
                 r.terms["log_prior"].copy(), arm_q=None if r.arm_q is None else r.arm_q[0].copy(),
                 candidate_arm_q=None if r.arm_q is None else r.arm_q.copy())


class UncertaintyObjective(NumpyGradient):
    """f(q) + g(q): f = 0.5 sigmoid(log p(q | z)), g = min(p, 1 - p); terms ``f``, ``g``,
    ``log_p_success``, ``log_prior``."""

    def __init__(self, model: GraspModel) -> None:
        self.heads = Float64Heads(model)

    def bind(self, obj: torch.Tensor):
        h = self.heads.get().at_object(obj)

        def value(q: torch.Tensor) -> ObjectiveValue:
            lps, lpr = h.log_p_success(q), h.log_prior(q)
            p = torch.exp(lps)
            f = 0.5 * torch.sigmoid(lpr)
            g = torch.minimum(p, 1.0 - p)
            return ObjectiveValue(f + g, {"f": f, "g": g, "log_p_success": lps, "log_prior": lpr})

        return value

    def numpy_terms(self, heads, obj: torch.Tensor):
        def terms(logits: np.ndarray, log_prior: np.ndarray):
            lps, d_lps = log_mean_p(logits)
            p, sig = np.exp(lps), expit(log_prior)
            g_p = np.sign((1.0 - p) - p) * p  # d min(p, 1 - p) / d log p (torch.minimum's: half each way at a tie)
            return 0.5 * sig + np.minimum(p, 1.0 - p), g_p * d_lps, 0.5 * sig * (1.0 - sig)

        return terms

    def __call__(self, q: torch.Tensor, obj: torch.Tensor) -> ObjectiveValue:
        return self.bind(obj)(q)


class MaxSuccess:
    name = "max_success"

    def __init__(self, arms: QueryArms) -> None:
        self.arms = arms

    def query(self, obj: torch.Tensor, size: np.ndarray, seed: int, world_T_object=None) -> Query:
        t0 = time.perf_counter()
        a = self.arms
        r = a.plan(obj, size, seed, a.success_objective, world_T_object=world_T_object)
        value = float(r.value[0])
        return result_query(self.name, r, squash(value, a.config.squash_base) + a.config.success_offset, time.perf_counter() - t0)


class MaxUncertainty:
    name = "max_uncertainty"

    def __init__(self, arms: QueryArms) -> None:
        self.arms = arms
        self.objective = UncertaintyObjective(arms.model)

    def query(self, obj: torch.Tensor, size: np.ndarray, seed: int, world_T_object=None) -> Query:
        t0 = time.perf_counter()
        a = self.arms
        r = a.plan(obj, size, seed, self.objective, a.config.uncertainty_max_evaluations, world_T_object)
        value = float(r.value[0])
        return result_query(self.name, r, value + a.config.uncertainty_offset, time.perf_counter() - t0)


class Explore:
    name = "explore"

    def __init__(self, arms: QueryArms) -> None:
        self.arms = arms

    def query(self, obj: torch.Tensor, size: np.ndarray, seed: int, world_T_object=None) -> Query:
        """Prior samples in the palm's pose in every world (a robot's IK then checks the one labelled)."""
        t0 = time.perf_counter()
        a, cfg = self.arms, self.arms.config
        lo, hi = a.map.bounds(size)
        samples = np.clip(a.map.prior_starts(obj, cfg.explore_samples, seed), lo, hi)
        with torch.no_grad(), one_thread():
            v = a.success_objective(torch.from_numpy(samples), obj.detach().to(torch.float64))
        lpr, lps = v.terms["log_prior"].numpy(), v.terms["log_p_success"].numpy()
        order = np.argsort(lpr, kind="stable")  # the least likely first
        k = int(order[0])
        q, value = samples[k], float(-lpr[k])
        reward = squash(value, cfg.squash_base) + cfg.explore_offset
        return Query(self.name, q, reward, value, float(v.terms["log_p_success"][k]), float(lpr[k]), time.perf_counter() - t0,
                     samples[order].copy(), -lpr[order], lps[order].copy(), lpr[order].copy())


class QueryArms:
    """Every arm of the registry over one model (always its current weights), made when first played."""

    def __init__(self, model: GraspModel, map_config: MapConfig | None = None, config: ArmConfig | None = None,
                 kin=None) -> None:
        """``kin``: a robot's :class:`~activegrasp.sim.robot.RobotKinematics`: the optimising arms then plan in its
        joints (planning/joint_space.py) wherever a query names the object's pose in the world."""
        self.model = model
        self.config = config or ArmConfig()
        self.map = MapPlanner(model, map_config)
        self.joints = None
        if kin is not None:
            from activegrasp.planning.joint_space import JointSpaceMap

            self.joints = JointSpaceMap(self.map, kin)
        self.success_objective = self.map.objective  # the planner's own objective (its pessimism too)
        self._arms: dict[str, object] = {}

    def arm(self, name: str):
        if name not in self._arms:
            spec = registry.spec(name)
            if spec.needs_ensemble and self.model.n_members < 2:
                raise ParameterError("arm", f"{name} needs an ensemble model (train --ensemble K with K >= 2); this one is "
                                            "one network")
            self._arms[name] = registry.load(name)(self)
        return self._arms[name]

    def plan(self, obj: torch.Tensor, size: np.ndarray, seed: int, objective, max_evaluations: int | None = None,
             world_T_object=None):
        """An arm's optimisation of ``objective``: in the robot's joints when there is a robot and the object's
        world pose is given, else in the 14-D configuration."""
        if self.joints is not None and world_T_object is not None:
            return self.joints.plan(obj, size, world_T_object, seed, objective, max_evaluations)
        return self.map.plan(obj, size, seed, objective, max_evaluations)

    def query(self, arm: str, obj: torch.Tensor, size: np.ndarray, seed: int, world_T_object=None) -> Query:
        """Plan the query of ``arm`` for the object input ``obj`` (1, F) of size ``size`` (3,) [m] (and, with a
        robot, the object's pose in the world)."""
        if world_T_object is None:  # (an arm registered before robots takes the three)
            return self.arm(arm).query(obj, size, seed)
        return self.arm(arm).query(obj, size, seed, world_T_object)

    def fallback(self, query: Query, obj: torch.Tensor, size: np.ndarray, seed: int, n: int) -> Query:
        """The query of an arm whose plans all collide, from ``n`` prior samples (clipped into the bounds)
        ranked by the planner's own objective: grasps like those the prior has seen, which rarely enter the
        object, best first. Keeps the arm's name and reward; its planning time adds to the query's."""
        t0 = time.perf_counter()
        lo, hi = self.map.bounds(size)
        samples = np.clip(self.map.prior_starts(obj, n, seed), lo, hi)
        with torch.no_grad(), one_thread():
            v = self.success_objective(torch.from_numpy(samples), obj.detach().to(torch.float64))
        value = v.value.numpy()
        order = np.argsort(-value, kind="stable")
        lps, lpr = v.terms["log_p_success"].numpy()[order], v.terms["log_prior"].numpy()[order]
        return Query(query.arm, samples[order[0]].copy(), query.reward, float(value[order[0]]), float(lps[0]), float(lpr[0]),
                     query.time_s + time.perf_counter() - t0, samples[order].copy(), value[order].copy(), lps.copy(), lpr.copy(),
                     extra={"fallback": True})
