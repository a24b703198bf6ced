"""The same heuristic grasps executed by the floating built-in hand, by Menagerie's Allegro on the same floating wrist
(``sim/file_hand_world.py``: the hand's file without the arm) and by the paper's robot (that hand on the iiwa 14,
``sim/arm_trial.py``), in the same scenes: how many the arm can reach without collision, the labels of all three
(what the hand's file changes, what the arm changes), the failure reasons of the arm, and a trial's wall time in
each world (the issue's target: the arm at most 2x).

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
    ap.add_argument("--armature-sweep", default="0,0.01,0.05,0.2,1.0",
                    help="the arm joints' armature values [kg m^2] to rerun the executed arm grasps at ('' for none)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "arm_vs_floating.json"))
    args = ap.parse_args()
    from activegrasp.pipeline.jobs import scene_jobs
    from activegrasp.pipeline.scene import SceneRunner, SceneSetup
    from activegrasp.planning.heuristic import HeuristicPlanner
    from activegrasp.sim.arm_trial import ArmTrial
    from activegrasp.sim.file_hand_world import FileHandTrial, FileHandWorld
    from activegrasp.sim.robot import ROBOTS
    from activegrasp.sim.robot_scene import RobotWorld

    setup_armature = ROBOTS["allegro-iiwa14"].arm.armature

    setup = SceneSetup()
    runner = SceneRunner(setup)
    planner = HeuristicPlanner(camera_position=setup.camera_position)
    names = runner.registry.names(args.objects)
    arm_worlds: dict[str, tuple] = {}
    rows, reasons, by_type, cases = [], Counter(), {}, []
    t_arm, t_float = [], []
    for job in scene_jobs(names, args.scenes, args.seed):
        observed = runner.observe(job)
        if job.object_name not in arm_worlds:
            w = RobotWorld(observed.world.obj, setup.scene, robots_dir=args.robots_dir)
            fw = FileHandWorld(observed.world.obj, setup.scene, robots_dir=args.robots_dir)
            arm_worlds[job.object_name] = (w, ArmTrial(w, setup.trial), fw, FileHandTrial(fw, setup.trial))
        w, trial, fw, ftrial = arm_worlds[job.object_name]
        settled = w.settle(job.streams.placement)
        fsettled = fw.settle(job.streams.placement)
        for g in planner.plan(observed.obs, args.grasps, seed=job.streams.planner):
            t0 = time.perf_counter()
            f = runner.execute(observed, g)
            t_float.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            a = trial.run(settled, g.world_T_palm, g.joints)
            t_arm.append(time.perf_counter() - t0)
            h = ftrial.run(fsettled, g.world_T_palm, g.joints)
            reasons[a.infeasible_reason or ("success" if a.label else "failed")] += 1
            row = by_type.setdefault(f.grasp_type, Counter())
            row["n"] += 1
            row["floating_feasible"] += f.feasible
            row["floating_success"] += f.label
            row["file_hand_feasible"] += h.feasible
            row["file_hand_success"] += h.label
            row["arm_reachable"] += bool(a.extras["reachable"])
            row["arm_success"] += a.label
            row["both_success"] += f.label and a.label
            cases.append((job.object_name, settled, g))
            rows.append({"object": job.object_name, "type": f.grasp_type, "floating": bool(f.label), "arm": bool(a.label),
                         "file_hand": bool(h.label), "arm_reason": a.infeasible_reason,
                         "executed": {k: {"lift": round(o.lift_height, 4), "contacts": o.n_contacts,
                                          "slip": round(o.slip, 4), "clearance": round(o.table_clearance, 4)}
                                      for k, o in (("floating", f), ("file_hand", h), ("arm", a)) if o.feasible}})
    n = len(rows)
    executed = [(c, r) for c, r in zip(cases, rows, strict=True) if not r["arm_reason"]]
    sweep = []
    for value in [float(x) for x in args.armature_sweep.split(",") if x.strip()]:
        held = both = 0
        for (name, settled, g), r in executed:
            w, trial = arm_worlds[name][:2]
            w.model.dof_armature[w.arm_dof_adr] = value
            a = trial.run(settled, g.world_T_palm, g.joints)
            held += a.label
            both += a.label and r["floating"]
        sweep.append({"armature": value, "executed": len(executed), "arm_success": held, "floating_success":
                      sum(r["floating"] for _, r in executed), "both_success": both})
        print(f"arm armature {value:g}: {held} of {len(executed)} executed grasps held")
    for w, *_ in arm_worlds.values():
        w.model.dof_armature[w.arm_dof_adr] = setup_armature
    feasible_t_arm = [t for t, r in zip(t_arm, rows, strict=True) if not r["arm_reason"]]
    feasible_t_float = [t for t, r in zip(t_float, rows, strict=True) if not r["arm_reason"]]
    result = {"objects": args.objects, "scenes_per_object": args.scenes, "grasps_per_scene": args.grasps, "trials": n,
              "by_grasp_type": {k: dict(v) for k, v in by_type.items()}, "arm_outcomes": dict(reasons),
              "floating_success": sum(r["floating"] for r in rows) / n, "arm_success": sum(r["arm"] for r in rows) / n,
              "file_hand_success": sum(r["file_hand"] for r in rows) / n,
              "arm_armature": setup_armature, "armature_sweep": sweep, "grasps": rows,
              "trial_time_s": {"floating_median": float(np.median(t_float)), "arm_median": float(np.median(t_arm)),
                               "arm_over_floating_median": float(np.median(t_arm) / np.median(t_float)),
                               "executed_arm_median": float(np.median(feasible_t_arm)) if feasible_t_arm else None,
                               "executed_floating_median": float(np.median(feasible_t_float)) if feasible_t_float else None}}
    print(f"{n} heuristic grasps: floating {100 * result['floating_success']:.1f} %, the file's hand floating "
          f"{100 * result['file_hand_success']:.1f} %, arm {100 * result['arm_success']:.1f} %")
    print("arm outcomes:", dict(reasons))
    write(args.out, result)


if __name__ == "__main__":
    main()
