"""Choosing the arm of each query: UCB1 (the paper's), and baselines for ablations.

UCB1: play each arm once, then ``argmax_i mean_i + c sqrt(ln t / n_i)`` with t the pulls so far
(c = sqrt(2), the authors' value). Baselines: ``round-robin``, ``random`` (uniform, seeded per
decision) and each arm alone. The state is the pull counts and reward sums, so a bandit is rebuilt
exactly by replaying the stored (arm, reward) history.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from activegrasp.active.arms import ARMS
from activegrasp.errors import ParameterError
from activegrasp.rng import child_seed

STRATEGIES = ("ucb", "round-robin", "random", "success", "uncertainty", "explore")
_SINGLE = {"success": "max_success", "uncertainty": "max_uncertainty", "explore": "explore"}
_KEY_RANDOM = 0x0BA4D17


@dataclass
class Bandit:
    strategy: str = "ucb"
    c: float = math.sqrt(2)
    seed: int = 0
    arms: tuple[str, ...] = ARMS
    counts: dict[str, int] = field(default_factory=dict)
    sums: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ParameterError("strategy", f"must be one of {', '.join(STRATEGIES)}, got {self.strategy!r}")
        if not (math.isfinite(self.c) and self.c >= 0):
            raise ParameterError("ucb_c", f"must be a finite number >= 0, got {self.c}")
        for a in self.arms:
            self.counts.setdefault(a, 0)
            self.sums.setdefault(a, 0.0)

    @property
    def t(self) -> int:
        """Pulls so far."""
        return sum(self.counts.values())

    def mean(self, arm: str) -> float:
        return self.sums[arm] / self.counts[arm] if self.counts[arm] else float("nan")

    def scores(self) -> dict[str, float]:
        """The UCB score of each arm now (inf for an arm not yet played)."""
        t = self.t
        return {a: (self.mean(a) + self.c * math.sqrt(math.log(t) / n)) if (n := self.counts[a]) else math.inf
                for a in self.arms}

    def select(self) -> str:
        """The arm of the next pull."""
        if self.strategy in _SINGLE:
            return _SINGLE[self.strategy]
        if self.strategy == "round-robin":
            return self.arms[self.t % len(self.arms)]
        if self.strategy == "random":
            rng = np.random.default_rng(child_seed(self.seed, _KEY_RANDOM, self.t))
            return self.arms[int(rng.integers(len(self.arms)))]
        s = self.scores()
        return max(self.arms, key=lambda a: s[a])  # ties: the first arm in order

    def update(self, arm: str, reward: float) -> None:
        if arm not in self.counts:
            raise ParameterError("arm", f"must be one of {', '.join(self.arms)}, got {arm!r}")
        if not math.isfinite(reward):
            raise ParameterError("reward", f"must be finite, got {reward}")
        self.counts[arm] += 1
        self.sums[arm] += float(reward)

    def summary(self) -> dict[str, dict]:
        return {a: {"pulls": self.counts[a], "mean_reward": self.mean(a) if self.counts[a] else None} for a in self.arms}
