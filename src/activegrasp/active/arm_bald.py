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


class BaldObjective:
    def __init__(self, model, beta: float = 0.1, ref_quantile: float = 0.1, ref_samples: int = 64) -> None:
        self.heads = Float64Heads(model)
        self.beta, self.ref_quantile, self.ref_samples = beta, ref_quantile, ref_samples

    def bind(self, obj: torch.Tensor):
        m = self.heads.get()
        h = m.at_object(obj)
        with torch.no_grad():
            gen = torch.Generator().manual_seed(0)
            ref = torch.quantile(h.log_prior(m.sample_prior(obj, self.ref_samples, gen)[0]), self.ref_quantile)
        beta = self.beta

        def value(q: torch.Tensor) -> ObjectiveValue:
            u, lpr = h.uncertainty(q), h.log_prior(q)
            pen = beta * torch.clamp(lpr - ref, max=0.0)
            return ObjectiveValue(u["bald"] + pen, {"bald": u["bald"], "log_p_success": torch.log(u["p_success"]),
                                                    "log_prior": lpr, "support_penalty": pen})

        return value


class Bald:
    name = "bald"

    def __init__(self, arms) -> None:
        self.arms = arms
        self.objective = BaldObjective(arms.model)

    def query(self, obj: torch.Tensor, size: np.ndarray, seed: int) -> Query:
        t0 = time.perf_counter()
        with one_thread():
            r = self.arms.map.plan(obj, size, seed, self.objective)
        return result_query(self.name, r, float(r.value[0]), time.perf_counter() - t0)
