"""How much of the floating hand's grasps the paper's robot can reach: the palm poses of the checked-in evaluations
(the heuristic's and a learned model's planned grasps, every test set, the experiment's scenes) solved for the arm's
joints by ``RobotKinematics.solve`` (damped least squares from every start, then mink's differential IK from the
first ``mink_starts``), from the robot's base placement. Prints and writes the share reached per planner and grasp
family, the IK's time and the FK round trip's error; with ``--mink-starts 10,2,0`` also the reach and time of each
setting on the same poses (10: mink from every start, as before the setting existed), and its reach of the grasps the
robot world's default recipe executed (``robot_default``'s evaluations: found from the nominal starts, without the
arm joints they were planned at).

    python benchmarks/robot_reach.py --robots-dir ../shared/robots [--every 2] [--mink-starts 10,2,0] [--out benchmarks/results/robot_reach.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from _common import write

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "benchmarks" / "results" / "decisive_default"
ROBOT_RUN = ROOT / "benchmarks" / "results" / "robot_default"  # grasps the robot executed (the default recipe's)


def _setting(kin, poses: list, mink_starts: int) -> dict:
    """Reach and time of ``solve`` with mink from ``mink_starts`` starts on ``poses``."""
    reached, took = [], []
    for T in poses:
        t0 = time.perf_counter()
        reached.append(kin.solve(T, mink_starts=mink_starts).converged)
        took.append(time.perf_counter() - t0)
    miss = [t for t, ok in zip(took, reached, strict=True) if not ok]
    return {"reached": int(sum(reached)), "n": len(poses), "time_s_total": float(sum(took)),
            "time_s_median": float(np.median(took)), "time_s_unreached_median": float(np.median(miss)) if miss else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots-dir", default=None, help="MuJoCo Menagerie's folders (else MENAGERIE_ROOT or the package)")
    ap.add_argument("--every", type=int, default=2, help="take every N-th planned grasp")
    ap.add_argument("--base", default=None, metavar="X,Y,Z", help="stand the arm's base here instead [m] (a placement study)")
    ap.add_argument("--mink-starts", default="", metavar="N,N,...",
                    help="also measure solve's reach and time with mink from these many starts")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "robot_reach.json"))
    args = ap.parse_args()
    import dataclasses

    from activegrasp.sim.robot import ROBOTS, RobotKinematics

    if args.base:
        name = "allegro-iiwa14"
        ROBOTS[name] = dataclasses.replace(ROBOTS[name], base_pos=tuple(float(v) for v in args.base.split(",")))
    kin = RobotKinematics(robots_dir=args.robots_dir)
    poses = []
    for planner, stem in (("heuristic", "heuristic"), ("active model (default recipe, seed 0)", "active_s0")):
        for f in sorted(RUN.glob(f"eval/*/{stem}.json")):
            for s in json.loads(f.read_text())["scenes"][:: args.every]:
                if s.get("world_T_palm") and not s.get("planning_failure"):
                    poses.append((planner, f.parent.name, s["grasp_type"], np.array(s["world_T_palm"])))
    rows: dict[str, dict] = {}
    times, first_times, errs = [], [], []
    for planner, _test_set, family, T in poses:
        t0 = time.perf_counter()
        first = kin.ik(T)
        first_times.append(time.perf_counter() - t0)
        r = first if first.converged else kin.solve(T)
        times.append(time.perf_counter() - t0)
        row = rows.setdefault(f"{planner} / {family}", {"n": 0, "reached": 0, "reached_first_start": 0})
        row["n"] += 1
        row["reached"] += int(r.converged)
        row["reached_first_start"] += int(first.converged)
        if r.converged:
            back = kin.palm_pose(r.q)
            errs.append(float(np.linalg.norm(back[:3, 3] - T[:3, 3])))
    for row in rows.values():
        row["share"] = row["reached"] / row["n"]
    robot_poses = [np.array(sc["world_T_palm"]) for f in sorted(ROBOT_RUN.glob("eval/*/*.json"))
                   for sc in json.loads(f.read_text())["scenes"] if sc.get("world_T_palm") and not sc.get("planning_failure")]
    settings = {}
    for m in (int(v) for v in args.mink_starts.split(",") if v):
        settings[str(m)] = row = _setting(kin, [T for *_, T in poses], m)
        row["robot_world_executed"] = {"n": len(robot_poses), "reached": int(sum(kin.solve(T, mink_starts=m).converged
                                                                                   for T in robot_poses))}
        print(f"mink from {m} starts: {row['reached']} / {row['n']} reached, {row['time_s_total']:.1f} s in all (an "
              f"unreached pose {row['time_s_unreached_median'] or 0:.3f} s median); of the robot world's executed "
              f"grasps {row['robot_world_executed']['reached']} / {len(robot_poses)}")
    robot = ROBOTS[kin.name]
    result = {"robot": kin.name, "arm": robot.arm.name, "hand": robot.hand.name, "base_pos": list(robot.base_pos),
              "base_yaw": robot.base_yaw, "poses": len(poses), "source": "decisive_default/eval/*/{heuristic,active_s0}.json",
              "reach": rows, "ik_time_s": {"median": float(np.median(times)), "p90": float(np.percentile(times, 90)),
                                            "first_start_median": float(np.median(first_times))},
              "fk_round_trip_max_error_m": max(errs) if errs else None}
    if settings:
        result["mink_starts"] = settings
    for k, row in rows.items():
        print(f"{k}: {row['reached']} / {row['n']} reached ({100 * row['share']:.0f} %; from the first start "
              f"{row['reached_first_start']})")
    write(args.out, result)


if __name__ == "__main__":
    main()
