"""The Ray backend of the executor protocol (``--backend ray``): long-lived actors on a Ray cluster.

Each actor builds its runner with the same ``factory()`` as the local pool's workers and keeps it
(worlds compiled once per object, not per task); like the local workers, the actors outlive one
executor (they serve every executor of the Ray session, keeping the runners of their last few
factories). Jobs travel in batches, at most two in flight per actor, so the round trip is hidden
behind work. An actor that dies (its process killed, its node lost) is replaced by a fresh one and
the jobs of its batches run again, one at a time on an otherwise idle actor, so that a job that kills
its actor twice is found and yielded as a ``WorkerDied`` (see ``executor``); the results do not
change, since every job carries its own seed.
Results are yielded in job order, as soon as the prefix is done.

``ray`` is an optional dependency (``pip install 'activegrasp[ray]'``), imported only here.
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from activegrasp.errors import InputError, ParameterError
from activegrasp.pipeline.executor import (
    MAX_DEATHS_IN_A_ROW,
    TooManyDeaths,
    WorkerDied,
    check_interrupt,
)

MAX_BATCH = 16
IN_FLIGHT_PER_ACTOR = 2


def _ray():
    try:
        import ray
    except ImportError:
        raise InputError("--backend ray needs Ray: pip install 'activegrasp[ray]'") from None
    return ray


class _RunnerActor:
    """A worker of the Ray session: the runners of its last few factories (``runner_for``)."""

    def __init__(self) -> None:
        from activegrasp.pipeline.executor import _init

        _init(os.getppid())

    def run_batch(self, key: str, factory_blob: bytes, jobs: list) -> list:
        from activegrasp.pipeline.executor import runner_for

        runner = runner_for(key, factory_blob)
        return [runner.run(job) for job in jobs]

    def pid(self) -> int:
        return os.getpid()


_ACTORS: dict[int, list] = {}  # worker count -> actors of the current Ray session


def _actor_class(num_gpus: float):
    """The actor of one CPU. Ray starts workers at niceness 15 (measured 2.6x slower trials on a busy
    2-core machine); simulation workers are the job, so they run at the driver's priority."""
    return _ray().remote(num_cpus=1, num_gpus=num_gpus, max_restarts=0, max_task_retries=0,
                         runtime_env={"env_vars": {"RAY_worker_niceness": "0"}})(_RunnerActor)


def _actors(workers: int, num_gpus: float) -> list:
    actors = _ACTORS.get(workers)
    if actors is None:
        cls = _actor_class(num_gpus)
        actors = _ACTORS[workers] = [cls.remote() for _ in range(workers)]
    return actors


