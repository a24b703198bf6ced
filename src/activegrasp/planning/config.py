"""The MAP planner's settings, apart from the planner so that commands that only carry them (the
heuristic's evaluation, the CLI) do not import torch."""

from __future__ import annotations

import math
from dataclasses import dataclass

from activegrasp.errors import ParameterError

__all__ = ["MapConfig"]


@dataclass(frozen=True)
class MapConfig:
    prior_weight: float = 0.5
    n_starts: int = 16
    max_iter: int = 40
    position_margin: float = 0.15
    max_replans: int = 5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.prior_weight) and self.prior_weight >= 0):
            raise ParameterError("prior_weight", f"must be a finite number >= 0, got {self.prior_weight}")
        for k in ("n_starts", "max_iter", "max_replans"):
            if getattr(self, k) < 1:
                raise ParameterError(k, f"must be a positive integer, got {getattr(self, k)}")
        if not (math.isfinite(self.position_margin) and self.position_margin > 0):
            raise ParameterError("position_margin", f"must be a positive number, got {self.position_margin}")
