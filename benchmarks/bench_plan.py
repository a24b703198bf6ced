"""Planning speed figures (measured, not asserted), on the path users run: ``ModelPlanner.plan_one``
on perceived simulated scenes (object features + MAP inference, as ``activegrasp plan`` and
``evaluate`` call it), with torch's default thread count in this process, as a user has it. Also the
objective reached by the batched multi-start planner against single-start plans restarted for the
same wall time, and the same plans with a 5-member ensemble (predictive mean and lower confidence
bound) against one network, on one thread, each with the optimiser's loop in NumPy (the default) and with
autograd's gradient (as before), in one run.

    python benchmarks/bench_plan.py [--model M.pt --ensemble-model E.pt] [--objects test] [--poses 5] [--out benchmarks/results/bench_plan.json]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from _common import bench_model, write
from activegrasp.models import load_model
from activegrasp.pipeline.scene import SceneRunner, SceneSetup, scene_jobs
from activegrasp.planning.map_inference import MapConfig
from activegrasp.planning.model_planner import ModelPlanner
from activegrasp.sim.catalogue import ObjectRegistry


def _joint_space(ens, observations, args) -> dict:
    """One plan (``plan_one``: features, starts, MAP) in the robot's joints against one in the palm's pose, the same
    model (the ensemble's lower bound, kappa 1), scenes and seeds, on one thread."""
    from activegrasp.planning.joint_space import JointSpacePlanner
    from activegrasp.sim.robot import RobotKinematics

    mc = MapConfig(n_starts=args.starts, max_iter=args.max_iter, pessimism=1.0)
    kin = RobotKinematics(robots_dir=args.robots_dir, download=False)
    out = {}
    for name, planner in (("palm", ModelPlanner(ens, mc)), ("joints", JointSpacePlanner(ens, mc, kin))):
        planner.plan_one(observations[0], seed=10_000)
        ts = []
        for k, obs in enumerate(observations):
            t0 = time.perf_counter()
            planner.plan_one(obs, seed=k)
            ts.append(time.perf_counter() - t0)
        out[name] = {"median_s": round(float(np.median(ts)), 4), "p90_s": round(float(np.percentile(ts, 90)), 4)}
    out["joints_over_palm"] = round(out["joints"]["median_s"] / out["palm"]["median_s"], 2)
    out["target_joints_median_s"] = 0.1
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None, help="model file (default: a small one trained once, cached)")
    ap.add_argument("--objects", default="test", help="object selection (default: the 8 test objects)")
    ap.add_argument("--poses", type=int, default=5, help="scenes per object")
    ap.add_argument("--ensemble-model", default=None, help="an ensemble model file (default: 5 members on the small model's encoder)")
    ap.add_argument("--starts", type=int, default=MapConfig().n_starts)
    ap.add_argument("--max-iter", type=int, default=MapConfig().max_iter)
    ap.add_argument("--robots-dir", default=None, help="MuJoCo Menagerie's folders: adds planning in the robot's joints "
                    "(the 5-member ensemble's lower bound, one thread) against the palm's pose on the same scenes")
    ap.add_argument("--out", default="benchmarks/results/bench_plan.json")
    args = ap.parse_args()
    model, _ = load_model(bench_model(args.model))
    names = tuple(o.name for o in ObjectRegistry.default().select(args.objects))
    runner = SceneRunner(SceneSetup())
    observations = [runner.observe(job).obs for job in scene_jobs(names, args.poses, seed=0)]
    multi = ModelPlanner(model, MapConfig(n_starts=args.starts, max_iter=args.max_iter))
    single = ModelPlanner(model, MapConfig(n_starts=1, max_iter=args.max_iter))
    multi.plan_one(observations[-1], seed=10_000)  # warm up torch and SciPy once
    times, gains, wins, single_runs = [], [], 0, []
    for k, obs in enumerate(observations):
        t0 = time.perf_counter()
        p = multi.plan_one(obs, seed=k)  # a new observation: its features are computed here
        t_multi = time.perf_counter() - t0
        times.append(t_multi)
        best, n, t0 = -np.inf, 0, time.perf_counter()
        while time.perf_counter() - t0 < t_multi or n == 0:
            best = max(best, single.plan_one(obs, seed=1000 * k + n).meta["objective"])
            n += 1
        single_runs.append(n)
        gains.append(p.meta["objective"] - best)
        wins += p.meta["objective"] >= best
    t = np.array(times)
    n_default = torch.get_num_threads()
    torch.set_num_threads(1)  # the same plans on one core (a fresh planner: features computed again)
    one = ModelPlanner(model, MapConfig(n_starts=args.starts, max_iter=args.max_iter))
    t1 = []
    for k, obs in enumerate(observations):
        t0 = time.perf_counter()
        one.plan_one(obs, seed=k)
        t1.append(time.perf_counter() - t0)
    # one network against a 5-member ensemble: the same scenes and seeds, one thread, features precomputed
    ens, _ = load_model(bench_model(args.ensemble_model, ensemble=5) if args.ensemble_model is None else args.ensemble_model)
    kinds = {"k1_map": (model, 0.0), f"k{ens.n_members}_mean": (ens, 0.0), f"k{ens.n_members}_lcb1": (ens, 1.0)}
    kind_times, gradients = {}, {}
    for name, (m, kappa) in kinds.items():
        planner = ModelPlanner(m, MapConfig(n_starts=args.starts, max_iter=args.max_iter, pessimism=kappa))
        feats = [planner.object_features(obs).clone() for obs in observations]
        planner.map.plan(feats[0], observations[0].size, seed=10_000)
        by_gradient = {}
        for numpy_gradient in (True, False):  # the optimiser's loop in NumPy, and as it was: autograd
            planner.map.objective.numpy_gradient = numpy_gradient
            ts, n_eval = [], []
            for k, (obs, f) in enumerate(zip(observations, feats, strict=True)):
                t0 = time.perf_counter()
                r = planner.map.plan(f, obs.size, seed=k)
                ts.append(time.perf_counter() - t0)
                n_eval.append(r.n_evaluations)
            by_gradient["numpy" if numpy_gradient else "autograd"] = {
                "median_s": round(float(np.median(ts)), 4), "evaluations_median": float(np.median(n_eval))}
        kind_times[name] = by_gradient["numpy"]["median_s"]
        gradients[name] = {**by_gradient, "autograd_over_numpy": round(by_gradient["autograd"]["median_s"] / kind_times[name], 2)}
    res = {
        "threads": {"torch_default_threads": n_default},
        "path": "ModelPlanner.plan_one (object features + MAP), default torch threads in the caller",
        "scenes": len(observations), "starts": args.starts, "max_iter": args.max_iter,
        "plan_time_median_s": round(float(np.median(t)), 4),
        "plan_time_p90_s": round(float(np.percentile(t, 90)), 4),
        "plan_time_median_one_thread_s": round(float(np.median(t1)), 4),
        "plan_time_p90_one_thread_s": round(float(np.percentile(t1, 90)), 4),
        "single_start_restarts_in_equal_time_mean": round(float(np.mean(single_runs)), 2),
        "objective_gain_over_single_start_equal_time_mean": round(float(np.mean(gains)), 3),
        "objective_gain_over_single_start_equal_time_median": round(float(np.median(gains)), 3),
        "multi_start_at_least_as_good_fraction": round(wins / len(observations), 3),
        "target_median_one_thread_s": 0.05,
        "map_median_one_thread_by_model_s": kind_times,
        "ensemble_over_one_network_ratio": {k: round(v / kind_times["k1_map"], 2) for k, v in kind_times.items()},
        "map_one_thread_by_gradient": gradients,
        "target_ensemble": "K = 5 under 2x K = 1 and under 0.08 s on one core",
    }
    if args.robots_dir:
        res["robot_joints"] = _joint_space(ens, observations, args)
    write(args.out, res)


if __name__ == "__main__":
    main()
