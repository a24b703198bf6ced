"""One scene pipeline for every command that runs scenes: settle -> observe -> plan -> execute.

``SceneRunner.observe(job)`` places and settles the object of a :class:`SceneJob`, captures the
depth view and perceives the object; the caller's planner plans on the observation; then
``SceneRunner.execute(observed, preshape)`` runs the grasp trial, the robot's own oracle. Scene
``j`` of object ``o`` with master seed ``s`` has the seed ``child_seed(s, crc32(o), j)`` and its
named streams (:class:`activegrasp.rng.SceneStreams`), so ``collect``, ``evaluate``, ``plan`` and
the active learner see the same scene for the same seed, whatever the worker count or order.
"""

from __future__ import annotations

import time
import weakref
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from activegrasp.perception.observation import (
    ObjectObservation,
    PerceptionConfig,
    full_object_grid,
    perceive,
)
from activegrasp.pipeline.jobs import SceneJob, scene_jobs
from activegrasp.rng import SceneStreams
from activegrasp.sim.camera import CameraConfig, DepthCamera, DepthImage
from activegrasp.sim.catalogue import ObjectRegistry
from activegrasp.sim.scene import SceneConfig, SettledScene, SimWorld
from activegrasp.sim.trial import GraspTrial, TrialConfig, TrialOutcome
from activegrasp.types import Preshape

ROBOT_WORLDS_KEPT = 32
"""Robot worlds a process keeps (the last used, over all its runners): each holds the robot's meshes (16 MB) and its
arena, so one per training object grew a worker past 10 GB, and 32 per runner, a worker keeping the runners of four
stages, to 7.6 GB; a world is rebuilt in about 0.1 s, and jobs come object by object."""
_ROBOT_WORLDS: OrderedDict[tuple[int, str], weakref.ref] = OrderedDict()
"""(runner id, object) -> its runner, least recently used first: the process's robot worlds."""


def _forget_runner(runner_id: int) -> None:
    for key in [k for k in _ROBOT_WORLDS if k[0] == runner_id]:
        del _ROBOT_WORLDS[key]


def _keep_robot_world(runner: SceneRunner, name: str) -> None:
    """Count ``runner``'s world of ``name`` as the process's most recent, dropping the least recent beyond the bound."""
    key = (id(runner), name)
    _ROBOT_WORLDS[key] = weakref.ref(runner)
    _ROBOT_WORLDS.move_to_end(key)
    while len(_ROBOT_WORLDS) > ROBOT_WORLDS_KEPT:
        (_, old), ref = _ROBOT_WORLDS.popitem(last=False)
        owner = ref()
        if owner is not None:
            owner._worlds.pop(old, None)

__all__ = ["ObservedScene", "SceneJob", "SceneRunner", "SceneSetup", "scene_jobs"]


