"""Heuristic grasp data collection (``activegrasp collect``): scenes in parallel, committed in order.

Scene ``j`` of object ``o`` gets the seed ``child_seed(seed, crc32(o), j)`` and its named streams
(:class:`activegrasp.rng.SceneStreams`), so its placement, camera noise, planned grasps and outcomes
do not depend on the worker count, on the order of execution or on a resume. Results are committed
to the HDF5 store in job order, one scene at a time.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from activegrasp.data.store import GraspStore, dataset_info
from activegrasp.errors import ParameterError
from activegrasp.perception.observation import PerceptionConfig
from activegrasp.pipeline.backends import make_executor
from activegrasp.pipeline.executor import Backend, WorkerDied
from activegrasp.pipeline.rows import grasp_row, lost_scene_row, scene_row
from activegrasp.pipeline.scene import SceneJob, SceneRunner, SceneSetup, scene_jobs
from activegrasp.planning.heuristic import HeuristicConfig, HeuristicPlanner
from activegrasp.sim.camera import CameraConfig
from activegrasp.sim.robot_identity import check_robot, robot_identity
from activegrasp.sim.scene import SceneConfig
from activegrasp.sim.trial import TrialConfig

PLANNERS = ("heuristic",)
UNREACHABLE = ("keep", "redraw")
REDRAW_POOL = 4  # with "redraw": a scene's grasps are the first reachable of this many times as many heuristic draws


@dataclass(frozen=True)
class CollectConfig:
    """What to collect. Everything here is stored in the dataset and must match on resume."""

    objects: tuple[str, ...]
    scenes_per_object: int
    grasps_per_scene: int
    planner: str = "heuristic"
    seed: int = 0
    objects_dir: str | None = None
    scene: SceneConfig = field(default_factory=SceneConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    trial: TrialConfig = field(default_factory=TrialConfig)
    heuristic: HeuristicConfig = field(default_factory=HeuristicConfig)
    robot: str | None = None  # None: the built-in floating hand; else a robot from its model files (SceneSetup)
    robots_dir: str | None = None
    unreachable: str | None = None
    """With a robot, what the heuristic does with a grasp the arm cannot execute (out of reach, or the arm meeting the
    table or the object): ``keep`` it, a failure labelled with its reason, or ``redraw`` it (the scene's grasps are the
    first the arm can execute of ``REDRAW_POOL`` times as many draws, the rest filled with those it cannot). None: the
    robot world re-draws, the floating hand keeps (it has no arm). Measured (benchmarks/results/arm_heuristic.json):
    the model of re-drawn data +6.7 points [-5.0, +20.0] on held-out scenes of 60 training objects, not separated
    (+6.7 [-6.7, +20.0] with the IK before); re-drawing gives 46 % more executed grasps (1,224 against 837 of 1,512)
    and 36 % more successful ones, for 2.4 times the collection time (the arm's check of four times as many draws),
    and what the kept ones teach (where the arm cannot go) the joint-space planner has by construction."""

    def __post_init__(self) -> None:
        if self.robot:
            check_robot(self.robot, self.robots_dir)
        if self.unreachable is None:
            object.__setattr__(self, "unreachable", "redraw" if self.robot else "keep")
        if self.unreachable not in UNREACHABLE:
            raise ParameterError("unreachable", f"must be one of {', '.join(UNREACHABLE)}, got {self.unreachable!r}")
        if self.unreachable != "keep" and not self.robot:
            raise ParameterError("unreachable", "re-draws what a robot's arm cannot execute: give --robot too")
        if self.scenes_per_object < 1:
            raise ParameterError("scenes_per_object", f"must be a positive integer, got {self.scenes_per_object}")
        if self.grasps_per_scene < 1:
            raise ParameterError("grasps_per_scene", f"must be a positive integer, got {self.grasps_per_scene}")
        if self.planner not in PLANNERS:
            raise ParameterError("planner", f"must be one of {', '.join(PLANNERS)}, got {self.planner!r}")
        if not self.objects:
            raise ParameterError("objects", "selects no object")

    @property
    def setup(self) -> SceneSetup:
        return SceneSetup(self.objects_dir, self.scene, self.camera, self.perception, self.trial, self.robot, self.robots_dir)

    def jobs(self) -> list[SceneJob]:
        return scene_jobs(self.objects, self.scenes_per_object, self.seed)

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        if d["unreachable"] == "keep":
            d.pop("unreachable")  # the default: a dataset's settings as before
        d = robot_identity(d)
        d["objects_resolved"] = list(d.pop("objects"))
        return d


class CollectWorker:
    """Runs collection jobs: observe the scene, plan ``grasps_per_scene`` heuristic grasps, try each."""

    def __init__(self, config: CollectConfig, cache_dir: str | None = None) -> None:
        self.config = config
        self.scenes = SceneRunner(config.setup, cache_dir)
        self.planner = HeuristicPlanner(config.heuristic, camera_position=config.setup.camera_position,
                                        robot_base_xy=config.scene.robot_base_xy)

    def run(self, job: SceneJob, on_moment=None, on_observed=None) -> tuple[dict, list[dict]]:
        """(scene row, grasp rows) of one scene.

        ``on_observed(observed, full_grid)`` and ``on_moment(k, moment, world)`` are optional hooks
        (the pictures use them); they do not change the results.
        """
        observed = self.scenes.observe(job)
        full = self.scenes.full_grid(observed)
        if on_observed:
            on_observed(observed, full)
        t0 = time.perf_counter()
        n = self.config.grasps_per_scene
        if self.config.unreachable == "redraw":
            pool = self.planner.plan(observed.obs, REDRAW_POOL * n, observed.streams.planner)
            preshapes = _first_reachable(pool, n, lambda p: not _arm_reason(self.scenes.check(observed, p)))
        else:
            preshapes = self.planner.plan(observed.obs, n, observed.streams.planner)
        t_plan = (time.perf_counter() - t0) / max(1, len(preshapes))
        grasps = []
        for k, p in enumerate(preshapes):
            hook = (lambda moment, w, k=k: on_moment(k, moment, w)) if on_moment else None
            out = self.scenes.execute(observed, p, on_moment=hook)
            grasps.append(grasp_row(job.index, k, p, out, t_plan))
        return scene_row(observed, full), grasps


def _first_reachable(pool: list, n: int, reachable) -> list:
    """The first ``n`` of ``pool`` that ``reachable`` accepts, in order, then the rest in order to make up ``n``.

    Checked lazily: a pool whose first ``n`` draws are reachable costs ``n`` checks, not ``len(pool)``.
    """
    ok, not_ok = [], []
    for p in pool:
        if len(ok) == n:
            break
        (ok if reachable(p) else not_ok).append(p)
    return (ok + not_ok)[:n]


def _arm_reason(reason: str) -> bool:
    """A reason the arm, not the hand, cannot execute a grasp: out of reach, or its links meeting the world."""
    return reason.startswith("unreachable") or "_arm_collides_" in reason


def collect(config: CollectConfig, out: str | Path, workers: int = 1, quiet: bool = False,
            cache_dir: str | None = None, backend: Backend | str | None = "local") -> dict:
    """Run (or resume) a collection into ``out``; returns the dataset summary plus run figures."""
    from tqdm import tqdm

    if workers < 1:
        raise ParameterError("workers", f"must be a positive integer, got {workers}")
    backend = Backend.of(backend)
    worker = CollectWorker(config, cache_dir)  # validates objects and warms any mesh cache first
    jobs = config.jobs()
    t_start = time.perf_counter()
    with GraspStore.open(out, config.to_json()) as store:
        done = store.n_scenes
        todo = jobs[done:]
        bar = tqdm(total=len(jobs), initial=done, unit="scene", file=sys.stderr,
                   disable=quiet or not sys.stderr.isatty(), desc="collect")
        n_trials = n_lost = 0
        factory = functools.partial(CollectWorker, config, cache_dir)
        with make_executor(factory, workers, backend, runner=worker) as ex:
            for job, item in zip(todo, ex.map(todo), strict=True):
                if isinstance(item, WorkerDied):  # recorded, never retried, never a grasp
                    row, grasps = lost_scene_row(job, worker.scenes.registry.get(job.object_name).set), []
                    n_lost += 1
                else:
                    row, grasps = item
                for g in grasps:
                    g["scene_row"] = store.n_scenes
                store.append_scene(row, grasps)
                n_trials += len(grasps)
                bar.update(1)
        bar.close()
    wall = time.perf_counter() - t_start
    info = dataset_info(out)
    info.update({
        "resumed_from_scene": done,
        "scenes_this_run": len(todo),
        "scenes_lost_this_run": n_lost,
        "trials_this_run": n_trials,
        "wall_time_s": round(wall, 3),
        "trials_per_s": round(n_trials / wall, 3) if wall > 0 else None,
        "workers": workers,
        "backend": backend.name,
    })
    return info
