"""Where the work runs: one value, built once by the CLI, handed to the long jobs instead of five
loose arguments (workers, backend, device, cache folder, quiet)."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass


@dataclass(frozen=True)
class Runtime:
    workers: int = 1
    backend: object = None  # a pipeline.executor.Backend, its name, or None (local processes)
    device: str = "cpu"
    cache_dir: str | None = None
    quiet: bool = False

    def resolved(self) -> Runtime:
        """The backend parsed and ``auto`` decided (a device that is not here is refused here)."""
        from activegrasp.models.grasp_model import resolve_device
        from activegrasp.pipeline.executor import Backend

        return Runtime(self.workers, Backend.of(self.backend), str(resolve_device(self.device)), self.cache_dir, self.quiet)

    @contextlib.contextmanager
    def session(self):
        """Hold the backend's connection (one Ray start) for everything run inside the block."""
        from activegrasp.pipeline.backends import backend_session

        with backend_session(self.backend, self.workers):
            yield self

    @property
    def sim(self) -> dict:
        """Keyword arguments of the commands that simulate (collect, evaluate, the oracle)."""
        return {"workers": self.workers, "backend": self.backend, "cache_dir": self.cache_dir}
