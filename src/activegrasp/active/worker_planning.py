"""A round's queries planned in the oracle's workers, side by side, instead of one after another in the driver.

With rewards paid when the labels are in (the ensemble recipes), the bandit picks every arm of a round
before any of its queries is planned, so the round's queries are independent MAP runs on one model: each
worker plans some of them on a copy of the model's heads (the frozen encoder's object inputs are
computed in the driver and sent with each query). Planning runs on one thread in the worker as in the
driver, so on one machine the queries are bit for bit the driver's. The heads travel as a blob named by
its digest; a worker keeps the model of the last blob it saw.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass

import numpy as np
import torch

from activegrasp.active.arms import ArmConfig, Query, QueryArms
from activegrasp.models.grasp_model import GraspModel
from activegrasp.planning.map_inference import MapConfig

ENCODER_PREFIX = "encoder."


@dataclass(frozen=True)
class Heads:
    """A model's heads (everything but the frozen encoder), serialised once per round."""

    key: str  # blake2b of ``blob``
    n_members: int
    blob: bytes
    map: MapConfig
    arms: ArmConfig

    @classmethod
    def of(cls, model: GraspModel, map_config: MapConfig, arm_config: ArmConfig) -> Heads:
        state = {k: v.detach().cpu() for k, v in model.state_dict().items() if not k.startswith(ENCODER_PREFIX)}
        buf = io.BytesIO()
        torch.save(state, buf)
        blob = buf.getvalue()
        return cls(hashlib.blake2b(blob, digest_size=16).hexdigest(), model.n_members, blob, map_config, arm_config)


@dataclass(frozen=True)
class PlanRequest:
    """One query to plan: the arm the bandit picked, the object input (1, F) and size (3,) [m], the planner seed."""

    arm: str
    obj: np.ndarray
    size: np.ndarray
    seed: int
    world_T_object: np.ndarray | None = None  # with a robot whose joints the arms plan in


class WorkerPlanner:
    """The worker's side: the arms over the model of the last heads it was sent."""

    def __init__(self, kin=None) -> None:
        self.kin = kin  # the robot's kinematics, for queries that name the object's world pose
        self._key: str | None = None
        self._arms: QueryArms | None = None

    def plan(self, heads: Heads, request: PlanRequest) -> Query:
        if heads.key != self._key:
            state = torch.load(io.BytesIO(heads.blob), weights_only=True)
            model = GraspModel.for_state(heads.n_members, state).eval()
            missing, unexpected = model.load_state_dict(state, strict=False)
            if unexpected or any(not k.startswith(ENCODER_PREFIX) for k in missing):
                raise ValueError(f"heads do not fit the model: missing {missing[:3]}, unexpected {unexpected[:3]}")
            self._arms, self._key = QueryArms(model, heads.map, heads.arms, self.kin), heads.key
        return self._arms.query(request.arm, torch.from_numpy(request.obj), request.size, request.seed, request.world_T_object)
