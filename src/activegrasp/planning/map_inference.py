"""Grasp planning as MAP inference (METHOD section 4, paper Eq. 1).

    maximise  log p(success | q, z) + w * log p(q | z)   subject to  q_min <= q <= q_max

with SciPy's bounded L-BFGS-B and exact gradients from PyTorch (float64), started from samples of the
MDN prior. Several starts are optimised together: the objective is a sum of independent per-start
terms, so one L-BFGS-B run over the stacked (n_starts x 14) vector is one batched network call per
iteration. The best start wins; a start that did not improve keeps its initial value, so the result
is never worse than the best starting point.

Bounds: palm position in a box of half-size ``extents / 2 + position_margin`` around the object-frame
origin, Euler angles in [-pi, pi], the hand model's limits for the 8 preshape joints.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch
from scipy.optimize import minimize

from activegrasp.errors import InputError
from activegrasp.geometry.grasp import CONFIG_DIM, config_bounds
from activegrasp.models.grasp_model import GraspModel


@dataclass(frozen=True)
class MapConfig:
    prior_weight: float = 0.5
    n_starts: int = 16
    max_iter: int = 40
    position_margin: float = 0.15
    max_replans: int = 5

    def __post_init__(self) -> None:
        if self.prior_weight < 0:
            raise InputError(f"prior weight must be >= 0, got {self.prior_weight}")
        if self.n_starts < 1 or self.max_iter < 1 or self.max_replans < 1:
            raise InputError("starts, iterations and re-plans must be positive integers")
        if self.position_margin <= 0:
            raise InputError(f"position margin must be positive, got {self.position_margin}")


@dataclass
class MapResult:
    q: np.ndarray  # (14,) best configuration
    objective: float
    log_p_success: float
    log_prior: float
    p_success: float
    start_objectives: np.ndarray  # (n_starts,) objective at each start
    final_objectives: np.ndarray  # (n_starts,) after optimisation (never below the start)
    final_q: np.ndarray  # (n_starts, 14) every optimised start, best first (alternatives to ``q``)
    final_log_p_success: np.ndarray  # (n_starts,) of final_q, same order
    final_log_prior: np.ndarray  # (n_starts,) of final_q, same order
    n_evaluations: int
    time_s: float


class MapPlanner:
    """MAP inference for one model; reuse it across scenes (it keeps a float64 copy of the heads)."""

    def __init__(self, model: GraspModel, config: MapConfig | None = None) -> None:
        self.config = config or MapConfig()
        self.model = model
        self._m64 = _float64_copy(model)

    def bounds(self, size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return config_bounds(size, self.config.position_margin)

    def objective(self, q: torch.Tensor, obj: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(objective, log p(success), log prior), each (B,), for (B, 14) float64 q."""
        lps = self._m64.log_p_success(q, obj)
        lpr = self._m64.log_prior(q, obj)
        return lps + self.config.prior_weight * lpr, lps, lpr

    def optimise(self, obj: torch.Tensor, size: np.ndarray, starts: np.ndarray, max_iter: int | None = None) -> MapResult:
        """Run L-BFGS-B from (S, 14) ``starts`` (clipped into the bounds)."""
        t0 = time.perf_counter()
        lo, hi = self.bounds(size)
        starts = np.clip(np.asarray(starts, dtype=np.float64), lo, hi)
        n = len(starts)
        obj64 = obj.detach().to(torch.float64)
        n_eval = 0

        def f(x: np.ndarray) -> tuple[float, np.ndarray]:
            nonlocal n_eval
            n_eval += 1
            q = torch.from_numpy(x.reshape(n, CONFIG_DIM)).requires_grad_(True)
            val, _, _ = self.objective(q, obj64)
            total = -val.sum()
            (g,) = torch.autograd.grad(total, q)
            return float(total.detach()), g.numpy().reshape(-1).astype(np.float64)

        with torch.no_grad():
            start_val = self.objective(torch.from_numpy(starts), obj64)[0].numpy()
        res = minimize(f, starts.reshape(-1), jac=True, method="L-BFGS-B",
                       bounds=list(zip(np.tile(lo, n), np.tile(hi, n), strict=False)),
                       options={"maxiter": max_iter or self.config.max_iter, "ftol": 1e-9 / n, "gtol": 1e-6})
        x = np.clip(res.x.reshape(n, CONFIG_DIM), lo, hi)
        with torch.no_grad():
            worse = self.objective(torch.from_numpy(x), obj64)[0].numpy() < start_val
            x[worse] = starts[worse]  # a start that did not improve keeps its initial value
            val, lps, lpr = (t.numpy() for t in self.objective(torch.from_numpy(x), obj64))
        order = np.argsort(-val, kind="stable")
        best = int(order[0])
        return MapResult(
            q=x[best].copy(), objective=float(val[best]), log_p_success=float(lps[best]), log_prior=float(lpr[best]),
            p_success=math.exp(float(lps[best])), start_objectives=start_val, final_objectives=val,
            final_q=x[order].copy(), final_log_p_success=lps[order].copy(), final_log_prior=lpr[order].copy(),
            n_evaluations=n_eval, time_s=time.perf_counter() - t0,
        )

    def plan(self, obj: torch.Tensor, size: np.ndarray, seed: int | None = None) -> MapResult:
        """Sample ``n_starts`` starts from the prior (seeded) and optimise."""
        gen = torch.Generator().manual_seed(int(seed) if seed is not None else 0)
        starts = self.model.sample_prior(obj, self.config.n_starts, gen)[0].cpu().numpy()
        return self.optimise(obj, size, starts)


def _float64_copy(model: GraspModel) -> GraspModel:
    import copy

    m = copy.deepcopy(model).to("cpu").double().eval()
    for p in m.parameters():
        p.requires_grad_(False)
    return m
