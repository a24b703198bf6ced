"""Executor backends (measured, not asserted): trials per second of ``collect`` with the local pool
and with Ray at 1 and 2 workers, the speed-up of 2 workers over 1, and Ray's overhead against the
pool. Each backend is timed warm (its workers already started by a first, identical collection, as
in an experiment's later stages) and cold (the first collection, start-up included).

    python benchmarks/bench_backends.py [--out benchmarks/results/bench_backends.json] [--scenes 4]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _common import write
from activegrasp.collect import CollectConfig, collect
from activegrasp.pipeline.backends import backend_session
from activegrasp.pipeline.executor import Backend, close_pools

OBJECTS = ("box_01", "can_02", "bottle_03", "jar_01", "sphere_00", "mug_00", "bowl_01", "convex_02", "sugar_box", "mustard_bottle")


def timed_collect(cfg: CollectConfig, out: Path, workers: int, backend: str) -> float:
    t0 = time.perf_counter()
    collect(cfg, out, workers=workers, quiet=True, backend=backend)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results/bench_backends.json")
    ap.add_argument("--scenes", type=int, default=4, help="scenes per object (10 objects, 6 grasps per scene)")
    ap.add_argument("--backends", default="local,ray")
    args = ap.parse_args()
    cfg = CollectConfig(objects=OBJECTS, scenes_per_object=args.scenes, grasps_per_scene=6, seed=5)
    n_trials = len(OBJECTS) * args.scenes * 6
    res: dict = {"trials": n_trials, "objects": list(OBJECTS), "backends": {}}
    with tempfile.TemporaryDirectory() as d:
        for backend in args.backends.split(","):
            per = {}
            for workers in (1, 2):
                with backend_session(Backend(backend), workers):
                    cold = timed_collect(cfg, Path(d) / f"{backend}{workers}_cold.h5", workers, backend)
                    warm = timed_collect(cfg, Path(d) / f"{backend}{workers}_warm.h5", workers, backend)
                close_pools()
                per[workers] = {"cold_s": round(cold, 2), "warm_s": round(warm, 2),
                                "trials_per_s_warm": round(n_trials / warm, 2), "trials_per_s_cold": round(n_trials / cold, 2)}
            per["speedup_2_over_1_warm"] = round(per[1]["warm_s"] / per[2]["warm_s"], 3)
            per["speedup_2_over_1_cold"] = round(per[1]["cold_s"] / per[2]["cold_s"], 3)
            res["backends"][backend] = per
    b = res["backends"]
    if "local" in b and "ray" in b:
        res["ray_over_local_time_2_workers_warm"] = round(b["ray"][2]["warm_s"] / b["local"][2]["warm_s"], 3)
        res["ray_over_local_time_2_workers_cold"] = round(b["ray"][2]["cold_s"] / b["local"][2]["cold_s"], 3)
    res["targets"] = {"speedup_2_over_1_local": ">= 1.85", "ray_over_local_time_2_workers": "<= 1.10"}
    write(args.out, res)


if __name__ == "__main__":
    main()
