"""Parallel work behind one small protocol: an executor maps jobs to results, in job order.

An executor is a context manager that lives across calls: its workers are started once, each builds
one runner with ``factory()`` (a picklable callable) and keeps it (worlds compiled once per object),
and every ``map(jobs)`` yields ``runner.run(job)`` for each job in the order of ``jobs``. Results
never depend on the number of workers or the backend: every job carries its own seed. Two backends:
the local process pool (``LocalExecutor``, the default) and Ray actors (``ray_executor.RayExecutor``,
optional, for a cluster).

A job whose process dies (a crash in native code, the OOM killer) is isolated: after a worker died,
the first unfinished job runs again alone on fresh workers; if its process dies again, ``map``
yields a :class:`WorkerDied` for it and goes on with the next jobs (the caller records it as such,
never as a success). ``MAX_DEATHS_IN_A_ROW`` jobs dying in a row stop the run (something is wrong
with the machine, not with a job); the command can then be run again and resumes. With one local
worker the jobs run in the driver itself, so nothing survives a crash there: use two workers or Ray
where native crashes are expected.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import pickle
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from multiprocessing.connection import wait as ready
from typing import Any, Protocol

from activegrasp.errors import ParameterError, SimulationError
from activegrasp.threads import THREAD_VARS, blas_single_thread, single_thread_env

BACKENDS = ("local", "ray")
MAX_DEATHS_IN_A_ROW = 3


@dataclass(frozen=True)
class WorkerDied:
    """What ``map`` yields in place of the result of a job whose process died each time it ran (the
    second time alone)."""

    job: Any
    message: str = "the worker process running it died twice"


class TooManyDeaths(SimulationError):
    """Workers died on ``MAX_DEATHS_IN_A_ROW`` jobs in a row."""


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


_INTERRUPTED = threading.Event()


def install_sigint_handler() -> None:
    """Ctrl-C raises KeyboardInterrupt as usual, and is also remembered: an interrupt that Python
    delivers inside a finaliser is swallowed there ("Exception ignored in ..."), so every executor
    checks the flag between results and stops at that clean point instead of running on."""
    import signal

    def handler(signum, frame):
        _INTERRUPTED.set()
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)


def clear_interrupt() -> None:
    """Forget a remembered Ctrl-C (a caller that runs several commands in one process)."""
    _INTERRUPTED.clear()


def check_interrupt() -> None:
    if _INTERRUPTED.is_set():
        raise KeyboardInterrupt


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


# ---- worker side: every worker keeps the runners of the last few factories it was sent
RUNNERS_PER_WORKER = 4
_RUNNERS: OrderedDict[str, Runner] = OrderedDict()


def _init(parent: int) -> None:
    # one BLAS/OpenMP thread per worker: the workers already fill the cores. The variables are also
    # set when the process is spawned (single_thread_env), since a spawned worker may import numpy
    # before this runs (it re-imports the driver's main module)
    os.environ.update({k: "1" for k in THREAD_VARS if k not in os.environ})
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()


def runner_for(key: str, factory_blob: bytes) -> Runner:
    """This worker's runner of the factory pickled in ``factory_blob`` (built on first use, kept)."""
    runner = _RUNNERS.get(key)
    if runner is None:
        runner = pickle.loads(factory_blob)()  # our own driver pickled it: a factory, never user data
        _RUNNERS[key] = runner
        while len(_RUNNERS) > RUNNERS_PER_WORKER:
            _RUNNERS.popitem(last=False)
    else:
        _RUNNERS.move_to_end(key)
    return runner


def _run(key: str, factory_blob: bytes, job: Any) -> Any:
    return runner_for(key, factory_blob).run(job)


def pickled_factory(factory: Callable[[], Runner]) -> tuple[str, bytes]:
    """(key, bytes) of a factory: equal factories (same class, same configuration) share a key, so
    a worker that already built that runner reuses it."""
    blob = pickle.dumps(factory)
    return hashlib.blake2b(blob, digest_size=16).hexdigest(), blob


# ---- driver side: one pool per worker count, alive for the whole process
_POOLS: dict[int, ProcessPoolExecutor] = {}


def _pool(workers: int) -> ProcessPoolExecutor:
    pool = _POOLS.get(workers)
    if pool is None:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=_init,
                                   initargs=(os.getpid(),))
        _POOLS[workers] = pool
    return pool


