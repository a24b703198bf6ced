"""The label oracle of the active learner: the simulated robot, behind a small protocol.

The loop asks an oracle for two things, each a batch in job order: ``observe(jobs)`` (settle each
scene and look at it: the scene's stored row and the observation the planner sees) and
``label(jobs, preshapes)`` (run each grasp trial: its outcome; a preshape is the palm pose, the 16 joints and, on a
robot, the arm's joints it was planned at or None); the ensemble recipe asks
``label_first_free(jobs, candidate_lists)`` instead (check each query's ranked alternatives for
collisions in its scene and run the first free one: its index, or -1, and the outcome). :class:`SimOracle` does both in
the workers of an executor, so labelling runs in parallel while the driver holds the model; a
unit test hands the loop a fake oracle instead and runs it in milliseconds.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from activegrasp.perception.observation import ObjectObservation
from activegrasp.pipeline.backends import make_executor
from activegrasp.pipeline.executor import Backend
from activegrasp.pipeline.jobs import SceneJob


class Oracle(Protocol):
    def observe(self, jobs: Sequence[SceneJob]) -> list[tuple[dict, ObjectObservation]]: ...

    # preshapes: (palm pose, 16 joints, a robot's planned arm joints or None) per job
    def label(self, jobs: Sequence[SceneJob], preshapes: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray | None]]) -> list[Any]: ...

    def label_first_free(self, jobs: Sequence[SceneJob],
                         candidates: Sequence[Sequence[tuple[np.ndarray, np.ndarray]]]) -> list[Any]: ...


def first_free(trial, settled, candidates) -> tuple[int, Any]:
    """(index, outcome) of the first collision-free candidate run from ``settled``; (-1, an infeasible
    outcome naming the last reason) when every one collides."""
    from activegrasp.sim.trial import TrialOutcome

    reason = "no candidate"
    for i, (T, joints, *seed) in enumerate(candidates):  # (a robot's planned arm joints third, where there are)
        reason = trial.check_collision(T, joints, arm_seed=seed[0] if seed else None)
        if not reason:
            return i, trial.run(settled, T, joints)
    return -1, TrialOutcome(label=False, feasible=False, infeasible_reason=f"all {len(candidates)} alternatives: {reason}")


class ActiveWorker:
    """Runs the oracle's tasks in one process: ``("observe", job)`` and ``("label", job, T, joints)``.
    A label task settles its scene again from the scene's seed (bit for bit the observed state)."""

    def __init__(self, setup, cache_dir: str | None = None, observations: str | None = None) -> None:
        from activegrasp.pipeline.scene import SceneRunner

        self.scenes = SceneRunner(setup, cache_dir, observations)
        self.planner = None  # made at the first ("plan", heads, request) task

    def run(self, task: tuple) -> Any:
        from activegrasp.pipeline.rows import scene_row

        kind, job = task[0], task[1]
        if kind == "plan":  # a query planned here (job: the model's heads, task[2]: the request)
            if self.planner is None:
                from activegrasp.active.worker_planning import WorkerPlanner

                self.planner = WorkerPlanner(self.scenes.kinematics() if self.scenes.setup.robot else None)
            return self.planner.plan(job, task[2])
        if kind == "observe":
            observed = self.scenes.observe(job)
            return scene_row(observed, self.scenes.full_grid(observed)), observed.obs
        world, trial = self.scenes.world(job.object_name)
        settled = world.settle(job.streams.placement)
        if kind == "label_first_free":
            return first_free(trial, settled, task[2])
        if len(task) > 4 and task[4] is not None:  # the arm's planned joints: its path checked from them, then run
            trial.check_collision(task[2], task[3], arm_seed=task[4])
        return trial.run(settled, task[2], task[3])


class SimOracle:
    """The simulated robot in ``workers`` processes (a context manager: the workers live across
    rounds, worlds compiled once per object). ``observations``: a folder of stored observations that
    runs querying the same scenes share (:mod:`activegrasp.pipeline.scene_cache`)."""

    def __init__(self, setup, workers: int = 1, cache_dir: str | None = None, backend=None, observations: str | None = None) -> None:
        factory = functools.partial(ActiveWorker, setup, cache_dir, observations)
        backend = Backend.of(backend)
        runner = ActiveWorker(setup, cache_dir, observations) if workers == 1 and backend.name == "local" else None
        self._ex = make_executor(factory, workers, backend, runner=runner)
        self.parallel = runner is None  # its work runs outside the driver (worker processes or Ray actors)

    def __enter__(self) -> SimOracle:
        self._ex.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._ex.__exit__(*exc)

    def observe(self, jobs):
        return list(self._ex.map([("observe", j) for j in jobs]))

    def label(self, jobs, preshapes):
        return list(self._ex.map([("label", j, *p) for j, p in zip(jobs, preshapes, strict=True)]))

    def label_first_free(self, jobs, candidates):
        return list(self._ex.map([("label_first_free", j, list(c)) for j, c in zip(jobs, candidates, strict=True)]))

    def plan(self, heads, requests):
        """Queries planned in the workers (:mod:`activegrasp.active.worker_planning`), in request order."""
        return list(self._ex.map([("plan", heads, r) for r in requests]))
