"""The same heuristic grasps executed by the floating hand and by the paper's robot (the Allegro on the iiwa 14,
``sim/arm_trial.py``), in the same scenes: how many the arm can reach without collision, the labels of both, the
failure reasons of the arm, and a trial's wall time in each world (the issue's target: the arm at most 2x).

    python benchmarks/arm_vs_floating.py --robots-dir ../shared/robots [--objects test] [--scenes 5] [--grasps 4]
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

import numpy as np

from _common import write

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots-dir", default=None)
    ap.add_argument("--objects", default="test", help="a built-in set (test, novel, train)")
    ap.add_argument("--scenes", type=int, default=5, help="scenes per object")
    ap.add_argument("--grasps", type=int, default=4, help="heuristic grasps per scene")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "arm_vs_floating.json"))
    args = ap.parse_args()
    from activegrasp.pipeline.jobs import scene_jobs
    from activegrasp.pipeline.scene import SceneRunner, SceneSetup
    from activegrasp.planning.heuristic import HeuristicPlanner
    from activegrasp.sim.arm_trial import ArmTrial
    from activegrasp.sim.robot_scene import RobotWorld

    setup = SceneSetup()
    runner = SceneRunner(setup)
    planner = HeuristicPlanner(camera_position=setup.camera_position)
    names = runner.registry.names(args.objects)
    arm_worlds: dict[str, tuple] = {}
    rows, reasons, by_type = [], Counter(), {}
    t_arm, t_float = [], []
    for job in scene_jobs(names, args.scenes, args.seed):
        observed = runner.observe(job)
        if job.object_name not in arm_worlds:
            w = RobotWorld(observed.world.obj, setup.scene, robots_dir=args.robots_dir)
            arm_worlds[job.object_name] = (w, ArmTrial(w, setup.trial))
        w, trial = arm_worlds[job.object_name]
        settled = w.settle(job.streams.placement)
        for g in planner.plan(observed.obs, args.grasps, seed=job.streams.planner):
            t0 = time.perf_counter()
            f = runner.execute(observed, g)
            t_float.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            a = trial.run(settled, g.world_T_palm, g.joints)
            t_arm.append(time.perf_counter() - t0)
            reasons[a.infeasible_reason or ("success" if a.label else "failed")] += 1
            row = by_type.setdefault(f.grasp_type, Counter())
            row["n"] += 1
            row["floating_feasible"] += f.feasible
            row["floating_success"] += f.label
            row["arm_reachable"] += bool(a.extras["reachable"])
            row["arm_success"] += a.label
            row["both_success"] += f.label and a.label
            rows.append({"object": job.object_name, "type": f.grasp_type, "floating": bool(f.label), "arm": bool(a.label),
                         "arm_reason": a.infeasible_reason})
    n = len(rows)
    feasible_t_arm = [t for t, r in zip(t_arm, rows, strict=True) if not r["arm_reason"]]
    feasible_t_float = [t for t, r in zip(t_float, rows, strict=True) if not r["arm_reason"]]
    result = {"objects": args.objects, "scenes_per_object": args.scenes, "grasps_per_scene": args.grasps, "trials": n,
              "by_grasp_type": {k: dict(v) for k, v in by_type.items()}, "arm_outcomes": dict(reasons),
              "floating_success": sum(r["floating"] for r in rows) / n, "arm_success": sum(r["arm"] for r in rows) / n,
              "trial_time_s": {"floating_median": float(np.median(t_float)), "arm_median": float(np.median(t_arm)),
                               "arm_over_floating_median": float(np.median(t_arm) / np.median(t_float)),
                               "executed_arm_median": float(np.median(feasible_t_arm)) if feasible_t_arm else None,
                               "executed_floating_median": float(np.median(feasible_t_float)) if feasible_t_float else None}}
    print(f"{n} heuristic grasps: floating {100 * result['floating_success']:.1f} %, arm {100 * result['arm_success']:.1f} %")
    print("arm outcomes:", dict(reasons))
    write(args.out, result)


if __name__ == "__main__":
    main()
