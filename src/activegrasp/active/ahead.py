"""Work of the next round done while the driver learns from this one.

*Observations ahead* (every parallel oracle). A query's scene is seeded by its index, not by the model, so the
scenes of round r + 1 can be settled and seen by the oracle's workers while the driver records round r and
updates the heads (an update is 27 % of a paper-scale active run's wall time, the observations 22 %, and the
workers idle through the update). The records do not change: the same jobs give the same observations whenever
they run. Only an oracle whose work runs outside the driver (``oracle.parallel``: worker processes or Ray)
observes ahead; in the driver it would only take turns with the update.

*Plans ahead* (recipe ``plan_ahead``). Algorithm 1 is a chain: round r + 1's queries are planned with the model
that round r's update made, so the workers wait through every update and the driver waits while they plan. With
``plan_ahead`` round r + 1 is planned with the model *before* round r's update (a copy held for it), in a thread of
the driver that has the workers observe the round's scenes, picks its arms and has the workers plan its queries,
while the driver's main thread runs the update. It is another algorithm, one update staler: its records differ
from the chain's (benchmarks/plan_ahead.py measures it against the chain), but they do not depend on timing or on
the worker count, and a resumed run plans its round with the same model, read from the checkpoint before the last.
Only for rewards paid with the labels (a round's arms are picked before any of its queries is planned, from the
rounds before), which the recipe checks.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any


class Ahead:
    """One piece of background work at a time, named by a key: :meth:`start` it, :meth:`take` its result (None
    when none was started for that key), :meth:`close` at the end (waits for it)."""

    def __init__(self) -> None:
        self._thread: threading.Thread | None = None
        self._key: Any = None
        self._result: Any = None
        self._error: BaseException | None = None

    def start(self, key: Any, work: Callable[[], Any], name: str = "ahead") -> None:
        self.close()
        self._key, self._result, self._error = key, None, None

        def run() -> None:
            try:
                self._result = work()
            except BaseException as exc:  # noqa: BLE001 - handed to the driver in take()
                self._error = exc

        self._thread = threading.Thread(target=run, name=name, daemon=True)
        self._thread.start()

    def take(self, key: Any) -> Any:
        """The result of the work started for ``key``, after waiting for it (its error raised here); None if none was."""
        if self._thread is None:
            return None
        self.close()
        if key != self._key:
            return None
        if self._error is not None:
            raise self._error
        return self._result

    def close(self) -> None:
        if self._thread is not None:
            self._thread.join()
            self._thread = None


class ObservationsAhead(Ahead):
    """One background ``oracle.observe(jobs)`` at a time, for a parallel oracle (else nothing is started)."""

    def __init__(self, oracle, enabled: bool = True) -> None:
        super().__init__()
        self.oracle = oracle
        self.enabled = enabled and bool(getattr(oracle, "parallel", False))

    def start(self, jobs: Sequence[Any]) -> None:  # type: ignore[override]
        if self.enabled and jobs:
            jobs = list(jobs)
            super().start(jobs, lambda: list(self.oracle.observe(jobs)), name="observe-ahead")

    def take(self, jobs: Sequence[Any]) -> list | None:  # type: ignore[override]
        return super().take(list(jobs))
