"""The next round's scenes observed while the driver learns from this one.

A query's scene is seeded by its index, not by the model, so the scenes of round r + 1 can be settled and
seen by the oracle's workers while the driver records round r and updates the heads (an update is 27 % of
a paper-scale active run's wall time, the observations 22 %, and the workers idle through the update). The
records do not change: the same jobs give the same observations whenever they run. Only an oracle whose
work runs outside the driver (``oracle.parallel``: worker processes or Ray) observes ahead; in the driver
it would only take turns with the update.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any


class ObservationsAhead:
    """One background ``oracle.observe(jobs)`` at a time: :meth:`start` it, :meth:`take` its result (None when
    it was not started for these jobs), :meth:`close` at the end (waits for it)."""

    def __init__(self, oracle, enabled: bool = True) -> None:
        self.oracle = oracle
        self.enabled = enabled and bool(getattr(oracle, "parallel", False))
        self._thread: threading.Thread | None = None
        self._jobs: list = []
        self._result: list | None = None
        self._error: BaseException | None = None

    def start(self, jobs: Sequence[Any]) -> None:
        if not self.enabled or not jobs:
            return
        self.close()
        self._jobs, self._result, self._error = list(jobs), None, None

        def observe() -> None:
            try:
                self._result = list(self.oracle.observe(self._jobs))
            except BaseException as exc:  # noqa: BLE001 - handed to the driver in take()
                self._error = exc

        self._thread = threading.Thread(target=observe, name="observe-ahead", daemon=True)
        self._thread.start()

    def take(self, jobs: Sequence[Any]) -> list | None:
        """The observations of ``jobs`` if they were started, after waiting for them; its error if it raised."""
        if self._thread is None:
            return None
        self._thread.join()
        self._thread = None
        if list(jobs) != self._jobs:
            return None
        if self._error is not None:
            raise self._error
        return self._result

    def close(self) -> None:
        if self._thread is not None:
            self._thread.join()
            self._thread = None
