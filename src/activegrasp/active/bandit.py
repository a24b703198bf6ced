"""Choosing the arm of each query: UCB1 (the paper's), and baselines for ablations.

UCB1: play each arm once, then ``argmax_i mean_i + c sqrt(ln t / n_i)`` with t the pulls so far
(c = sqrt(2), the authors' value). Baselines: ``round-robin``, ``random`` (uniform, seeded per
decision), each arm of the registry alone, and the fixed mixture ``uncertainty+success`` (three
max-uncertainty queries, then one of the planner's own grasps, in turn). The state is the pull counts and reward sums, so a
bandit is rebuilt exactly by replaying the stored (arm, reward) history.

Delayed rewards (a reward known only once the round's labels are in): ``pend(arm)`` records a pull
whose reward is still to come; it counts in n_i and t (so one round does not pull one arm 16 times
on stale scores) and ``update`` settles it. An arm pulled but not yet rewarded scores with the mean
of all rewards so far.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from activegrasp.active import registry
from activegrasp.errors import ParameterError
from activegrasp.rng import child_seed

STRATEGIES = registry.strategies()
"""The strategies of the arms registered at import (``registry.strategies()`` has later ones too)."""
_KEY_RANDOM = 0x0BA4D17


@dataclass
class Bandit:
    strategy: str = "ucb"
    c: float = math.sqrt(2)
    seed: int = 0
    arms: tuple[str, ...] = registry.PAPER_ARMS
    counts: dict[str, int] = field(default_factory=dict)
    sums: dict[str, float] = field(default_factory=dict)
    pending: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.strategy not in registry.strategies():
            raise ParameterError("strategy", f"must be one of {', '.join(registry.strategies())}, got {self.strategy!r}")
        missing = [a for a in registry.arms_played(self.strategy) if a not in self.arms]
        if missing:
            raise ParameterError("strategy", f"{self.strategy!r} plays {', '.join(missing)}, which is not one of this run's arms "
                                             f"({', '.join(self.arms)})")
        if not (math.isfinite(self.c) and self.c >= 0):
            raise ParameterError("ucb_c", f"must be a finite number >= 0, got {self.c}")
        for a in self.arms:
            self.counts.setdefault(a, 0)
            self.sums.setdefault(a, 0.0)
            self.pending.setdefault(a, 0)

    @property
    def t(self) -> int:
        """Pulls so far (rewarded or pending)."""
        return sum(self.counts.values()) + sum(self.pending.values())

    def mean(self, arm: str) -> float:
        return self.sums[arm] / self.counts[arm] if self.counts[arm] else float("nan")

    def _mean_or_overall(self, arm: str) -> float:
        if self.counts[arm]:
            return self.mean(arm)
        n = sum(self.counts.values())
        return sum(self.sums.values()) / n if n else 0.5

    def scores(self) -> dict[str, float]:
        """The UCB score of each arm now (inf for an arm not yet played)."""
        t = self.t
        return {a: (self._mean_or_overall(a) + self.c * math.sqrt(math.log(t) / n)) if (n := self.counts[a] + self.pending[a])
                else math.inf for a in self.arms}

    def select(self) -> str:
        """The arm of the next pull."""
        alone = registry.arm_alone(self.strategy)
        if alone is not None:
            return alone
        if self.strategy in registry.MIXED:  # each arm of the mixture in turn, for its count of pulls
            cycle = [a for a, n in registry.MIXED[self.strategy] for _ in range(n)]
            return cycle[self.t % len(cycle)]
        if self.strategy == "round-robin":
            return self.arms[self.t % len(self.arms)]
        if self.strategy == "random":
            rng = np.random.default_rng(child_seed(self.seed, _KEY_RANDOM, self.t))
            return self.arms[int(rng.integers(len(self.arms)))]
        s = self.scores()
        return max(self.arms, key=lambda a: s[a])  # ties: the first arm in order

    def pend(self, arm: str) -> None:
        """A pull of ``arm`` whose reward comes later (see the module's note)."""
        if arm not in self.counts:
            raise ParameterError("arm", f"must be one of {', '.join(self.arms)}, got {arm!r}")
        self.pending[arm] += 1

    def update(self, arm: str, reward: float) -> None:
        """The reward of a pull (of a pending one when ``arm`` has one)."""
        if arm not in self.counts:
            raise ParameterError("arm", f"must be one of {', '.join(self.arms)}, got {arm!r}")
        if not math.isfinite(reward):
            raise ParameterError("reward", f"must be finite, got {reward}")
        if self.pending[arm]:
            self.pending[arm] -= 1
        self.counts[arm] += 1
        self.sums[arm] += float(reward)

    def summary(self) -> dict[str, dict]:
        return {a: {"pulls": self.counts[a], "mean_reward": self.mean(a) if self.counts[a] else None} for a in self.arms}
