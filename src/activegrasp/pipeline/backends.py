"""Which executor runs a batch of jobs: local processes (:mod:`activegrasp.pipeline.executor`) or Ray
actors (:mod:`activegrasp.pipeline.ray_executor`). One floor above both, so that the local executor never
imports the Ray one, which builds on it; ``ray`` itself is imported only when a Ray backend is asked for."""

from __future__ import annotations

import contextlib
from collections.abc import Callable

from activegrasp.pipeline.executor import Backend, Executor, LocalExecutor, Runner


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
            ray_executor.stop_ray()
