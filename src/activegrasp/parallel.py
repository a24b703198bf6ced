"""Ordered parallel map over jobs in spawned worker processes (used by collect and evaluate).

Each worker builds one runner (``factory()``, a picklable callable) and runs ``runner.run(job)``;
results come back in job order, so what is written does not depend on the number of workers.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any

_RUNNER: Any = None
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _init(factory: Callable[[], Any]) -> None:
    global _RUNNER
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    _RUNNER = factory()


def _run(job: Any) -> Any:
    return _RUNNER.run(job)


def ordered_map(factory: Callable[[], Any], jobs: Iterable[Any], workers: int, runner: Any = None) -> Iterator[Any]:
    """Yield ``runner.run(job)`` for each job, in order. With one worker the jobs run here, in this
    process, on ``runner`` (or a runner made by ``factory``)."""
    jobs = list(jobs)
    if workers <= 1 or len(jobs) <= 1:
        r = runner if runner is not None else factory()
        for job in jobs:
            yield r.run(job)
        return
    # one BLAS thread per worker: the workers already fill the cores, and spinning BLAS threads of
    # several processes on the same cores cost more than they give (measured: 60% more CPU time)
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS if saved[k] is None})
    try:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=_init, initargs=(factory,)) as ex:
            try:
                yield from ex.map(_run, jobs, chunksize=1)
            except BaseException:
                ex.shutdown(wait=False, cancel_futures=True)
                raise
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
