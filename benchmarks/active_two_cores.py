"""The active stage of an experiment on both cores against one after the other: from an experiment folder that
holds the heuristic data and seed K's initial model (``activegrasp experiment --part seed-K``, stopped or
finished), seed K's active run made in one process in each of ``--ways``:

- ``in_turn``: planning and observing in turn in the driver (as before issue 30), the optimiser's loop on
  autograd's gradient (as before the NumPy loop);
- ``both_cores``: the next round observed during the update and the round's queries planned in the workers,
  autograd's gradient: the same arithmetic as ``in_turn``, so the same rows, logs and final weights;
- ``both_cores_numpy``: the same with the optimiser's loop in NumPy (today's default; equal to rounding, so
  other queries where an optimisation is sensitive to the last bits).

Their wall times and parts, whether rows, logs and final weights are the same as the first way's, and with
``--evaluate`` each way's final model on the experiment's test sets (its scenes) with the paired difference
over objects against the first way's. With ``--control``, the no-query control (updates alone, each needing the
last, so nothing to plan or observe beside them) at one torch thread and at ``--workers`` threads.

    python benchmarks/active_two_cores.py --experiment runs/seed-0 [--seed K] [--rounds N] [--workers 2]
        [--ways in_turn,both_cores_numpy] [--evaluate] [--control] [--out benchmarks/results/active_two_cores.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
import torch

from _common import write
from activegrasp.active import SimOracle, run_active, run_control
from activegrasp.experiment.config import ExperimentConfig
from activegrasp.experiment.runner import _Experiment
from activegrasp.metrics import paired_difference
from activegrasp.models import load_model
from activegrasp.planning.numpy_objective import AUTOGRAD_ENV, NumpyGradient
from activegrasp.runtime import Runtime

# how the run is made, and whether the optimiser's loop takes the NumPy gradient (driver and workers alike)
WAYS = {"in_turn": ({"observe_ahead": False, "plan_in_workers": False}, False),
        "both_cores": ({"observe_ahead": True, "plan_in_workers": True}, False),
        "both_cores_numpy": ({"observe_ahead": True, "plan_in_workers": True}, True)}


def _same(a: Path, b: Path) -> dict:
    with h5py.File(a / "active.h5", "r") as fa, h5py.File(b / "active.h5", "r") as fb:
        rows = all(np.array_equal(fa["grasps"][k][:], fb["grasps"][k][:]) for k in ("config", "label", "arm", "reward", "model_hash"))
    ma, mb = load_model(a / "final.pt")[0].state_dict(), load_model(b / "final.pt")[0].state_dict()
    return {"rows": bool(rows), "bandit_log": (a / "bandit.jsonl").read_text() == (b / "bandit.jsonl").read_text(),
            "final_weights": all(torch.equal(v, mb[k]) for k, v in ma.items())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiment", required=True)
    ap.add_argument("--seed", type=int, default=0, help="which seed part's initial model (default 0)")
    ap.add_argument("--rounds", type=int, default=None, help="default: the experiment's")
    ap.add_argument("--ways", default=",".join(WAYS), help=f"which, in order, comma-separated (default all: {', '.join(WAYS)})")
    ap.add_argument("--evaluate", action="store_true", help="evaluate each way's final model on the experiment's test sets")
    ap.add_argument("--control", action="store_true", help="also time the no-query control at 1 and --workers torch threads")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/results/active_two_cores.json")
    args = ap.parse_args()
    root = Path(args.experiment)
    stored = json.loads((root / "experiment.json").read_text())["config"]
    fields = {f.name for f in dataclasses.fields(ExperimentConfig)}
    config = ExperimentConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in stored.items() if k in fields})
    exp = _Experiment(config, root, Runtime(args.workers).resolved())
    ways = [w.strip() for w in args.ways.split(",")]
    if not ways or any(w not in WAYS for w in ways):
        raise SystemExit(f"--ways {args.ways!r}: give some of {', '.join(WAYS)}, comma-separated")
    k = args.seed
    acfg = exp.active_config(k)
    if args.rounds:
        acfg = dataclasses.replace(acfg, rounds=args.rounds)
    initial = exp.layout.model("initial", k)
    sets = [str(exp.layout.heuristic_set(i)) for i in range(config.sizes.initial_sets)]
    work = Path(tempfile.mkdtemp(prefix="two_cores_", dir=root.parent))
    runs = {}
    for name in ways:
        how, numpy_gradient = WAYS[name]
        os.environ[AUTOGRAD_ENV] = "" if numpy_gradient else "1"  # read by the workers, which this oracle starts
        NumpyGradient.numpy_gradient = numpy_gradient
        with SimOracle(acfg.setup, workers=args.workers) as oracle:
            t0 = time.perf_counter()
            s = run_active(acfg, initial, sets, work / name, oracle, quiet=True, **how)
            runs[name] = {"wall_time_s": round(time.perf_counter() - t0, 1), "time_parts_s": s.get("time_parts_s"), **how,
                          "numpy_gradient": numpy_gradient}
        print(name, runs[name], flush=True)
    first = ways[0]
    for name in ways[1:]:
        runs[name]["same_as_" + first] = _same(work / first, work / name)
        runs[name]["speedup_over_" + first] = round(runs[first]["wall_time_s"] / runs[name]["wall_time_s"], 3)
    if args.evaluate:
        NumpyGradient.numpy_gradient = True  # every model evaluated as `evaluate` plans today
        os.environ[AUTOGRAD_ENV] = ""
        scenes = {}
        for name in ways:
            res = {}
            for set_name, (objects, objects_dir) in exp.test_sets.items():
                f = work / name / f"eval_{set_name}.json"
                res[set_name] = exp.evaluate(objects, objects_dir, config.poses_of(set_name), str(work / name / "final.pt"), f)
                for sc in json.loads(f.read_text())["scenes"]:
                    scenes.setdefault(name, {})[(0, f"{set_name}/{sc['object']}", int(sc["pose"]))] = bool(sc["success"])
            runs[name]["evaluation"] = {"success": round(float(np.mean(list(scenes[name].values()))), 4), "sets": res}
            print(name, runs[name]["evaluation"]["success"], flush=True)
        for name in ways[1:]:
            runs[name]["evaluation"]["minus_" + first] = paired_difference(scenes[name], scenes[first])
    record = {"experiment": str(root.resolve()), "recipe": config.recipe, "seed": k, "rounds": acfg.rounds,
              "queries_per_round": acfg.queries_per_round, "workers": args.workers, "runs": runs, "run_folders": str(work)}
    write(args.out, record)  # the ways' figures first: the control's come after
    controls = {}
    if args.control:
        threads = torch.get_num_threads()
        for n in dict.fromkeys((1, args.workers)):
            torch.set_num_threads(n)
            t0 = time.perf_counter()
            c = run_control(acfg, initial, sets, work / f"control_t{n}", quiet=True)
            controls[f"threads_{n}"] = {"wall_time_s": round(time.perf_counter() - t0, 1), "time_parts_s": c.get("time_parts_s")}
            print(f"control threads={n}", controls[f"threads_{n}"], flush=True)
        torch.set_num_threads(threads)
        if len(controls) == 2:
            a, b = controls["threads_1"], controls[f"threads_{args.workers}"]
            b["speedup_over_threads_1"] = round(a["wall_time_s"] / b["wall_time_s"], 3)
    if controls:
        write(args.out, {**record, "control": controls})


if __name__ == "__main__":
    main()
