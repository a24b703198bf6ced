"""Where a stage's wall time goes: named parts (simulation, perception, planning, training, saving) summed
with ``time.perf_counter``. One small accumulator, since the stages' parts are interleaved in loops that
a profiler would report per function, not per part."""

from __future__ import annotations

import contextlib
import time
from collections import defaultdict

PARTS = ("simulation", "perception", "planning", "training", "saving")


class PartTimes:
    """Seconds per part; ``with times("planning"): ...`` adds the block's wall time to that part."""

    def __init__(self) -> None:
        self.seconds: defaultdict[str, float] = defaultdict(float)

    @contextlib.contextmanager
    def __call__(self, part: str):
        if part not in PARTS:
            raise ValueError(f"unknown time part {part!r}; known: {', '.join(PARTS)}")
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[part] += time.perf_counter() - t0

    def add(self, part: str, seconds: float) -> None:
        self.seconds[part] += float(seconds)

    def as_dict(self) -> dict[str, float]:
        return {p: round(self.seconds[p], 2) for p in PARTS if p in self.seconds}
