"""Parallel work behind one small protocol: an executor maps jobs to results, in job order.

An executor is a context manager that lives across calls: its workers are started once, each builds
one runner with ``factory()`` (a picklable callable) and keeps it (worlds compiled once per object),
and every ``map(jobs)`` yields ``runner.run(job)`` for each job in the order of ``jobs``. Results
never depend on the number of workers or the backend: every job carries its own seed. Two backends:
the local process pool (``LocalExecutor``, the default) and Ray actors (``ray_executor.RayExecutor``,
optional, for a cluster).
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any, Protocol

from activegrasp.errors import ParameterError

_RUNNER: Any = None
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Backend:
    """Where the workers run: ``local`` processes, or ``ray`` actors (``ray_address`` None starts a
    private Ray instance on this machine only; ``auto`` or ``host:port`` joins a running cluster)."""

    name: str = "local"
    ray_address: str | None = None

    def __post_init__(self) -> None:
        if self.name not in BACKENDS:
            raise ParameterError("backend", f"must be one of {', '.join(BACKENDS)}, got {self.name!r}")
        if self.ray_address is not None and (self.name != "ray" or not isinstance(self.ray_address, str)
                                             or not self.ray_address.strip()):
            raise ParameterError("ray_address", "is for --backend ray: auto or host:port")

    @classmethod
    def of(cls, backend: Backend | str | None) -> Backend:
        return backend if isinstance(backend, Backend) else cls(backend or "local")


class Runner(Protocol):
    def run(self, job: Any) -> Any: ...


class Executor(Protocol):
    """Runs jobs on runners made by one factory; a context manager that lives across ``map`` calls."""

    workers: int

    def __enter__(self) -> Executor: ...

    def __exit__(self, *exc: object) -> None: ...

    def map(self, jobs: Iterable[Any]) -> Iterator[Any]:
        """``runner.run(job)`` for each job, yielded in job order."""
        ...


def _exit_with_parent(parent: int) -> None:
    """A worker whose driver died (SIGKILL leaves no one to shut the pool down) exits too."""
    while True:
        time.sleep(1.0)
        if os.getppid() != parent:
            os._exit(0)


def _init(factory: Callable[[], Runner], parent: int) -> None:
    global _RUNNER
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()
    _RUNNER = factory()


def _run(job: Any) -> Any:
    return _RUNNER.run(job)


class LocalExecutor:
    """``workers`` spawned processes on this machine; with one worker the jobs run in this process
    (on ``runner`` when one is given, so its warm state is reused)."""

    def __init__(self, factory: Callable[[], Runner], workers: int = 1, runner: Runner | None = None) -> None:
        if not isinstance(workers, int) or workers < 1:
            raise ParameterError("workers", f"must be a positive integer, got {workers!r}")
        self.factory = factory
        self.workers = workers
        self._runner = runner
        self._pool: ProcessPoolExecutor | None = None
        self._saved_env: dict[str, str | None] = {}

    def __enter__(self) -> LocalExecutor:
        if self.workers > 1:
            # one BLAS/OpenMP thread per worker (torch reads OMP_NUM_THREADS too): the workers already
            # fill the cores, and spinning threads of several processes on them cost more than they give
            self._saved_env = {k: os.environ.get(k) for k in THREAD_VARS}
            os.environ.update({k: "1" for k in THREAD_VARS if self._saved_env[k] is None})
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=get_context("spawn"),
                                             initializer=_init, initargs=(self.factory, os.getpid()))
        elif self._runner is None:
            self._runner = self.factory()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=exc[0] is None, cancel_futures=True)
            self._pool = None
            for k, v in self._saved_env.items():
                if v is None:
                    os.environ.pop(k, None)

    def map(self, jobs: Iterable[Any]) -> Iterator[Any]:
        jobs = list(jobs)
        if self._pool is None:
            if self._runner is None:
                raise RuntimeError("use the executor inside a with block")
            for job in jobs:
                yield self._runner.run(job)
            return
        yield from self._pool.map(_run, jobs, chunksize=1)


def make_executor(factory: Callable[[], Runner], workers: int = 1, backend: Backend | str | None = "local",
                  runner: Runner | None = None, gpu: bool = False) -> Executor:
    """The executor of ``backend`` (``local`` or ``ray``, a name or a ``Backend``). ``gpu``: the runners
    use CUDA (Ray actors then share one GPU's worth, 1/workers each; local workers see every GPU)."""
    backend = Backend.of(backend)
    if backend.name == "ray":
        from activegrasp.pipeline.ray_executor import RayExecutor

        return RayExecutor(factory, workers, backend.ray_address, num_gpus=1.0 / workers if gpu else 0.0)
    return LocalExecutor(factory, workers, runner)


@contextlib.contextmanager
def backend_session(backend: Backend | str | None, workers: int):
    """Hold the backend's connection across many executors (one Ray start for a whole experiment)."""
    backend = Backend.of(backend)
    if backend.name != "ray":
        yield
        return
    from activegrasp.pipeline import ray_executor

    started = ray_executor.start_ray(workers, backend.ray_address)
    try:
        yield
    finally:
        if started:
            ray_executor._ray().shutdown()
