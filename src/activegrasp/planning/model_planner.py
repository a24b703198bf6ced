"""Preshapes from a learned model (MAP inference) and re-planning until a preshape is feasible."""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from activegrasp.geometry.grasp import grasp_type, pose_from_config
from activegrasp.models.grasp_model import GraspModel
from activegrasp.perception.observation import ObjectObservation
from activegrasp.planning.map_inference import MapConfig, MapPlanner, MapResult, one_thread
from activegrasp.types import Preshape


def observation_key(obs: ObjectObservation) -> bytes:
    """A digest of what the model sees of an observation (voxel grid and size vector): equal
    observations share it, different ones never do (unlike ``id()``, which Python reuses)."""
    h = hashlib.blake2b(digest_size=16)
    h.update(np.ascontiguousarray(obs.voxel).tobytes())
    h.update(np.ascontiguousarray(obs.size, dtype=np.float64).tobytes())
    return h.digest()


class ObjectFeatures:
    """The frozen encoder's object input of the last observation seen, keyed by its content."""

    def __init__(self, model: GraspModel) -> None:
        self.model = model
        self._key: bytes | None = None
        self._value: torch.Tensor | None = None

    def __call__(self, obs: ObjectObservation) -> torch.Tensor:
        key = observation_key(obs)
        if key != self._key:
            vox = torch.from_numpy(obs.voxel.astype(np.float32))[None]
            size = torch.from_numpy(obs.size.astype(np.float32))[None]
            with one_thread():  # the encoder runs on the model's device; planning on the CPU, in float64
                self._value = self.model.object_features(vox, size).cpu()
            self._key = key
        return self._value


def preshapes_from_result(obs: ObjectObservation, r: MapResult, planner: str) -> Preshape:
    """The best configuration of a planning run as a preshape in the world, the other starts as its
    ranked ``alternatives``. ``meta`` holds the objective, its terms and ``p_success`` when known."""
    shapes = []
    for k, q in enumerate(r.q):
        object_T_palm, joints = pose_from_config(q)
        world_T_palm = obs.world_T_object @ object_T_palm
        meta = {"objective": float(r.value[k]), **{name: float(v[k]) for name, v in r.terms.items()},
                "n_evaluations": r.n_evaluations, "optimise_time_s": r.time_s,
                "best_start_objective": float(r.start_value.max()), "rank": k}
        if "log_p_success" in meta:
            meta["p_success"] = float(np.exp(meta["log_p_success"]))
        shapes.append(Preshape(world_T_palm, joints, q.copy(), planner, grasp_type(world_T_palm), meta))
    shapes[0].alternatives = shapes[1:]
    return shapes[0]


class ModelPlanner:
    """Plans a preshape for a perceived object by MAP inference in ``model`` (always its current
    weights)."""

    name = "model"

    def __init__(self, model: GraspModel, config: MapConfig | None = None) -> None:
        self.model = model
        self.map = MapPlanner(model, config)
        self.object_features = ObjectFeatures(model)

    def plan_one(self, obs: ObjectObservation, seed: int) -> Preshape:
        """The best preshape of one MAP run, its other optimised starts as ``alternatives``."""
        r = self.map.plan(self.object_features(obs), obs.size, seed=seed)
        return preshapes_from_result(obs, r, self.name)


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
    ``max_attempts`` times (the paper re-plans from a new initialisation up to 5 times). The ranked
    ``alternatives`` of a proposal (the other optimised starts of one MAP run) are checked, best
    first, before planning again."""
    out = PlanAttempts(None)
    for k in range(max_attempts):
        t0 = time.perf_counter()
        p = propose(seed + k)
        out.time_s += time.perf_counter() - t0
        reason = ""
        for candidate in (p, *p.alternatives):
            reason = check(candidate)
            if not reason:
                out.preshape = candidate
                return out
        out.reasons.append(reason)
    return out
