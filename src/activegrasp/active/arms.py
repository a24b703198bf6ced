"""The three query arms of active grasp learning (paper Sec. IV, METHOD section 5).

Each arm turns one object (its cached object input and size) into a query configuration and a
reward for the bandit:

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

import math
import time
from dataclasses import dataclass

import numpy as np
import torch

from activegrasp.errors import ParameterError
from activegrasp.models.grasp_model import GraspModel
from activegrasp.planning.map_inference import (
    Float64Heads,
    MapConfig,
    MapPlanner,
    ObjectiveValue,
    one_thread,
)

ARMS = ("max_success", "max_uncertainty", "explore")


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
    """One arm's query: the configuration, its reward and the numbers it came from."""

    arm: str
    q: np.ndarray  # (14,)
    reward: float
    objective: float  # the arm's own objective at q
    log_p_success: float
    log_prior: float
    time_s: float  # planning only

    @property
    def p_success(self) -> float:
        return math.exp(self.log_p_success)


class UncertaintyObjective:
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

    def __call__(self, q: torch.Tensor, obj: torch.Tensor) -> ObjectiveValue:
        return self.bind(obj)(q)


class QueryArms:
    """The three arms over one model (always its current weights)."""

    def __init__(self, model: GraspModel, map_config: MapConfig | None = None, config: ArmConfig | None = None) -> None:
        self.model = model
        self.config = config or ArmConfig()
        self.map = MapPlanner(model, map_config)
        self.success_objective = self.map.objective  # the planner's own objective (its pessimism too)
        self.uncertainty_objective = UncertaintyObjective(model)

    def query(self, arm: str, obj: torch.Tensor, size: np.ndarray, seed: int) -> Query:
        """Plan the query of ``arm`` for the object input ``obj`` (1, F) of size ``size`` (3,) [m]."""
        t0 = time.perf_counter()
        cfg = self.config
        if arm == "max_success":
            r = self.map.plan(obj, size, seed, self.success_objective)
            value = float(r.value[0])
            reward = squash(value, cfg.squash_base) + cfg.success_offset
        elif arm == "max_uncertainty":
            r = self.map.plan(obj, size, seed, self.uncertainty_objective, cfg.uncertainty_max_evaluations)
            value = float(r.value[0])
            reward = value + cfg.uncertainty_offset
        elif arm == "explore":
            lo, hi = self.map.bounds(size)
            samples = np.clip(self.map.prior_starts(obj, cfg.explore_samples, seed), lo, hi)
            with torch.no_grad(), one_thread():
                v = self.success_objective(torch.from_numpy(samples), obj.detach().to(torch.float64))
            lpr = v.terms["log_prior"].numpy()
            k = int(np.argmin(lpr))
            q, value = samples[k], float(-lpr[k])
            reward = squash(value, cfg.squash_base) + cfg.explore_offset
            return Query(arm, q, reward, value, float(v.terms["log_p_success"][k]), float(lpr[k]), time.perf_counter() - t0)
        else:
            raise ParameterError("arm", f"must be one of {', '.join(ARMS)}, got {arm!r}")
        return Query(arm, r.q[0].copy(), reward, value, float(r.terms["log_p_success"][0]), float(r.terms["log_prior"][0]),
                     time.perf_counter() - t0)
