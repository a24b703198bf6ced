"""The Thompson arm: MAP inference in one member of the ensemble, drawn at random for each query.

Each member is a plausible model of the grasp world given the data (a bootstrap fit); planning in a
random one and labelling its plan tests that member where it is most optimistic, the classic
Thompson-sampling balance of exploiting and exploring (Russo et al. 2018). The member is drawn from
the query's seed, so a run is reproducible.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from scipy.special import expit, log_expit

from activegrasp.active.arms import Query, result_query
from activegrasp.planning.map_inference import Float64Heads, ObjectiveValue
from activegrasp.planning.numpy_objective import NumpyGradient


class MemberObjective(NumpyGradient):
    """log p_k(success | q, z) + w log p(q | z) of member ``k``; terms include the ensemble's mean."""

    def __init__(self, model, prior_weight: float = 0.5) -> None:
        self.heads = Float64Heads(model)
        self.prior_weight = prior_weight
        self.member = 0

    def bind(self, obj: torch.Tensor):
        h = self.heads.get().at_object(obj)
        k, w = self.member, self.prior_weight

        def value(q: torch.Tensor) -> ObjectiveValue:
            logits, lpr = h.member_logits(q), h.log_prior(q)
            lk = torch.nn.functional.logsigmoid(logits[k])
            return ObjectiveValue(lk + w * lpr, {"log_p_member": lk, "log_p_success": h.log_p_success(q), "log_prior": lpr})

        return value

    def numpy_terms(self, heads, obj: torch.Tensor):
        k, w = self.member, self.prior_weight

        def terms(logits: np.ndarray, log_prior: np.ndarray):
            d_logits = np.zeros_like(logits)
            d_logits[k] = expit(-logits[k])
            return log_expit(logits[k]) + w * log_prior, d_logits, np.full_like(log_prior, w)

        return terms


class Thompson:
    name = "thompson"

    def __init__(self, arms) -> None:
        self.arms = arms
        self.objective = MemberObjective(arms.model, arms.map.config.prior_weight)

    def query(self, obj: torch.Tensor, size: np.ndarray, seed: int, world_T_object=None) -> Query:
        t0 = time.perf_counter()
        self.objective.member = int(np.random.default_rng(seed).integers(self.arms.model.n_members))
        r = self.arms.plan(obj, size, seed, self.objective, world_T_object=world_T_object)
        q = result_query(self.name, r, float(r.value[0]), time.perf_counter() - t0)
        q.extra["member"] = self.objective.member
        return q
