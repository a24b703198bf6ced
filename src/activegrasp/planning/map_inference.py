"""Grasp planning as MAP inference (METHOD section 4, paper Eq. 1), with a pluggable objective.

    maximise  objective(q)   subject to  q_min <= q <= q_max

with SciPy's bounded L-BFGS-B and exact gradients from PyTorch (float64). The objective is handed in:
:class:`MapObjective` is the paper's ``log p(success | q, z) + w * log p(q | z)``; the active
learner's arms bring their own. An objective maps (B, 14) configurations to an
:class:`ObjectiveValue`: the (B,) value and its named (B,) terms. Several starts are optimised
together: the objective is a sum of independent per-start terms, so one L-BFGS-B run over the
stacked (n_starts x 14) vector is one batched network call per iteration (in NumPy for an
objective that gives one, :mod:`activegrasp.planning.numpy_objective`: a plan is dozens of calls on tiny batches). Starts are ranked by their
final value; a start that did not improve keeps its initial value, so no start ends worse than it
began.

Bounds: palm position in a box of half-size ``extents / 2 + position_margin`` around the object-frame
origin, angles in [-pi, pi], the hand model's limits for the 8 preshape joints.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import torch
from scipy.optimize import minimize

from activegrasp.geometry.grasp import CONFIG_DIM, config_bounds
from activegrasp.models.grasp_model import GraspModel
from activegrasp.planning.config import MapConfig  # noqa: F401  (re-exported: its home before planning.config)
from activegrasp.planning.numpy_objective import NumpyGradient, lcb, log_mean_p
from activegrasp.threads import blas_single_thread


@dataclass
class ObjectiveValue:
    """(B,) value to maximise and its named (B,) terms."""

    value: torch.Tensor
    terms: dict[str, torch.Tensor] = field(default_factory=dict)


class Objective(Protocol):
    """Any callable ``(q, obj) -> ObjectiveValue``; one with ``bind(obj)`` (returning ``q ->
    ObjectiveValue``) is bound once per optimisation, so that its object-only work is done once."""

    def __call__(self, q: torch.Tensor, obj: torch.Tensor) -> ObjectiveValue:
        """Value of (B, 14) float64 configurations ``q`` for the (1, F) float64 object input."""
        ...




@contextmanager
def one_thread() -> Iterator[None]:
    """Run torch and BLAS (SciPy's L-BFGS-B calls OpenBLAS) on one thread here. Planning makes many
    tiny calls: on a busy machine extra threads only oversubscribe the cores (measured 20x slower
    with torch's default threads, 4x with OpenBLAS's spinning ones), and one thread also makes the
    float reductions the same in every process."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with blas_single_thread():
            yield
    finally:
        torch.set_num_threads(n)


class Float64Heads:
    """A float64 copy of a model's heads and standardisation, refreshed whenever the model's
    weights change (an in-place update, ``load_state_dict`` or new parameter tensors), so planning
    always uses the current model."""

    def __init__(self, model: GraspModel) -> None:
        self.model = model
        self._key: tuple | None = None
        self._copy: GraspModel | None = None

    def _fingerprint(self) -> tuple:
        return tuple((id(t), t._version) for t in self.model.head_tensors())

    def get(self) -> GraspModel:
        key = self._fingerprint()
        if key != self._key:
            self._copy, self._key = self.model.heads_copy(), key
        return self._copy


class MapObjective(NumpyGradient):
    """The MAP objective ``s(q) + prior_weight * log p(q | z)``, with s the log of the ensemble's
    predictive mean p(success | q, z) (``pessimism`` 0; for one network, the paper's objective) or
    of its lower confidence bound sigmoid(mean_k l_k - pessimism * std_k l_k) over the members'
    logits. Terms ``log_p_success`` (always the predictive mean), ``log_prior``, ``bald`` and
    ``spread`` (see :func:`activegrasp.models.grasp_model.ensemble_uncertainty`), and ``log_p_lcb``
    when pessimistic."""

    def __init__(self, model: GraspModel, prior_weight: float = 0.5, pessimism: float = 0.0) -> None:
        self.heads = Float64Heads(model)
        self.prior_weight = prior_weight
        self.pessimism = pessimism

    def bind(self, obj: torch.Tensor) -> Callable[[torch.Tensor], ObjectiveValue]:
        from activegrasp.models.grasp_model import (
            ensemble_log_p_success,
            ensemble_uncertainty,
            lcb_log_p_success,
        )

        h = self.heads.get().at_object(obj)
        w, kappa = self.prior_weight, self.pessimism

        def value(q: torch.Tensor) -> ObjectiveValue:
            logits, lpr = h.member_logits(q), h.log_prior(q)
            lps = ensemble_log_p_success(logits)
            terms = {"log_p_success": lps, "log_prior": lpr}
            if not torch.is_grad_enabled() or not q.requires_grad:  # the reported terms: not in the optimiser's loop
                u = ensemble_uncertainty(logits)
                terms.update(bald=u["bald"], spread=u["spread"])
            s = lps
            if kappa > 0 and logits.shape[0] > 1:
                s = terms["log_p_lcb"] = lcb_log_p_success(logits, kappa)
            return ObjectiveValue(s + w * lpr, terms)

        return value

    def __call__(self, q: torch.Tensor, obj: torch.Tensor) -> ObjectiveValue:
        return self.bind(obj)(q)

    def numpy_terms(self, heads, obj: torch.Tensor):
        """The same objective of the logits and the log prior in NumPy, with its gradients (:class:`NumpyGradient`)."""
        w, kappa = self.prior_weight, self.pessimism

        def terms(logits: np.ndarray, log_prior: np.ndarray):
            s, ds = lcb(logits, kappa) if kappa > 0 and logits.shape[0] > 1 else log_mean_p(logits)
            return s + w * log_prior, ds, np.full_like(log_prior, w)

        return terms


@dataclass
class MapResult:
    """Every optimised start, ranked best first."""

    q: np.ndarray  # (n_starts, 14) optimised configurations, best first
    value: np.ndarray  # (n_starts,) objective, same order
    terms: dict[str, np.ndarray]  # name -> (n_starts,), same order
    start_value: np.ndarray  # (n_starts,) objective at each start, same order
    n_evaluations: int
    time_s: float
    message: str = ""  # why L-BFGS-B stopped (SciPy's message)
    arm_q: np.ndarray | None = None  # (n_starts, 7) a robot's arm joints, same order (planned in its joints only)

    @property
    def best(self) -> np.ndarray:
        return self.q[0]


def optimise(objective: Objective, obj: torch.Tensor, bounds: tuple[np.ndarray, np.ndarray], starts: np.ndarray,
             max_iter: int = 40, max_evaluations: int | None = None) -> MapResult:
    """Maximise ``objective`` with L-BFGS-B from (S, 14) ``starts`` (clipped into ``bounds``), at most
    ``max_iter`` iterations and ``max_evaluations`` objective evaluations (line searches included)."""
    t0 = time.perf_counter()
    lo, hi = bounds
    starts = np.clip(np.asarray(starts, dtype=np.float64), lo, hi)
    n = len(starts)
    obj64 = obj.detach().to("cpu", torch.float64)
    n_eval = 0

    def f(x: np.ndarray) -> tuple[float, np.ndarray]:
        nonlocal n_eval
        n_eval += 1
        if fast is not None:  # value and gradient without torch's per-operation dispatch
            v, g = fast(x.reshape(n, CONFIG_DIM))
            return -float(v.sum()), -g.reshape(-1)
        q = torch.from_numpy(x.reshape(n, CONFIG_DIM)).requires_grad_(True)
        total = -at(q).value.sum()
        (g,) = torch.autograd.grad(total, q)
        return float(total.detach()), g.numpy().reshape(-1).astype(np.float64)

    def evaluate(x: np.ndarray) -> ObjectiveValue:
        with torch.no_grad():
            return at(torch.from_numpy(x))

    with one_thread():
        at = objective.bind(obj64) if hasattr(objective, "bind") else (lambda q: objective(q, obj64))
        fast = objective.bind_numpy(obj64) if hasattr(objective, "bind_numpy") else None
        start_val = evaluate(starts).value.numpy()
        res = minimize(f, starts.reshape(-1), jac=True, method="L-BFGS-B",
                       bounds=list(zip(np.tile(lo, n), np.tile(hi, n), strict=True)),
                       options={"maxiter": max_iter, "maxfun": max_evaluations or 15000, "ftol": 1e-9 / n, "gtol": 1e-6})
        x = np.clip(res.x.reshape(n, CONFIG_DIM), lo, hi)
        worse = evaluate(x).value.numpy() < start_val
        x[worse] = starts[worse]  # a start that did not improve keeps its initial value
        final = evaluate(x)
    val = final.value.numpy()
    order = np.argsort(-val, kind="stable")
    return MapResult(q=x[order].copy(), value=val[order].copy(),
                     terms={k: v.numpy()[order].copy() for k, v in final.terms.items()},
                     start_value=start_val[order].copy(), n_evaluations=n_eval, time_s=time.perf_counter() - t0,
                     message=str(res.message))


def score_candidates(objective: Objective, obj: torch.Tensor, bounds: tuple[np.ndarray, np.ndarray],
                     candidates: np.ndarray) -> MapResult:
    """(N, 14) candidates (clipped into ``bounds``) scored by ``objective``, unoptimised, ranked best first."""
    t0 = time.perf_counter()
    x = np.clip(np.asarray(candidates, dtype=np.float64), *bounds)
    with one_thread(), torch.no_grad():
        obj64 = obj.detach().to("cpu", torch.float64)
        at = objective.bind(obj64) if hasattr(objective, "bind") else (lambda q: objective(q, obj64))
        v = at(torch.from_numpy(x))
    val = v.value.numpy()
    order = np.argsort(-val, kind="stable")
    return MapResult(q=x[order].copy(), value=val[order].copy(), terms={k: t.numpy()[order].copy() for k, t in v.terms.items()},
                     start_value=val[order].copy(), n_evaluations=1, time_s=time.perf_counter() - t0, message="scored")


def merge_results(a: MapResult, b: MapResult) -> MapResult:
    """Both sets of configurations ranked together by their objective (best first)."""
    val = np.concatenate([a.value, b.value])
    order = np.argsort(-val, kind="stable")
    return MapResult(q=np.concatenate([a.q, b.q])[order], value=val[order],
                     terms={k: np.concatenate([a.terms[k], b.terms[k]])[order] for k in a.terms},
                     start_value=np.concatenate([a.start_value, b.start_value])[order],
                     n_evaluations=a.n_evaluations + b.n_evaluations, time_s=a.time_s + b.time_s, message=a.message)


KEY_CANDIDATES = 0xCA4D
KEY_POOL = 0x9001


class MapPlanner:
    """Planning in one model: ``n_starts`` prior samples optimised by L-BFGS-B and ``n_candidates``
    further prior samples, all ranked by the same objective (best-of-N); :class:`MapObjective` with
    the configured pessimism by default."""

    def __init__(self, model: GraspModel, config: MapConfig | None = None) -> None:
        self.config = config or MapConfig()
        self.model = model
        self.objective = MapObjective(model, self.config.prior_weight, self.config.pessimism)

    def bounds(self, size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return config_bounds(size, self.config.position_margin)

    def prior_starts(self, obj: torch.Tensor, n: int, seed: int) -> np.ndarray:
        """(n, 14) samples of the prior, seeded."""
        gen = torch.Generator().manual_seed(int(seed))  # on the CPU for every device (see MDNPrior.sample)
        with one_thread():
            return self.model.sample_prior(obj.to(self.model.q_mean.device), n, gen)[0].cpu().numpy().astype(np.float64)

    def starts(self, obj: torch.Tensor, size: np.ndarray, seed: int, objective: Objective) -> np.ndarray:
        """The (n_starts, 14) configurations to optimise: the first ``n_starts`` prior samples, or with a
        ``start_pool`` larger than that, the best ``n_starts`` of as many samples ranked by ``objective``."""
        c = self.config
        if c.start_pool <= c.n_starts:
            return self.prior_starts(obj, c.n_starts, seed)
        from activegrasp.rng import child_seed

        pool = self.prior_starts(obj, c.start_pool, child_seed(seed, KEY_POOL) % (2**63))
        return score_candidates(objective, obj, self.bounds(size), pool).q[:c.n_starts]

    def plan(self, obj: torch.Tensor, size: np.ndarray, seed: int = 0, objective: Objective | None = None,
             max_evaluations: int | None = None) -> MapResult:
        """Optimise ``objective`` (default: the MAP objective) from ``n_starts`` prior samples (the best of a
        ``start_pool`` when it is larger), and rank them with ``n_candidates`` more samples scored by the same objective."""
        objective = objective or self.objective
        c = self.config
        result = None
        if c.n_starts:
            starts = self.starts(obj, size, seed, objective)
            result = optimise(objective, obj, self.bounds(size), starts, c.max_iter, max_evaluations)
        if c.n_candidates:
            from activegrasp.rng import child_seed

            samples = self.prior_starts(obj, c.n_candidates, child_seed(seed, KEY_CANDIDATES) % (2**63))
            scored = score_candidates(objective, obj, self.bounds(size), samples)
            result = scored if result is None else merge_results(result, scored)
        return result
