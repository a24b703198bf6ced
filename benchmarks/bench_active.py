"""Active-learning speed figures (measured, not asserted), on one core: the query time of each arm
(planning only, the trial excluded) on perceived simulated scenes, the per-round update (5 epochs
on 16 queries) and the every-K-th full update on 10,000 grasps (5 epochs, batch 16); and the ensemble
recipe's: the BALD and Thompson arms on a 5-member ensemble, its round update (16 labels + 64 replayed,
5 epochs at 1e-3) and its full update (10,000 grasps, 30 epochs, step schedule, bootstrap members).

    python benchmarks/bench_active.py [--model M.pt --ensemble-model E.pt] [--scenes 24] [--out benchmarks/results/bench_active.json]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from _common import bench_model, write
from activegrasp.active import ARMS, QueryArms, registry
from activegrasp.models import load_model
from activegrasp.pipeline.scene import SceneRunner, SceneSetup, scene_jobs
from activegrasp.planning.model_planner import ObjectFeatures
from activegrasp.sim.catalogue import ObjectRegistry
from activegrasp.training.heads import HeadData, HeadUpdateConfig, update_heads


def _update_time(model, n: int, obj_dim: int, reps: int, prior_on_all: bool = False, **upd) -> float:
    """Median wall time of one update on ``n`` grasps (default: 5 epochs, the paper's), a quarter of them
    successes; the prior is fitted to the successes (the default, as the active loop runs it) or to all grasps."""
    rng = np.random.default_rng(0)
    y = torch.from_numpy((rng.random(n) < 0.25).astype(np.int64))
    d = HeadData(q=torch.from_numpy((rng.normal(size=(n, 14)) * 0.2).astype(np.float32)) + model.q_mean,
                 obj=torch.randn(n, obj_dim), y=y, prior=torch.ones(n, dtype=torch.bool) if prior_on_all else y == 1)
    update_heads(model, d, HeadUpdateConfig(epochs=1, batch_size=16, prior_batch_size=16))  # warm up
    times = []
    for r in range(reps):
        t0 = time.perf_counter()
        update_heads(model, d, HeadUpdateConfig(**{"epochs": 5, "lr": 1e-5, "prior_lr": 1e-5, "batch_size": 16,
                                                   "prior_batch_size": 16, "seed": r, **upd}))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None, help="model file (default: a small one trained once, cached)")
    ap.add_argument("--ensemble-model", default=None, help="an ensemble (default: 5 members on the small model's encoder)")
    ap.add_argument("--scenes", type=int, default=24, help="scenes of the training objects to plan queries for")
    ap.add_argument("--out", default="benchmarks/results/bench_active.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model, _ = load_model(bench_model(args.model))
    names = tuple(o.name for o in ObjectRegistry.default().select("train"))
    rng = np.random.default_rng(0)
    picked = tuple(rng.choice(names, size=min(args.scenes, len(names)), replace=False))
    runner = SceneRunner(SceneSetup())
    observations = [runner.observe(j).obs for j in scene_jobs(picked, 1, seed=0)]
    arms = QueryArms(model)
    features = ObjectFeatures(model)
    arms.query("max_success", features(observations[0]), observations[0].size, seed=0)  # warm up
    times = {a: [] for a in ARMS}
    stops = {"max_success": {}, "max_uncertainty": {}}
    kink = saturated = 0
    for k, obs in enumerate(observations):
        obj = features(obs)
        for a in ARMS:
            times[a].append(arms.query(a, obj, obs.size, seed=k).time_s)
        for a, objective in (("max_success", arms.success_objective), ("max_uncertainty", arms.arm("max_uncertainty").objective)):
            r = arms.map.plan(obj, obs.size, k, objective)  # why the optimiser stopped, per arm
            stops[a][r.message] = stops[a].get(r.message, 0) + 1
            if a == "max_uncertainty":
                kink += int(abs(np.exp(r.terms["log_p_success"][0]) - 0.5) < 0.01)
                saturated += int(r.terms["log_prior"][0] > np.log(99))
    obj_dim = int(features(observations[0]).shape[1])
    ens, _ = load_model(bench_model(args.ensemble_model, ensemble=5) if args.ensemble_model is None else args.ensemble_model)
    ens_arms, ens_features = QueryArms(ens), ObjectFeatures(ens)
    ens_arms.query("bald", ens_features(observations[0]), observations[0].size, seed=0)  # warm up
    for a in registry.names():
        times.setdefault(f"{a}_ensemble", [])
    for k, obs in enumerate(observations):
        obj = ens_features(obs)
        for a in registry.names():
            times[f"{a}_ensemble"].append(ens_arms.query(a, obj, obs.size, seed=k).time_s)
    res = {
        "threads": {"threads": 1},
        "scenes": len(observations),
        "query_time_s": {a: {"median": round(float(np.median(t)), 4), "p90": round(float(np.percentile(t, 90)), 4),
                             "mean": round(float(np.mean(t)), 4)} for a, t in times.items()},
        "paper_query_time_s": {"max_success": 8.11, "max_uncertainty": 4.15, "explore": 2.53},
        "optimiser_stops": stops,
        "uncertainty_optimum_at_kink_share": round(kink / len(observations), 3),
        "uncertainty_prior_term_saturated_share": round(saturated / len(observations), 3),
        "round_update_16_grasps_s": round(_update_time(model, 16, obj_dim, 5), 4),
        "full_update_10000_grasps_s": round(_update_time(model, 10_000, obj_dim, 3), 3),
        "full_update_10000_grasps_prior_on_all_s": round(_update_time(model, 10_000, obj_dim, 1, prior_on_all=True), 3),
        "ensemble_round_update_16_plus_64_grasps_s": round(_update_time(ens, 80, obj_dim, 5, lr=1e-3, prior_lr=1e-3), 4),
        "ensemble_full_update_10000_grasps_30_epochs_s": round(_update_time(ens, 10_000, obj_dim, 1, epochs=30, lr=1e-3, prior_lr=1e-3,
                                                                           batch_size=128, prior_batch_size=64, schedule="step",
                                                                           bootstrap=True), 2),
        "targets": {"query_median_s": 0.1, "round_update_s": 0.5, "full_update_10000_s": 5.0},
    }
    write(args.out, res)


if __name__ == "__main__":
    main()