def _stop(pool: ProcessPoolExecutor, grace_s: float) -> None:
    """Shut ``pool`` down and make sure its processes are gone: a worker that has not exited after
    ``grace_s`` seconds is killed. Left to itself, a shut-down pool can wait forever on a worker that
    is blocked writing a result no one reads any more, and the interpreter's exit joins that wait
    (seen as a rare hang after a worker died)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # no public handle on them
    pool.shutdown(wait=False, cancel_futures=True)
    # sentinels only, never join() or exitcode: the pool's own thread reaps these processes
    alive = {p.sentinel: p for p in procs if not ready([p.sentinel], timeout=0)}
    deadline = time.monotonic() + grace_s
    while alive and time.monotonic() < deadline:
        for s in ready(list(alive), timeout=max(0.0, deadline - time.monotonic())):
            alive.pop(s)
    for p in alive.values():
        p.kill()


def _drop_pool(workers: int, grace_s: float = 0.0) -> None:
    pool = _POOLS.pop(workers, None)
    if pool is not None:
        _stop(pool, grace_s)


EXIT_GRACE_S = 10.0  # how long a busy worker may go on at exit before it is killed: its result is lost anyway


def close_pools(grace_s: float | None = None) -> None:
    """Shut every worker pool down, killing workers still busy after ``grace_s`` seconds (default
    ``EXIT_GRACE_S``); also done when the interpreter exits."""
    for w in list(_POOLS):
        _drop_pool(w, EXIT_GRACE_S if grace_s is None else grace_s)


# before the interpreter joins the pools' own threads (concurrent.futures registers that join the
# same way, earlier, and these run last-registered first); atexit would run only after that join
getattr(threading, "_register_atexit", atexit.register)(close_pools)


class LocalExecutor:
    """``workers`` spawned processes on this machine; with one worker the jobs run in this process
    (on ``runner`` when one is given, so its warm state is reused).

    The processes outlive the executor: one pool per worker count serves every executor of this
    process (an experiment's collections and evaluations start their workers once), and each worker
    keeps the runners of its last ``RUNNERS_PER_WORKER`` factories. A pool whose worker died is
    replaced and the unfinished jobs run again on the new one (results do not change: every job
    carries its seed)."""

    def __init__(self, factory: Callable[[], Runner], workers: int = 1, runner: Runner | None = None) -> None:
        if not isinstance(workers, int) or workers < 1:
            raise ParameterError("workers", f"must be a positive integer, got {workers!r}")
        self.factory = factory
        self.workers = workers
        self._runner = runner
        self._entered = False
        self.restarts = 0  # pools replaced after a worker died, over this executor's life

    def __enter__(self) -> LocalExecutor:
        if self.workers > 1:
            self._key, self._blob = pickled_factory(self.factory)
            _pool(self.workers)  # workers start now, while the caller prepares its first jobs
        elif self._runner is None:
            self._runner = self.factory()
        self._entered = True
        return self

    def __exit__(self, *exc: object) -> None:
        self._entered = False

    def map(self, jobs: Iterable[Any]) -> Iterator[Any]:
        if not self._entered:
            raise RuntimeError("use the executor inside a with block")
        jobs = list(jobs)
        if self.workers == 1:  # here, one job at a time, with BLAS on one thread (measured faster)
            for job in jobs:
                check_interrupt()
                with blas_single_thread():
                    result = self._runner.run(job)
                yield result
            return
        done = 0
        alone = False  # after a worker died: the first unfinished job runs by itself
        deaths = 0  # jobs in a row whose process died alone
        broken_at_submit = 0  # pools found broken before this map's jobs reached them, in a row
        while done < len(jobs):
            futures, submitting = [], True
            try:
                # submission inside the recovery: a pool that broke while idle (a worker killed between two
                # maps) raises BrokenProcessPool here, at submit, and is replaced like one that broke mid-map
                with single_thread_env():  # the pool spawns its processes inside submit: they inherit this
                    pool = _pool(self.workers)
                    for job in jobs[done:done + 1 if alone else len(jobs)]:
                        futures.append(pool.submit(_run, self._key, self._blob, job))
                submitting, broken_at_submit = False, 0
                for f in futures:
                    result = f.result()
                    check_interrupt()
                    done += 1
                    deaths = 0
                    yield result
                alone = False
            except BrokenProcessPool:
                _drop_pool(self.workers)
                self.restarts += 1
                if submitting:  # it broke before these jobs ran (a worker died while idle): not their fault
                    broken_at_submit += 1
                    if broken_at_submit >= MAX_DEATHS_IN_A_ROW:
                        raise TooManyDeaths(f"new worker pools broke {broken_at_submit} times before a job ran; giving up") from None
                    continue
                if alone:  # it ran by itself and its process died again: that job kills its worker
                    deaths += 1
                    if deaths >= MAX_DEATHS_IN_A_ROW:
                        raise TooManyDeaths(f"worker processes died on {deaths} jobs in a row; giving up "
                                            "(run the command again to resume)") from None
                    done += 1
                    alone = False
                    yield WorkerDied(jobs[done - 1])
                else:
                    alone = True
            finally:
                for f in futures:
                    f.cancel()
