"""The active run with the next round's scenes observed during this round's update (``observe_ahead``), against
observing each round when it starts: the same initial model, seed and workers, one after the other in one run;
wall time and its parts, and whether the two runs' records are the same (they must be).

    python benchmarks/bench_active_overlap.py [--rounds 8] [--queries 16] [--workers 2] [--out benchmarks/results/bench_active_overlap.json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from _common import write
from activegrasp.active import ActiveConfig, SimOracle, run_active
from activegrasp.collect import CollectConfig, collect
from activegrasp.planning.map_inference import MapConfig
from activegrasp.sim.catalogue import ObjectRegistry
from activegrasp.training import TrainConfig, train_model


def _records(run: Path) -> dict:
    with h5py.File(run / "active.h5", "r") as f:
        g = f["grasps"]
        return {k: g[k][:] for k in ("config", "label", "arm", "model_hash", "reward")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--queries", type=int, default=16)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/results/bench_active_overlap.json")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench_overlap_"))
    objects = tuple(ObjectRegistry.default().names("train"))[:48]
    data, model = work / "heur.h5", work / "init.pt"
    collect(CollectConfig(objects=objects, scenes_per_object=1, grasps_per_scene=7, seed=0), data, workers=args.workers, quiet=True)
    train_model([str(data)], model, TrainConfig(epochs=20, ae_epochs=3, seed=0, ensemble=5, heldout_fraction=0.2), quiet=True)
    cfg = ActiveConfig(objects=objects, rounds=args.rounds, queries_per_round=args.queries, full_update_every=4, seed=3,
                       recipe="ensemble", map=MapConfig(n_starts=16, max_iter=40, pessimism=1.0))
    runs = {}
    for name, ahead in (("observe_then_plan", False), ("observe_ahead", True)):
        with SimOracle(cfg.setup, workers=args.workers) as oracle:
            t0 = time.perf_counter()
            summary = run_active(cfg, model, [str(data)], work / name, oracle, quiet=True, observe_ahead=ahead)
            runs[name] = {"wall_time_s": round(time.perf_counter() - t0, 2), "time_parts_s": summary.get("time_parts_s")}
    a, b = _records(work / "observe_then_plan"), _records(work / "observe_ahead")
    same = all(np.array_equal(a[k], b[k]) for k in a)
    result = {"rounds": args.rounds, "queries_per_round": args.queries, "workers": args.workers, "n_train_objects": len(objects),
              "recipe": "ensemble", "runs": runs, "same_records": bool(same),
              "speedup": round(runs["observe_then_plan"]["wall_time_s"] / runs["observe_ahead"]["wall_time_s"], 3)}
    write(args.out, result)
    print(json.dumps({"speedup": result["speedup"], "same_records": same}))


if __name__ == "__main__":
    main()
