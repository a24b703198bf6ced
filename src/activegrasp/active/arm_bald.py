"""The BALD arm: the grasp the ensemble's members disagree on most, inside the prior's support.

    maximise  BALD(q) + beta * min(0, log p(q | z) - ref)

BALD(q) = H(mean_k p_k) - mean_k H(p_k) is the mutual information between the label and the member
(Houlsby et al. 2011; Gal et al. 2017): large where the members disagree (the model lacks data),
zero where they agree, however uncertain each is, unlike min(p, 1 - p), which targets coin-flip labels.
The penalty keeps the query where the prior has seen grasps: ``ref`` is a low quantile of the log prior
over the object's own prior samples, so the term is 0 inside the support and grows by ``beta`` per nat
outside it (BALD is at most log 2 = 0.69 nats).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from activegrasp.active.arms import Query, result_query
from activegrasp.planning.map_inference import Float64Heads, ObjectiveValue, one_thread
from activegrasp.planning.numpy_objective import NumpyGradient, bald


class BaldObjective(NumpyGradient):
    def __init__(self, model, beta: float = 0.1, ref_quantile: float = 0.1, ref_samples: int = 64) -> None:
        self.heads = Float64Heads(model)
        self.beta, self.ref_quantile, self.ref_samples = beta, ref_quantile, ref_samples

    def _reference(self, m, h, obj: torch.Tensor) -> torch.Tensor:
        """The support threshold: the ``ref_quantile`` of the log prior over ``ref_samples`` seeded prior samples."""
        with torch.no_grad():
            gen = torch.Generator().manual_seed(0)
            return torch.quantile(h.log_prior(m.sample_prior(obj, self.ref_samples, gen)[0]), self.ref_quantile)

    def bind(self, obj: torch.Tensor):
        m = self.heads.get()
        h = m.at_object(obj)
        ref = self._reference(m, h, obj)
        beta = self.beta

        def value(q: torch.Tensor) -> ObjectiveValue:
            u, lpr = h.uncertainty(q), h.log_prior(q)
            pen = beta * torch.clamp(lpr - ref, max=0.0)
            return ObjectiveValue(u["bald"] + pen, {"bald": u["bald"], "log_p_success": torch.log(u["p_success"]),
                                                    "log_prior": lpr, "support_penalty": pen})

        return value

    def numpy_terms(self, heads, obj: torch.Tensor):
        m = self.heads.get()
        ref, beta = float(self._reference(m, m.at_object(obj), obj)), self.beta

        def terms(logits: np.ndarray, log_prior: np.ndarray):
            b, d_logits = bald(logits)
            below = log_prior < ref
            return b + beta * np.minimum(log_prior - ref, 0.0), d_logits, np.where(below, beta, 0.0)

        return terms


class Bald:
    name = "bald"

    def __init__(self, arms) -> None:
        self.arms = arms
        self.objective = BaldObjective(arms.model)

    def query(self, obj: torch.Tensor, size: np.ndarray, seed: int, world_T_object=None) -> Query:
        t0 = time.perf_counter()
        with one_thread():
            r = self.arms.plan(obj, size, seed, self.objective, world_T_object=world_T_object)
        return result_query(self.name, r, float(r.value[0]), time.perf_counter() - t0)
