"""Graspability of every test object: can *any* grasp of this hand lift it in this trial?

For each object a dense set of candidate grasps is tried in the simulated trial, over several poses:
the heuristic planner's grasps, and systematic side grasps (thumb up, or fingers hanging down),
top grasps (palm down at a range of heights) and fingertip pinches at the table. An object is tried
until it has ``--enough`` successes in at least ``--min-attempts`` attempts, or ``--max-attempts``
attempts (500: an object with no success in 500 is reported as such). Writes per object: attempts,
feasible, successes, per kind, the best kind and the best grasp (pose seed, palm pose, joints).

    python benchmarks/graspability.py [--objects-dir ../shared/objects/ycb] [--poses 4] [--workers 2] \
        [--render lego] [--out benchmarks/results/graspability.json]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import time
from pathlib import Path

import numpy as np

from _common import write

KINDS = ("heuristic", "side", "side_down", "top", "pinch")


def _rot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    x = x / np.linalg.norm(x)
    y = y - (y @ x) * x
    y /= np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def candidate(kind: str, obs, table_z: float, planner, rng: np.random.Generator):
    """One grasp of ``kind`` for the perceived object ``obs``: (world_T_palm, joints16)."""
    from activegrasp.geometry.transforms import make_transform
    from activegrasp.hand_spec import FINGERTIP_CAPSULE, JOINT_LOWER, JOINT_UPPER, fingertip_points

    if kind == "heuristic":
        p = planner.plan_one(obs, seed=rng)
        return p.world_T_palm, p.joints
    if kind == "pinch":
        p = planner.pinch(obs, rng)
        return p.world_T_palm, p.joints
    R, c, half = obs.world_T_object[:3, :3], obs.world_T_object[:3, 3], obs.size / 2
    top = table_z + obs.size[2]
    j = np.zeros(16)
    j[[0, 4, 8]] = rng.uniform(-0.25, 0.25, 3)
    if kind in ("side", "side_down"):
        phi = rng.uniform(0, 2 * np.pi)
        d = R[:, 0] * np.cos(phi) + R[:, 1] * np.sin(phi)  # horizontal, out of the object
        reach = abs(np.cos(phi)) * half[0] + abs(np.sin(phi)) * half[1]
        if kind == "side":  # fingers horizontal, thumb up, the palm at a share of the height
            rot = _rot(-d, np.array([0.0, 0.0, 1.0]))
            z = max(table_z + rng.uniform(0.3, 0.8) * obs.size[2], table_z + 0.062)
        else:  # fingers hanging down past the object's side (palm z down), thumb horizontal
            rot = _rot(-d, np.cross(np.array([0.0, 0.0, -1.0]), -d))
            z = 0.0
        j[[1, 5, 9]] = rng.uniform(-0.1, 0.3, 3)
        j[12], j[13] = rng.uniform(0.6, 1.2), rng.uniform(0.2, 0.9)
        pos = np.array([c[0], c[1], 0.0]) + d * (reach + rng.uniform(0.015, 0.06))
        pos[2] = z
        if kind == "side_down":  # the lowest fingertip 5-30 mm above the table
            pos[2] = table_z + rng.uniform(0.005, 0.03) + FINGERTIP_CAPSULE[1] - (rot @ fingertip_points(j).T)[2].min()
        if kind == "side":  # the hand's width along the fingers: centre the fingers on the object
            pos -= rot[:, 2] * rng.uniform(0.02, 0.06)
    else:  # top: palm down over the centre, at a range of heights
        a = rng.uniform(0, 2 * np.pi)
        rot = _rot(np.array([0.0, 0.0, -1.0]), np.array([np.cos(a), np.sin(a), 0.0]))
        pos = np.array([c[0], c[1], top + rng.uniform(0.02, 0.10)]) - rot[:, 2] * rng.uniform(0.02, 0.06)
        pos[:2] += rng.normal(0, 0.01, 2)
        j[[1, 5, 9]] = rng.uniform(0.0, 0.9, 3)
        j[12], j[13] = rng.uniform(0.8, 1.396), rng.uniform(0.2, 0.9)
    return make_transform(rot, pos), np.clip(j, JOINT_LOWER, JOINT_UPPER)


def probe(name: str, objects_dir: str | None, cache_dir: str | None, poses: int, seed: int, enough: int, min_attempts: int,
          max_attempts: int) -> dict:
    from activegrasp.pipeline.scene import SceneRunner, SceneSetup, scene_jobs
    from activegrasp.planning.heuristic import HeuristicPlanner

    t0 = time.perf_counter()
    runner = SceneRunner(SceneSetup(objects_dir=objects_dir), cache_dir)
    scenes = []
    for job in scene_jobs((name,), poses, seed):
        ob = runner.observe(job)
        scenes.append((job, ob, HeuristicPlanner(camera_position=ob.world_T_camera[:3, 3])))
    rng = np.random.default_rng(seed)
    per = {k: {"attempts": 0, "feasible": 0, "successes": 0} for k in KINDS}
    best, attempts, successes = None, 0, 0
    while attempts < max_attempts and not (successes >= enough and attempts >= min_attempts):
        kind = KINDS[attempts % len(KINDS)]
        job, ob, planner = scenes[(attempts // len(KINDS)) % len(scenes)]
        table_z = ob.obs.table_offset / ob.obs.table_normal[2]
        T, j = candidate(kind, ob.obs, table_z, planner, rng)
        out = ob.trial.run(ob.settled, T, j)
        attempts += 1
        per[kind]["attempts"] += 1
        per[kind]["feasible"] += int(out.feasible)
        if out.label:
            successes += 1
            per[kind]["successes"] += 1
            if best is None or out.slip < best["slip"]:
                best = {"kind": kind, "pose": job.scene_in_object, "scene_seed": job.seed, "slip": out.slip,
                        "lift_height": out.lift_height, "world_T_palm": T.round(6).tolist(), "joints": j.round(6).tolist()}
    rates = {k: v["successes"] / v["attempts"] for k, v in per.items() if v["attempts"]}
    obj = runner.registry.get(name)
    return {"object": name, "set": obj.set, "extents": np.round(obj.extents, 4).tolist(), "mass": obj.mass,
            "friction": obj.friction, "attempts": attempts, "feasible": sum(v["feasible"] for v in per.values()),
            "successes": successes, "success_rate": successes / attempts, "kinds": per,
            "best_kind": max(rates, key=rates.get) if successes else None, "best_grasp": best,
            "wall_time_s": round(time.perf_counter() - t0, 2)}


def render_best(rec: dict, objects_dir: str | None, cache_dir: str | None, out: Path) -> str:
    from activegrasp.pictures import preshape_picture
    from activegrasp.pipeline.scene import SceneJob, SceneRunner, SceneSetup
    from activegrasp.types import Preshape

    b = rec["best_grasp"]
    runner = SceneRunner(SceneSetup(objects_dir=objects_dir), cache_dir)
    ob = runner.observe(SceneJob(0, rec["object"], b["pose"], b["scene_seed"]))
    T, j = np.asarray(b["world_T_palm"]), np.asarray(b["joints"])
    p = Preshape(T, j, np.zeros(14), "graspability", "", {})
    return preshape_picture(ob.world, ob.trial, ob.settled, p, out, ob.settled.world_T_object[:3, 3],
                            f"{rec['object']}: best grasp ({b['kind']}), lifted {b['lift_height']:.3f} m")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects-dir", default=None, help="mesh folder: its objects are tested too (set meshes)")
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--sets", default="test,novel,dir", help="object sets to probe (test, novel, dir)")
    ap.add_argument("--objects", default=None, help="comma-separated names instead of --sets")
    ap.add_argument("--poses", type=int, default=4)
    ap.add_argument("--enough", type=int, default=5, help="stop an object at this many successes...")
    ap.add_argument("--min-attempts", type=int, default=100, help="...once it had this many attempts")
    ap.add_argument("--max-attempts", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--render", default="lego", help="objects whose best grasp is pictured beside the JSON (needs GL; '' for none)")
    ap.add_argument("--out", default="benchmarks/results/graspability.json")
    args = ap.parse_args()
    from activegrasp.sim.catalogue import ObjectRegistry

    reg = ObjectRegistry.default(args.objects_dir, args.cache_dir)
    if args.objects:
        names = [o.name for o in reg.select(args.objects)]
    else:
        sets = args.sets.split(",")
        names = [o.name for o in reg if o.set in sets]
    t0 = time.perf_counter()
    with cf.ProcessPoolExecutor(args.workers) as ex:
        futs = [ex.submit(probe, n, args.objects_dir, args.cache_dir, args.poses, args.seed, args.enough, args.min_attempts,
                          args.max_attempts) for n in names]
        recs = [f.result() for f in futs]
    never = [r["object"] for r in recs if r["successes"] == 0]
    out = Path(args.out)
    if args.render:
        for r in recs:
            if r["object"] in args.render.split(",") and r["best_grasp"]:
                r["picture"] = render_best(r, args.objects_dir, args.cache_dir, out.with_name(f"graspability_{r['object']}.png"))
    sets = sorted({r["set"] for r in recs})
    summary = {s: {"objects": sum(r["set"] == s for r in recs), "graspable": sum(r["set"] == s and r["successes"] > 0 for r in recs)}
               for s in sets}
    write(out, {"settings": vars(args), "kinds": KINDS, "summary": summary, "never_lifted": never,
                "wall_time_s": round(time.perf_counter() - t0, 1), "objects": recs})


if __name__ == "__main__":
    main()
