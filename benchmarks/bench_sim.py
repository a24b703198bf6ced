"""Simulation speed figures (measured, not asserted).

Prints and writes JSON: grasp trials per second on one core (built-in and YCB objects), MuJoCo steps
per second of the same scenes, the share of trial time spent inside ``mj_step``, perception time per
scene (ray-cast capture + perception), and the speed-up of ``collect`` with 2 workers over 1.

    python benchmarks/bench_sim.py [--out benchmarks/results/bench_sim.json] [--ycb ../shared/objects/ycb]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from _common import write
from activegrasp.collect import CollectConfig, CollectWorker, collect
from activegrasp.pipeline.scene import SceneJob

BUILTIN = ("box_01", "can_02", "bottle_03", "jar_01", "sphere_00", "mug_00", "bowl_01", "convex_02", "sugar_box", "mustard_bottle")
YCB = ("001_chips_can", "004_sugar_box", "006_mustard_bottle", "025_mug", "019_pitcher_base", "053_mini_soccer_ball")


def trial_figures(worker: CollectWorker, names, scenes: int, grasps: int) -> dict:
    wall = phys = sim = 0.0
    n = n_feasible = 0
    steps = 0
    perc = []
    for name in names:
        world, _ = worker.scenes.world(name)
        for s in range(scenes):
            t0 = time.perf_counter()
            observed = worker.scenes.observe(SceneJob(0, name, s, 1000 + s))
            perc.append(time.perf_counter() - t0)
            for p in worker.planner.plan(observed.obs, grasps, seed=s):
                out = worker.scenes.execute(observed, p)
                wall += out.wall_time
                phys += out.physics_time
                sim += out.sim_time
                steps += round(out.sim_time / world.model.opt.timestep)
                n += 1
                n_feasible += out.feasible
    return {
        "objects": list(names),
        "trials": n,
        "feasible_trials": n_feasible,
        "trials_per_s_per_core": round(n / wall, 2),
        "physics_share_of_trial_time": round(phys / wall, 3),
        "mujoco_steps_per_s_in_trials": round(steps / phys, 0),
        "sim_time_per_trial_s": round(sim / max(1, n_feasible), 3),
        "perception_time_per_scene_s": round(float(np.mean(perc)), 4),
    }


def raw_steps_per_s(worker: CollectWorker, name: str, n: int = 3000) -> float:
    world, _ = worker.scenes.world(name)
    world.settle(0)
    t0 = time.perf_counter()
    mujoco.mj_step(world.model, world.data, n)
    return n / (time.perf_counter() - t0)


def capture_and_perceive(worker: CollectWorker, name: str, reps: int = 5) -> dict:
    from activegrasp.perception import perceive

    world, _ = worker.scenes.world(name)
    world.settle(0)
    tc, tp = [], []
    for r in range(reps):
        t0 = time.perf_counter()
        img = worker.scenes.camera.capture(world, r)
        t1 = time.perf_counter()
        perceive(img.points, img.world_T_camera[:3, 3])
        tp.append(time.perf_counter() - t1)
        tc.append(t1 - t0)
    return {"capture_s": round(float(np.median(tc)), 4), "perceive_s": round(float(np.median(tp)), 4)}


def worker_speedup(names, scenes: int, grasps: int) -> dict:
    """``collect`` with 1 and 2 workers: cold (the pool's start-up included) and warm (the pool alive
    from the cold run, as in an experiment's later stages or a second collection)."""
    cfg = CollectConfig(objects=tuple(names), scenes_per_object=scenes, grasps_per_scene=grasps, seed=11)
    res = {}
    with tempfile.TemporaryDirectory() as d:
        for w in (1, 2):
            for kind in ("cold", "warm"):
                t0 = time.perf_counter()
                collect(cfg, Path(d) / f"w{w}_{kind}.h5", workers=w, quiet=True)
                res[w, kind] = time.perf_counter() - t0
    n = len(names) * scenes * grasps
    return {"trials": n, "wall_1_worker_s": round(res[1, "warm"], 2), "wall_2_workers_s": round(res[2, "warm"], 2),
            "speedup_2_over_1": round(res[1, "warm"] / res[2, "warm"], 3),
            "wall_2_workers_cold_s": round(res[2, "cold"], 2),
            "speedup_2_over_1_cold": round(res[1, "cold"] / res[2, "cold"], 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results/bench_sim.json")
    ap.add_argument("--ycb", default=str(Path(__file__).resolve().parents[2] / "shared" / "objects" / "ycb"))
    ap.add_argument("--scenes", type=int, default=2)
    ap.add_argument("--grasps", type=int, default=6)
    args = ap.parse_args()

    result = {}
    runner = CollectWorker(CollectConfig(objects=BUILTIN, scenes_per_object=1, grasps_per_scene=1))
    result["builtin"] = trial_figures(runner, BUILTIN, args.scenes, args.grasps)
    result["builtin"]["raw_mujoco_steps_per_s"] = round(raw_steps_per_s(runner, "can_02"), 0)
    result["perception"] = capture_and_perceive(runner, "can_02")
    if Path(args.ycb).is_dir():
        yr = CollectWorker(CollectConfig(objects=("mug",), scenes_per_object=1, grasps_per_scene=1, objects_dir=args.ycb))
        result["ycb"] = trial_figures(yr, YCB, args.scenes, args.grasps)
        result["ycb"]["raw_mujoco_steps_per_s"] = round(raw_steps_per_s(yr, "025_mug"), 0)
    result["workers"] = worker_speedup(BUILTIN, 6, args.grasps)
    result["targets"] = {
        "trials_per_s_per_core_builtin": ">= 4",
        "physics_share": ">= 0.90",
        "speedup_2_workers": ">= 1.85",
    }
    write(args.out, result)


if __name__ == "__main__":
    main()
