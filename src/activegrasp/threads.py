"""Thread limits for many small numerical calls (a leaf module). BLAS libraries (OpenBLAS under numpy
and SciPy) start one spinning thread per core; in a process that already owns a core (a worker) or
that makes thousands of tiny calls (planning, perception), those threads only oversubscribe the
cores: measured 4x slower planning and 15 % slower trials on the 2-core VM."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_CONTROLLER = None


def _controller():
    """threadpoolctl's controller of the loaded BLAS/OpenMP libraries (made once: it scans the process)."""
    global _CONTROLLER
    if _CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER


@contextlib.contextmanager
def blas_single_thread() -> Iterator[None]:
    """BLAS on one thread inside the block (libraries already loaded in this process)."""
    with _controller().limit(limits=1, user_api="blas"):
        yield


@contextlib.contextmanager
def single_thread_env() -> Iterator[None]:
    """THREAD_VARS set to 1 (unless the user set them) inside the block: processes started here
    inherit it, and their libraries read it when they load; the caller's environment is restored."""
    saved = {k: os.environ.get(k) for k in THREAD_VARS}
    os.environ.update({k: "1" for k, v in saved.items() if v is None})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