def stop_ray() -> None:
    """Disconnect from Ray (a private instance stops); the actors go with it."""
    _ACTORS.clear()
    _ray().shutdown()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def start_ray(workers: int, address: str | None) -> bool:
    """Connect to Ray unless already connected: ``address`` None starts a private instance of
    ``workers`` CPUs bound to 127.0.0.1, else join the cluster there. True when this call connected."""
    ray = _ray()
    if ray.is_initialized():
        return False
    kwargs = dict(include_dashboard=False, log_to_driver=False, logging_level="ERROR", configure_logging=True)
    try:
        if address is None:
            ray.init(num_cpus=workers, _node_ip_address="127.0.0.1", **kwargs)
        else:
            ray.init(address=address, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = "a local Ray instance" if address is None else f"the Ray cluster at {address!r}"
        raise InputError(f"could not start or join {where}: {_first_line(exc)}") from None
    return True


def batch_size_for(n_jobs: int, workers: int) -> int:
    """About four batches per actor (to balance uneven jobs), at most ``MAX_BATCH`` jobs each."""
    return max(1, min(MAX_BATCH, math.ceil(n_jobs / (4 * workers))))


class RayExecutor:
    """``workers`` Ray actors of one CPU each. ``address`` None starts a private Ray instance bound to
    127.0.0.1 (shut down on exit); ``"auto"`` or ``host:port`` joins a running cluster (left running)."""

    def __init__(self, factory: Callable[[], Any], workers: int = 1, address: str | None = None,
                 batch_size: int | None = None, num_gpus: float = 0.0) -> None:
        if not isinstance(workers, int) or workers < 1:
            raise ParameterError("workers", f"must be a positive integer, got {workers!r}")
        if batch_size is not None and (not isinstance(batch_size, int) or batch_size < 1):
            raise ParameterError("batch_size", f"must be a positive integer, got {batch_size!r}")
        self.factory = factory
        self.workers = workers
        self.address = address
        self.batch_size = batch_size
        self.num_gpus = num_gpus
        self._actors: list = []
        self._started_ray = False
        self.restarts = 0  # actors replaced after dying, over the executor's life

    def __enter__(self) -> RayExecutor:
        from activegrasp.pipeline.executor import pickled_factory

        self._started_ray = start_ray(self.workers, self.address)
        self._key, self._blob = pickled_factory(self.factory)
        self._actors = _actors(self.workers, self.num_gpus)
        return self

    def __exit__(self, *exc: object) -> None:
        self._actors = []
        if self._started_ray:
            stop_ray()
            self._started_ray = False

    def actor_pids(self) -> list[int]:
        """Process ids of the live actors (the tests kill one)."""
        ray = _ray()
        return ray.get([a.pid.remote() for a in self._actors])

    def map(self, jobs: Iterable[Any]) -> Iterator[Any]:
        if not self._actors:
            raise RuntimeError("use the executor inside a with block")
        ray = _ray()
        from ray.exceptions import RayActorError  # ActorDiedError, ActorUnavailableError

        jobs = list(jobs)
        size = self.batch_size or batch_size_for(len(jobs), self.workers)
        batches = [(lo, min(lo + size, len(jobs))) for lo in range(0, len(jobs), size)]
        # a unit is a job range; one whose actor died is split into single jobs that run alone on an
        # actor (so a death is that job's), and a single job that dies alone twice is a WorkerDied
        todo = deque((lo, hi, False) for lo, hi in batches)
        tries: dict[int, int] = {}
        out: list = [None] * len(jobs)
        missing = len(jobs)
        ready_upto = 0  # jobs [0, ready_upto) have their result
        have = [False] * len(jobs)
        running: dict[Any, tuple[int, int, bool, int]] = {}  # object ref -> (lo, hi, alone, actor slot)
        load = [0] * len(self._actors)
        died: set[int] = set()
        while missing:
            while todo:  # keep every actor fed; a unit to isolate goes only to an idle actor
                lo, hi, alone = todo[0]
                slot = min(range(len(load)), key=load.__getitem__)
                if load[slot] >= (1 if alone else IN_FLIGHT_PER_ACTOR):
                    break
                todo.popleft()
                running[self._actors[slot].run_batch.remote(self._key, self._blob, jobs[lo:hi])] = (lo, hi, alone, slot)
                load[slot] += 1
            ready, _ = ray.wait(list(running), num_returns=1)
            lo, hi, alone, slot = running.pop(ready[0])
            load[slot] -= 1
            try:
                results = ray.get(ready[0])
            except RayActorError:
                self._replace(slot, running, todo, load)
                if hi - lo > 1 or not alone:
                    todo.extendleft((i, i + 1, True) for i in reversed(range(lo, hi)))
                    continue
                tries[lo] = tries.get(lo, 0) + 1
                if tries[lo] < 2:
                    todo.appendleft((lo, hi, True))
                    continue
                died.add(lo)
                run_lo, run_hi = lo, lo + 1  # the run of consecutive jobs (in job order) that died
                while run_lo - 1 in died:
                    run_lo -= 1
                while run_hi in died:
                    run_hi += 1
                if run_hi - run_lo >= MAX_DEATHS_IN_A_ROW:
                    raise TooManyDeaths(f"Ray actors died on {run_hi - run_lo} jobs in a row; giving up "
                                        "(run the command again to resume)") from None
                results = [WorkerDied(jobs[lo])]
            out[lo:hi] = results
            for i in range(lo, hi):
                have[i] = True
            missing -= hi - lo
            while ready_upto < len(jobs) and have[ready_upto]:
                check_interrupt()
                yield out[ready_upto]
                out[ready_upto] = None
                ready_upto += 1

    def _replace(self, slot: int, running: dict, todo: deque, load: list) -> None:
        """The actor in ``slot`` died: a fresh one takes its place; its other batches run again."""
        ray = _ray()
        dead = self._actors[slot]
        for ref, unit in list(running.items()):
            if unit[3] == slot:
                running.pop(ref)
                todo.appendleft(unit[:3])
        ray.kill(dead)
        self._actors[slot] = _actor_class(self.num_gpus).remote()  # self._actors is the session's list: later executors get the new one
        load[slot] = 0
        self.restarts += 1
