"""Test-only fault injection: Python loads this module at start-up when ``tests/faults`` is on
PYTHONPATH. With ``ACTIVEGRASP_TEST_DIE_ON="scene:2,label:5"`` a *worker* process (never the driver)
exits at once when it starts that job, as in a crash in native code: ``scene:N`` for the collection
and evaluation job of index N, ``observe:N`` and ``label:N`` for the active learner's query N."""

import os

_SPEC = os.environ.get("ACTIVEGRASP_TEST_DIE_ON", "")


def _install() -> None:
    import multiprocessing

    die = {(k, int(v)) for k, v in (item.split(":") for item in _SPEC.split(",") if item)}

    from activegrasp.active.oracle import ActiveWorker
    from activegrasp.collect import CollectWorker
    from activegrasp.evaluation.evaluate import EvalWorker

    def wrap(cls, kind_of):
        run = cls.run

        def dying_run(self, job, *args, **kwargs):
            if kind_of(job) in die and multiprocessing.parent_process() is not None:  # a worker, not the driver
                os._exit(9)
            return run(self, job, *args, **kwargs)

        cls.run = dying_run

    wrap(CollectWorker, lambda job: ("scene", job.index))
    wrap(EvalWorker, lambda job: ("scene", job.index))
    wrap(ActiveWorker, lambda task: (task[0], task[1].index))


if _SPEC:
    _install()
