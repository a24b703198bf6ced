"""The MAP planner's settings, apart from the planner so that commands that only carry them (the
heuristic's evaluation, the CLI) do not import torch."""

from __future__ import annotations

import math
from dataclasses import dataclass

from activegrasp.errors import ParameterError

__all__ = ["MapConfig", "default_planner", "PLANNER_FIELDS"]


@dataclass(frozen=True)
class MapConfig:
    prior_weight: float = 0.5
    n_starts: int = 16
    max_iter: int = 40
    position_margin: float = 0.15
    max_replans: int = 5
    pessimism: float = 0.0
    """kappa of the lower confidence bound sigmoid(mean l_k - kappa std l_k) over an ensemble's
    member logits; 0: its predictive mean (for one network: the paper's objective)."""
    n_candidates: int = 0
    """prior samples scored, unoptimised, beside the ``n_starts`` optimised ones (best-of-N)."""
    start_pool: int = 0
    """prior samples drawn and ranked by the objective before the refinement, the best ``n_starts`` of them
    optimised (a sampler ranked by its evaluator, then L-BFGS-B); 0 (or at most ``n_starts``): the first
    ``n_starts`` samples, as the paper."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.prior_weight) and self.prior_weight >= 0):
            raise ParameterError("prior_weight", f"must be a finite number >= 0, got {self.prior_weight}")
        if not (math.isfinite(self.pessimism) and self.pessimism >= 0):
            raise ParameterError("pessimism", f"must be a finite number >= 0, got {self.pessimism}")
        for k in ("max_iter", "max_replans"):
            if getattr(self, k) < 1:
                raise ParameterError(k, f"must be a positive integer, got {getattr(self, k)}")
        for k in ("n_starts", "n_candidates", "start_pool"):
            if not isinstance(getattr(self, k), int) or getattr(self, k) < 0:
                raise ParameterError(k, f"must be an integer >= 0, got {getattr(self, k)!r}")
        if self.n_starts + self.n_candidates < 1:
            raise ParameterError("n_starts", "and n_candidates are both 0: nothing to plan from")
        if not (math.isfinite(self.position_margin) and self.position_margin > 0):
            raise ParameterError("position_margin", f"must be a positive number, got {self.position_margin}")


PLANNER_FIELDS = ("prior_weight", "n_starts", "max_iter", "position_margin", "max_replans", "pessimism", "n_candidates",
                  "start_pool")


def default_planner(n_members: int) -> dict:
    """The planner settings a checkpoint records when its maker names none: the default recipe's for an
    ensemble (its members' lower confidence bound, kappa 1), the paper's for one network (the mean)."""
    return {"pessimism": 1.0 if n_members > 1 else 0.0}

