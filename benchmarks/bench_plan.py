"""Planning speed figures (measured, not asserted): time to plan one grasp on one CPU core (median,
90th percentile) and the objective reached by the batched multi-start planner against single-start
plans restarted for the same wall time.

    python benchmarks/bench_plan.py --model M.pt --data D.h5 [--scenes 40] [--out benchmarks/results/bench_plan.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from activegrasp.models import load_model
from activegrasp.planning.map_inference import MapConfig, MapPlanner
from activegrasp.training.data import load_grasp_data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--data", required=True, help="a dataset whose scenes give the objects to plan for")
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--starts", type=int, default=MapConfig().n_starts)
    ap.add_argument("--max-iter", type=int, default=MapConfig().max_iter)
    ap.add_argument("--out", default="benchmarks/results/bench_plan.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model, _ = load_model(args.model)
    data = load_grasp_data([args.data], require_both_labels=False)
    idx = np.random.default_rng(0).choice(len(data.sizes), size=min(args.scenes, len(data.sizes)), replace=False)
    multi = MapPlanner(model, MapConfig(n_starts=args.starts, max_iter=args.max_iter))
    single = MapPlanner(model, MapConfig(n_starts=1, max_iter=args.max_iter))
    times, gains, wins, single_runs = [], [], 0, []
    for k, s in enumerate(idx):
        obj = model.object_features(torch.from_numpy(data.voxels[s : s + 1]).float(), torch.from_numpy(data.sizes[s : s + 1]))
        size = data.sizes[s].astype(np.float64)
        multi.plan(obj, size, seed=10_000 + k)  # warm caches for this object
        t0 = time.perf_counter()
        r = multi.plan(obj, size, seed=k)
        t_multi = time.perf_counter() - t0
        times.append(t_multi)
        best, n, t0 = -np.inf, 0, time.perf_counter()
        while time.perf_counter() - t0 < t_multi or n == 0:
            best = max(best, single.plan(obj, size, seed=1000 * k + n).objective)
            n += 1
        single_runs.append(n)
        gains.append(r.objective - best)
        wins += r.objective >= best
    t = np.array(times)
    res = {
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "torch": torch.__version__, "threads": 1},
        "scenes": len(idx), "starts": args.starts, "max_iter": args.max_iter,
        "plan_time_median_s": round(float(np.median(t)), 4),
        "plan_time_p90_s": round(float(np.percentile(t, 90)), 4),
        "single_start_restarts_in_equal_time_mean": round(float(np.mean(single_runs)), 2),
        "objective_gain_over_single_start_equal_time_mean": round(float(np.mean(gains)), 3),
        "objective_gain_over_single_start_equal_time_median": round(float(np.median(gains)), 3),
        "multi_start_at_least_as_good_fraction": round(wins / len(idx), 3),
        "target_median_s": 0.1,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
