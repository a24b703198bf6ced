"""Grasp evaluation in simulation (``activegrasp evaluate``).

Scene ``j`` of object ``o`` is placed exactly as ``activegrasp collect`` would place it with the same
seed, so every planner and model is compared on identical scenes. In each scene one grasp is planned
(re-planned up to ``max_replans`` times when the preshape or its approach collides; then a planning
failure, counted as a failed grasp) and executed by the grasp trial.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from activegrasp.collect import CollectConfig, SceneJob, SceneRunner, scene_jobs
from activegrasp.errors import InputError
from activegrasp.evaluation.metrics import wilson_interval
from activegrasp.geometry.transforms import matrix_to_quat_wxyz
from activegrasp.parallel import ordered_map
from activegrasp.perception.observation import perceive
from activegrasp.planning.map_inference import MapConfig


@dataclass(frozen=True)
class EvalConfig:
    objects: tuple[str, ...]
    poses_per_object: int
    planner: str  # "heuristic" or "model"
    model_path: str | None = None
    seed: int = 0
    objects_dir: str | None = None
    map: MapConfig = field(default_factory=MapConfig)

    def __post_init__(self) -> None:
        if self.poses_per_object < 1:
            raise InputError(f"--poses-per-object must be a positive integer, got {self.poses_per_object}")
        if self.planner not in ("heuristic", "model"):
            raise InputError(f"unknown planner {self.planner!r}; use --model FILE or --planner heuristic")
        if self.planner == "model" and not self.model_path:
            raise InputError("give --model FILE (or --planner heuristic)")


class EvalRunner:
    """Per-process state: the scene runner of ``collect`` plus the planner under test."""

    def __init__(self, config: EvalConfig, cache_dir: str | None = None) -> None:
        self.config = config
        self.collect_config = CollectConfig(objects=config.objects, scenes_per_object=config.poses_per_object,
                                            grasps_per_scene=1, seed=config.seed, objects_dir=config.objects_dir)
        self.scenes = SceneRunner(self.collect_config, cache_dir)
        self.model_planner = None
        if config.planner == "model":
            from activegrasp.models import load_model
            from activegrasp.planning.model_planner import ModelPlanner

            model, _ = load_model(config.model_path)
            self.model_planner = ModelPlanner(model, config.map)

    def run(self, job: SceneJob) -> dict:
        from activegrasp.planning.model_planner import plan_feasible

        cc = self.collect_config
        world, trial = self.scenes.world(job.object_name)
        s_place, s_cam, s_perc, s_plan, _ = np.random.SeedSequence(job.seed).generate_state(5)
        scene = world.settle(int(s_place))
        img = self.scenes.camera.capture(world, int(s_cam))
        obs = perceive(img.points, img.world_T_camera[:3, 3], cc.perception, seed=int(s_perc))
        planner = self.model_planner if self.model_planner is not None else self.scenes.planner

        def check(p):
            return trial.check_collision(p.world_T_palm, p.joints)

        attempts = plan_feasible(lambda s: planner.plan_one(obs, s), check, int(s_plan) % (2**31), self.config.map.max_replans)
        rec = {"object": job.object_name, "pose": job.scene_in_object, "scene_seed": job.seed,
               "planner": self.config.planner, "n_attempts": attempts.n_attempts, "rejected": attempts.reasons,
               "plan_time_s": attempts.time_s, "planning_failure": attempts.preshape is None}
        if attempts.preshape is None:
            rec.update({"success": False, "grasp_type": "", "p_success": None})
            return rec
        p = attempts.preshape
        out = trial.run(scene, p.world_T_palm, p.joints)
        rec.update({
            "success": bool(out.label), "grasp_type": p.grasp_type, "p_success": p.meta.get("p_success"),
            "lift_height": out.lift_height, "unstable": out.unstable, "slip": out.slip,
            "config": p.config.tolist(), "palm_pos": p.world_T_palm[:3, 3].tolist(),
            "palm_quat": matrix_to_quat_wxyz(p.world_T_palm[:3, :3]).tolist(), "joints": p.joints.tolist(),
        })
        return rec


def _rate(records: list[dict]) -> dict:
    n = len(records)
    k = sum(r["success"] for r in records)
    lo, hi = wilson_interval(k, n)
    return {"n": n, "successes": k, "success_rate": k / n if n else None, "ci95": [lo, hi]}


def summarise(records: list[dict]) -> dict:
    def block(rs: list[dict]) -> dict:
        b = _rate(rs)
        b["side"] = _rate([r for r in rs if r["grasp_type"] == "side"])
        b["overhead"] = _rate([r for r in rs if r["grasp_type"] == "overhead"])
        b["planning_failures"] = sum(r["planning_failure"] for r in rs)
        pred = [r["p_success"] for r in rs if r.get("p_success") is not None]
        b["mean_predicted_success"] = float(np.mean(pred)) if pred else None
        b["observed_success_executed"] = (float(np.mean([r["success"] for r in rs if not r["planning_failure"]]))
                                          if any(not r["planning_failure"] for r in rs) else None)
        return b

    times = np.array([r["plan_time_s"] for r in records])
    per_object = {o: block([r for r in records if r["object"] == o]) for o in dict.fromkeys(r["object"] for r in records)}
    return {
        "overall": block(records),
        "objects": per_object,
        "plan_time_s": {"p50": float(np.percentile(times, 50)), "p90": float(np.percentile(times, 90)),
                        "max": float(times.max()), "mean": float(times.mean())},
    }


def evaluate(config: EvalConfig, out: str | Path | None = None, workers: int = 1, quiet: bool = False,
             cache_dir: str | None = None) -> dict:
    from tqdm import tqdm

    if workers < 1:
        raise InputError(f"--workers must be a positive integer, got {workers}")
    t0 = time.perf_counter()
    runner = EvalRunner(config, cache_dir)
    jobs = scene_jobs(runner.collect_config)
    factory = functools.partial(EvalRunner, config, cache_dir)
    records = []
    bar = tqdm(total=len(jobs), unit="scene", file=sys.stderr, disable=quiet or not sys.stderr.isatty(), desc="evaluate")
    for rec in ordered_map(factory, jobs, workers, runner):
        records.append(rec)
        bar.update(1)
    bar.close()
    summary = summarise(records)
    result = {"config": dataclasses.asdict(config), **summary, "wall_time_s": time.perf_counter() - t0, "workers": workers}
    if out is not None:
        p = Path(out)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps({**result, "scenes": records}, indent=1))
        result["results_file"] = str(p)
    return result
