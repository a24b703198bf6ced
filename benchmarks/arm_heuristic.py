"""Heuristic data on the paper's robot: keep the grasps the arm cannot execute as failures, or draw others in their
place (``collect --unreachable keep|redraw``)? Both datasets from the same scenes (every training object, one scene,
7 grasps each), a model trained on each (the same settings; the second on the first's frozen encoder, so that the
data alone differ), both evaluated in the robot world, planned in the arm's joints, on training objects in scenes of
another seed (choose on training data; the test sets report).

    python benchmarks/arm_heuristic.py --robots-dir ../shared/robots [--epochs 40] [--limit 60]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from _common import write

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots-dir", default=None)
    ap.add_argument("--grasps", type=int, default=7, help="heuristic grasps per scene")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--ae-epochs", type=int, default=8)
    ap.add_argument("--limit", type=int, default=60, help="training objects evaluated (a seeded choice)")
    ap.add_argument("--eval-seed", type=int, default=7)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "arm_heuristic.json"))
    args = ap.parse_args()
    from activegrasp.collect import CollectConfig, collect
    from activegrasp.evaluation.evaluate import EvalConfig, evaluate
    from activegrasp.metrics import paired_difference
    from activegrasp.planning.config import MapConfig
    from activegrasp.sim.catalogue import ObjectRegistry
    from activegrasp.training import TrainConfig, train_model

    robot = {"robot": "allegro-iiwa14", "robots_dir": str(Path(args.robots_dir).resolve()) if args.robots_dir else None}
    train = tuple(ObjectRegistry.default().names("train"))
    objects = tuple(sorted(np.random.default_rng(args.eval_seed).choice(train, args.limit, replace=False)))
    out: dict = {"grasps_per_scene": args.grasps, "epochs": args.epochs, "eval_objects": list(objects),
                 "eval_seed": args.eval_seed, "variants": {}}
    outcomes = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        encoder = None
        for variant in ("keep", "redraw"):
            data = tmp / f"{variant}.h5"
            c = collect(CollectConfig(objects=train, scenes_per_object=1, grasps_per_scene=args.grasps, seed=0,
                                      unreachable=variant, **robot), data, workers=args.workers, quiet=True)
            model = tmp / f"{variant}.pt"
            t = train_model([str(data)], model, TrainConfig(epochs=args.epochs, ae_epochs=0 if encoder else args.ae_epochs,
                                                           ensemble=5, seed=0, heldout_fraction=0.2), encoder=encoder, quiet=True)
            encoder = encoder or str(model)
            ev = tmp / f"{variant}_eval.json"
            r = evaluate(EvalConfig(objects=objects, poses_per_object=1, planner="model", model_path=str(model),
                                    seed=args.eval_seed, map=MapConfig(pessimism=1.0), **robot), ev, workers=args.workers, quiet=True)
            scenes = json.loads(ev.read_text())["scenes"]
            outcomes[variant] = {(None, s["object"], s["pose"]): bool(s["success"]) for s in scenes}
            reasons: dict[str, int] = {}
            import h5py

            with h5py.File(data) as f:
                for x in f["grasps"]["infeasible_reason"][:]:
                    reasons[x.decode() or "executed"] = reasons.get(x.decode() or "executed", 0) + 1
                labels = f["grasps"]["label"][:]
            out["variants"][variant] = {
                "grasps": c["n_grasps"], "successes": int(labels.sum()), "success_rate": float(labels.mean()),
                "reasons": dict(sorted(reasons.items(), key=lambda kv: -kv[1])), "collect_wall_s": c["wall_time_s"],
                "train_metrics": {k: v for k, v in (t.get("metrics") or {}).items() if isinstance(v, int | float)},
                "success": r["overall"]["success_rate"], "ci95_objects": r["overall"]["ci95_objects"],
                "planning_failures": sum(s["planning_failure"] for s in scenes)}
            print(f"{variant}: data {100 * labels.mean():.1f} % successful of {c['n_grasps']}; model {100 * r['overall']['success_rate']:.1f} %")
    d = paired_difference(outcomes["redraw"], outcomes["keep"])
    out["redraw - keep"] = {k: d[k] for k in ("difference", "ci95", "p_value", "verdict", "n_pairs", "n_objects", "wins", "losses")}
    print(f"redraw - keep: {100 * d['difference']:+.1f} points [{100 * d['ci95'][0]:+.1f}, {100 * d['ci95'][1]:+.1f}], "
          f"p {d['p_value']:.3f}: {d['verdict']}")
    write(args.out, out)


if __name__ == "__main__":
    main()
