"""Preshapes from a learned model (MAP inference) and re-planning until a preshape is feasible."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from activegrasp.geometry.grasp import grasp_type, pose_from_config
from activegrasp.models.grasp_model import GraspModel
from activegrasp.perception.observation import ObjectObservation
from activegrasp.planning.map_inference import MapConfig, MapPlanner
from activegrasp.types import Preshape


class ModelPlanner:
    """Plans a preshape for a perceived object by MAP inference in ``model``."""

    name = "model"

    def __init__(self, model: GraspModel, config: MapConfig | None = None) -> None:
        self.model = model
        self.map = MapPlanner(model, config)
        self._cache: tuple[int, torch.Tensor] | None = None

    def object_features(self, obs: ObjectObservation) -> torch.Tensor:
        key = id(obs)
        if self._cache is None or self._cache[0] != key:
            vox = torch.from_numpy(obs.voxel.astype(np.float32))[None]
            size = torch.from_numpy(obs.size.astype(np.float32))[None]
            self._cache = (key, self.model.object_features(vox, size))
        return self._cache[1]

    def plan_one(self, obs: ObjectObservation, seed: int) -> Preshape:
        """The best preshape of one MAP run (its other optimised starts ride along as
        ``meta["alternatives"]``, best first, for :func:`plan_feasible`)."""
        obj = self.object_features(obs)
        r = self.map.plan(obj, obs.size, seed=seed)
        w = self.map.config.prior_weight
        shapes = []
        for k, (q, lps, lpr) in enumerate(zip(r.final_q, r.final_log_p_success, r.final_log_prior, strict=True)):
            object_T_palm, joints = pose_from_config(q)
            world_T_palm = obs.world_T_object @ object_T_palm
            meta = {"p_success": float(np.exp(lps)), "log_p_success": float(lps), "log_prior": float(lpr),
                    "objective": float(lps + w * lpr), "n_evaluations": r.n_evaluations, "optimise_time_s": r.time_s,
                    "best_start_objective": float(r.start_objectives.max()), "rank": k}
            shapes.append(Preshape(world_T_palm, joints, q, self.name, grasp_type(world_T_palm), meta))
        shapes[0].meta["alternatives"] = shapes[1:]
        return shapes[0]


@dataclass
class PlanAttempts:
    preshape: Preshape | None  # the feasible one, or None: a planning failure
    reasons: list[str] = field(default_factory=list)  # why each rejected attempt was rejected
    time_s: float = 0.0  # planning time over all attempts (collision checks excluded)

    @property
    def n_attempts(self) -> int:
        return len(self.reasons) + (self.preshape is not None)


def plan_feasible(propose: Callable[[int], Preshape], check: Callable[[Preshape], str], seed: int,
                  max_attempts: int = 5) -> PlanAttempts:
    """Propose with seeds ``seed, seed + 1, ...`` until ``check`` finds no collision, at most
    ``max_attempts`` times (the paper re-plans from a new initialisation up to 5 times). A proposal
    may carry ranked ``meta["alternatives"]`` (the other optimised starts of one MAP run): they are
    checked, best first, before planning again."""
    out = PlanAttempts(None)
    for k in range(max_attempts):
        t0 = time.perf_counter()
        p = propose(seed + k)
        out.time_s += time.perf_counter() - t0
        reason = ""
        for candidate in (p, *p.meta.get("alternatives", ())):
            reason = check(candidate)
            if not reason:
                candidate.meta.pop("alternatives", None)
                out.preshape = candidate
                return out
        out.reasons.append(reason)
    return out
