"""Planning on the paper's robot two ways, on the same scenes with the same model: in the arm's joints (the paper's:
MAP over the 7 arm joints and 8 preshape joints, planning/joint_space.py) and in the palm's pose, each plan then
checked by the arm's IK and re-planned when it cannot be reached (the IK route); and the same model with the floating
hand. Success, planning failures, the share of planned grasps the arm can execute, and planning time, paired per
object (robot - floating, joints - palm).

    python benchmarks/arm_planning.py --model M.pt --robots-dir ../shared/robots [--objects train --limit 60 --seed 7]

Choose on training objects in scenes no training saw (another scene seed); the test sets report.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from _common import write

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, help="a model file (.pt) from activegrasp train / experiment")
    ap.add_argument("--robots-dir", default=None)
    ap.add_argument("--objects", default="test", help="a built-in set (test, novel)")
    ap.add_argument("--poses", type=int, default=5)
    ap.add_argument("--limit", type=int, default=None, help="this many objects of the set, a seeded choice (default all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "arm_planning.json"))
    args = ap.parse_args()
    from activegrasp.evaluation.evaluate import EvalConfig, evaluate
    from activegrasp.metrics import paired_difference
    from activegrasp.models.grasp_model import read_checkpoint
    from activegrasp.planning.config import PLANNER_FIELDS, MapConfig
    from activegrasp.sim.catalogue import ObjectRegistry

    recorded = read_checkpoint(args.model, need_encoder=False)["config"]
    recorded = recorded if isinstance(recorded, dict) else __import__("json").loads(recorded)
    planner = {k: v for k, v in (recorded.get("planner") or {}).items() if k in PLANNER_FIELDS}
    mc = MapConfig(**planner)
    objects = tuple(ObjectRegistry.default().names(args.objects))
    if args.limit:
        objects = tuple(sorted(np.random.default_rng(args.seed).choice(objects, args.limit, replace=False)))
    robot = {"robot": "allegro-iiwa14", "robots_dir": str(Path(args.robots_dir).resolve()) if args.robots_dir else None}
    ways = {"floating": {}, "robot_joints": {**robot, "plan_space": "joints"}, "robot_palm": {**robot, "plan_space": "palm"}}
    results, by_key = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, world in ways.items():
            cfg = EvalConfig(objects=objects, poses_per_object=args.poses, planner="model", model_path=args.model,
                             seed=args.seed, map=mc, **world)
            r = evaluate(cfg, Path(tmp) / f"{name}.json", workers=args.workers, quiet=True)
            scenes = __import__("json").loads((Path(tmp) / f"{name}.json").read_text())["scenes"]
            by_key[name] = {(None, s["object"], s["pose"]): bool(s["success"]) for s in scenes}
            times = np.array([s["plan_time_s"] for s in scenes])
            first = [s for s in scenes if s["n_attempts"]]
            results[name] = {
                "success": r["overall"]["success_rate"], "ci95_objects": r["overall"]["ci95_objects"],
                "planning_failures": sum(s["planning_failure"] for s in scenes),
                "first_plan_executable": float(np.mean([not s["rejected"] for s in first])) if first else None,
                "rejected": _count(x for s in scenes for x in s["rejected"]),
                "plan_time_s": {"median": float(np.median(times)), "p90": float(np.percentile(times, 90))},
                "wall_time_s": r["wall_time_s"]}
            print(f"{name}: success {100 * results[name]['success']:.1f} %, planning failures "
                  f"{results[name]['planning_failures']}, plan time median {results[name]['plan_time_s']['median']:.3f} s")
    paired = {"robot_joints - floating": paired_difference(by_key["robot_joints"], by_key["floating"]),
              "robot_palm - floating": paired_difference(by_key["robot_palm"], by_key["floating"]),
              "robot_joints - robot_palm": paired_difference(by_key["robot_joints"], by_key["robot_palm"])}
    for k, v in paired.items():
        print(f"{k}: {100 * v['difference']:+.1f} points [{100 * v['ci95'][0]:+.1f}, {100 * v['ci95'][1]:+.1f}], "
              f"p {v['p_value']:.3f}: {v['verdict']}")
    write(args.out, {"model": args.model, "objects": args.objects, "objects_used": list(objects), "poses": args.poses, "seed": args.seed,
                     "planner": planner, "ways": results,
                     "paired": {k: {x: v[x] for x in ("difference", "ci95", "p_value", "verdict", "n_pairs", "n_objects",
                                                      "wins", "losses")} for k, v in paired.items()}})


def _count(items) -> dict:
    out: dict[str, int] = {}
    for x in items:
        out[x] = out.get(x, 0) + 1
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


if __name__ == "__main__":
    main()
