"""Heuristic grasp data collection (``activegrasp collect``): scenes in parallel, committed in order.

Scene ``j`` of object ``o`` gets the seed ``child_seed(seed, crc32(o), j)``, so its placement, camera
noise, planned grasps and outcomes do not depend on the worker count, on the order of execution or on
a resume. Results are committed to the HDF5 store in job order, one scene at a time.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from activegrasp.data.store import GraspStore, dataset_info
from activegrasp.errors import InputError
from activegrasp.geometry.transforms import matrix_to_quat_wxyz
from activegrasp.parallel import ordered_map
from activegrasp.perception.observation import PerceptionConfig, full_object_grid, perceive
from activegrasp.planning.heuristic import HeuristicConfig, HeuristicPlanner
from activegrasp.rng import child_seed
from activegrasp.sim.camera import CameraConfig, DepthCamera
from activegrasp.sim.objects import ObjectRegistry
from activegrasp.sim.scene import SceneConfig, SimWorld
from activegrasp.sim.trial import GraspTrial, TrialConfig

PLANNERS = ("heuristic",)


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

    def __post_init__(self) -> None:
        if self.scenes_per_object < 1:
            raise InputError(f"--scenes-per-object must be a positive integer, got {self.scenes_per_object}")
        if self.grasps_per_scene < 1:
            raise InputError(f"--grasps-per-scene must be a positive integer, got {self.grasps_per_scene}")
        if self.planner not in PLANNERS:
            raise InputError(f"unknown planner {self.planner!r}; available: {', '.join(PLANNERS)}")
        if not self.objects:
            raise InputError("no objects selected")

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["objects_resolved"] = list(d.pop("objects"))
        return d


@dataclass(frozen=True)
class SceneJob:
    index: int
    object_name: str
    scene_in_object: int
    seed: int


def scene_jobs(config: CollectConfig) -> list[SceneJob]:
    jobs = []
    for name in config.objects:
        key = zlib.crc32(name.encode())
        for j in range(config.scenes_per_object):
            jobs.append(SceneJob(len(jobs), name, j, child_seed(config.seed, key, j)))
    return jobs


class SceneRunner:
    """Everything one process needs to run scene jobs; worlds are compiled once per object."""

    def __init__(self, config: CollectConfig, cache_dir: str | None = None) -> None:
        self.config = config
        self.registry = ObjectRegistry.default(config.objects_dir, cache_dir=cache_dir)
        self.camera = DepthCamera(config.camera)
        cam_pos = config.camera.world_T_camera(config.scene.table_height)[:3, 3]
        self.planner = HeuristicPlanner(config.heuristic, camera_position=cam_pos, robot_base_xy=np.asarray(config.scene.robot_base_xy))
        self._worlds: dict[str, tuple[SimWorld, GraspTrial]] = {}

    def world(self, name: str) -> tuple[SimWorld, GraspTrial]:
        if name not in self._worlds:
            w = SimWorld(self.registry.get(name), self.config.scene)
            self._worlds[name] = (w, GraspTrial(w, self.config.trial))
        return self._worlds[name]

    def run(self, job: SceneJob, on_moment=None, on_observed=None) -> tuple[dict, list[dict]]:
        """Settle, look, plan and try ``grasps_per_scene`` grasps; returns (scene row, grasp rows).

        ``on_observed(world, scene, image, observation)`` and ``on_moment(k, moment, world)`` are optional
        hooks (the pictures use them); they do not change the results.
        """
        cfg = self.config
        world, trial = self.world(job.object_name)
        s_place, s_cam, s_perc, s_plan, s_surf = np.random.SeedSequence(job.seed).generate_state(5)
        t0 = time.perf_counter()
        scene = world.settle(int(s_place))
        t_settle = time.perf_counter() - t0
        t0 = time.perf_counter()
        img = self.camera.capture(world, int(s_cam))
        obs = perceive(img.points, img.world_T_camera[:3, 3], cfg.perception, seed=int(s_perc))
        t_perc = time.perf_counter() - t0
        surf = world.obj.sample_surface(obs.voxel_edge / 3, seed=int(s_surf))
        surf_world = surf @ scene.world_T_object[:3, :3].T + scene.world_T_object[:3, 3]
        full = full_object_grid(surf_world, obs)
        if on_observed:
            on_observed(world, scene, img, obs, full)
        t0 = time.perf_counter()
        preshapes = self.planner.plan(obs, cfg.grasps_per_scene, int(s_plan))
        t_plan = (time.perf_counter() - t0) / max(1, len(preshapes))
        grasps = []
        for k, p in enumerate(preshapes):
            hook = (lambda moment, w, k=k: on_moment(k, moment, w)) if on_moment else None
            out = trial.run(scene, p.world_T_palm, p.joints, on_moment=hook)
            grasps.append({
                "scene_row": -1, "scene_index": job.index, "grasp_index": k,
                "config": p.config, "world_T_palm": p.world_T_palm, "palm_pos": p.world_T_palm[:3, 3],
                "palm_quat": matrix_to_quat_wxyz(p.world_T_palm[:3, :3]), "joints": p.joints,
                "label": int(out.label), "feasible": int(out.feasible), "infeasible_reason": out.infeasible_reason,
                "lift_height": out.lift_height, "n_contacts": out.n_contacts, "contact_links": out.contact_links,
                "slip": out.slip, "max_penetration": out.max_penetration, "sim_time": out.sim_time,
                "unstable": int(out.unstable), "grasp_type": out.grasp_type, "planner": p.planner,
                "face": p.meta.get("face", ""), "plan_time": t_plan, "trial_time": out.wall_time,
                "physics_time": out.physics_time,
            })
        row = {
            "scene_index": job.index, "object": job.object_name, "object_set": world.obj.set, "seed": job.seed,
            "placed_xy_yaw": scene.placed_xy_yaw, "world_T_object_true": scene.world_T_object,
            "world_T_object": obs.world_T_object, "world_T_camera": img.world_T_camera, "size": obs.size,
            "voxel_edge": obs.voxel_edge, "voxel": obs.voxel.astype(np.uint8), "full_voxel": full.astype(np.uint8),
            "n_object_points": len(obs.points_object), "settled": int(scene.settled), "settle_time": t_settle,
            "perception_time": t_perc,
        }
        return row, grasps


def collect(config: CollectConfig, out: str | Path, workers: int = 1, quiet: bool = False,
            cache_dir: str | None = None) -> dict:
    """Run (or resume) a collection into ``out``; returns the dataset summary plus run figures."""
    from tqdm import tqdm

    if workers < 1:
        raise InputError(f"--workers must be a positive integer, got {workers}")
    runner = SceneRunner(config, cache_dir)  # validates objects and warms any mesh cache first
    jobs = scene_jobs(config)
    t_start = time.perf_counter()
    with GraspStore.open(out, config.to_json()) as store:
        done = store.n_scenes
        todo = jobs[done:]
        bar = tqdm(total=len(jobs), initial=done, unit="scene", file=sys.stderr,
                   disable=quiet or not sys.stderr.isatty(), desc="collect")
        n_trials = 0
        factory = functools.partial(SceneRunner, config, cache_dir)
        for row, grasps in ordered_map(factory, todo, workers, runner):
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
        "trials_this_run": n_trials,
        "wall_time_s": round(wall, 3),
        "trials_per_s": round(n_trials / wall, 3) if wall > 0 else None,
        "workers": workers,
    })
    return info