@dataclass(frozen=True)
class SceneSetup:
    """The world every scene is made in: objects, table, camera, perception and the trial, and who grasps: the
    built-in floating hand (``robot`` None) or a robot of :data:`activegrasp.sim.robot.ROBOTS` from its model files
    (``robots_dir``, else ``MENAGERIE_ROOT`` or the ``mujoco-menagerie`` package)."""

    objects_dir: str | None = None
    scene: SceneConfig = field(default_factory=SceneConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    trial: TrialConfig = field(default_factory=TrialConfig)
    robot: str | None = None
    robots_dir: str | None = None

    @property
    def camera_position(self) -> np.ndarray:
        """(3,) where the camera stands in the world [m]."""
        return self.camera.world_T_camera(self.scene.table_height)[:3, 3]


@dataclass
class ObservedScene:
    """A settled scene and what the robot saw of it."""

    job: SceneJob
    world: SimWorld
    trial: GraspTrial
    settled: SettledScene
    image: DepthImage | None  # None when the observation was loaded from an observation cache
    obs: ObjectObservation
    settle_time: float  # wall [s]
    perception_time: float  # wall [s], capture + perception (when it was computed)
    world_T_camera: np.ndarray  # (4, 4)

    @property
    def streams(self) -> SceneStreams:
        return self.job.streams


ObservedHook = Callable[[ObservedScene], None]


class SceneRunner:
    """Everything one process needs to run scenes; worlds are compiled once per object."""

    def __init__(self, setup: SceneSetup, cache_dir: str | None = None, observations: str | None = None) -> None:
        """``observations``: a folder of stored observations (:mod:`activegrasp.pipeline.scene_cache`)
        read before a scene is ray-cast and perceived, and written after."""
        from activegrasp.pipeline.scene_cache import ObservationCache

        self.setup = setup
        self.registry = ObjectRegistry.default(setup.objects_dir, cache_dir=cache_dir)
        self.camera = DepthCamera(setup.camera)
        self.observations = None if observations is None else ObservationCache(observations, setup)
        self._worlds: OrderedDict[str, tuple[SimWorld, GraspTrial]] = OrderedDict()
        if setup.robot:
            weakref.finalize(self, _forget_runner, id(self))

    def world(self, name: str) -> tuple[SimWorld, GraspTrial]:
        """The compiled world of object ``name`` and its trial (built on first use; a robot's, the last
        ``ROBOT_WORLDS_KEPT`` the process used, over all its runners)."""
        if name in self._worlds:
            self._worlds.move_to_end(name)
        else:
            if self.setup.robot:
                from activegrasp.sim.arm_trial import ArmTrial
                from activegrasp.sim.robot_scene import RobotWorld

                w = RobotWorld(self.registry.get(name), self.setup.scene, self.setup.robot, self.setup.robots_dir)
                self._worlds[name] = (w, ArmTrial(w, self.setup.trial))
            else:
                w = SimWorld(self.registry.get(name), self.setup.scene)
                self._worlds[name] = (w, GraspTrial(w, self.setup.trial))
        pair = self._worlds[name]
        if self.setup.robot:
            _keep_robot_world(self, name)
        return pair

    def kinematics(self):
        """The robot's :class:`~activegrasp.sim.robot.RobotKinematics` (FK, IK) for planners in its joints."""
        if not hasattr(self, "_kin"):
            from activegrasp.sim.robot import shared_kinematics

            self._kin = shared_kinematics(self.setup.robot, self.setup.robots_dir)
        return self._kin

    def observe(self, job: SceneJob) -> ObservedScene:
        """Place and settle the object, capture the depth view, perceive the object."""
        world, trial = self.world(job.object_name)
        streams = job.streams
        t0 = time.perf_counter()
        settled = world.settle(streams.placement)
        t_settle = time.perf_counter() - t0
        key = None if self.observations is None else self.observations.key(world.obj, job.seed)
        stored = None if key is None else self.observations.load(key)
        if stored is not None:
            obs, world_T_camera, t_perceive = stored
            return ObservedScene(job, world, trial, settled, None, obs, t_settle, t_perceive, world_T_camera)
        t0 = time.perf_counter()
        image = self.camera.capture(world, streams.camera)
        obs = perceive(image.points, image.world_T_camera[:3, 3], self.setup.perception, seed=streams.perception)
        t_perceive = time.perf_counter() - t0
        if key is not None:
            self.observations.save(key, obs, image.world_T_camera, t_perceive)
        return ObservedScene(job, world, trial, settled, image, obs, t_settle, t_perceive, image.world_T_camera)

    def full_grid(self, observed: ObservedScene) -> np.ndarray:
        """(32, 32, 32) bool grid of the object's true surface in the perceived frame (the
        autoencoder's target)."""
        obj, obs = observed.world.obj, observed.obs
        surf = obj.sample_surface(obs.voxel_edge / 3, seed=observed.streams.surface)
        T = observed.settled.world_T_object
        return full_object_grid(surf @ T[:3, :3].T + T[:3, 3], obs)

    def check(self, observed: ObservedScene, preshape: Preshape) -> str:
        """'' when the preshape and its approach are collision-free, else the reason (on the robot, from the arm's
        joints the grasp was planned at, where it was planned in them)."""
        seed = preshape.meta.get("arm_joints")
        return observed.trial.check_collision(preshape.world_T_palm, preshape.joints,
                                              arm_seed=None if seed is None else np.asarray(seed, dtype=float))

    def execute(self, observed: ObservedScene, preshape: Preshape, on_moment=None) -> TrialOutcome:
        """Run the grasp trial of ``preshape`` from the settled scene."""
        return observed.trial.run(observed.settled, preshape.world_T_palm, preshape.joints, on_moment=on_moment)
