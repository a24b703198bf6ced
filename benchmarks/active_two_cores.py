"""The active stage of an experiment on both cores against one after the other: from an experiment folder that
holds the heuristic data and seed 0's initial model (``activegrasp experiment --part seed-0``, stopped or
finished), seed 0's active run made twice in one process, first planning and observing in turn in the driver
(as before issue 30), then with the next round observed during the update and the round's queries planned in
the workers; their wall times and parts, and whether the two runs' rows, logs and final weights are the same
(then every evaluation of the two models is the same too).

    python benchmarks/active_two_cores.py --experiment runs/seed-0 [--rounds N] [--workers 2] [--out benchmarks/results/active_two_cores.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
import torch

from _common import write
from activegrasp.active import SimOracle, run_active
from activegrasp.experiment.config import ExperimentConfig
from activegrasp.experiment.runner import _Experiment
from activegrasp.models import load_model
from activegrasp.runtime import Runtime

WAYS = {"in_turn": {"observe_ahead": False, "plan_in_workers": False}, "both_cores": {"observe_ahead": True, "plan_in_workers": True}}


def _same(a: Path, b: Path) -> dict:
    with h5py.File(a / "active.h5", "r") as fa, h5py.File(b / "active.h5", "r") as fb:
        rows = all(np.array_equal(fa["grasps"][k][:], fb["grasps"][k][:]) for k in ("config", "label", "arm", "reward", "model_hash"))
    ma, mb = load_model(a / "final.pt")[0].state_dict(), load_model(b / "final.pt")[0].state_dict()
    return {"rows": bool(rows), "bandit_log": (a / "bandit.jsonl").read_text() == (b / "bandit.jsonl").read_text(),
            "final_weights": all(torch.equal(v, mb[k]) for k, v in ma.items())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiment", required=True)
    ap.add_argument("--rounds", type=int, default=None, help="default: the experiment's")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/results/active_two_cores.json")
    args = ap.parse_args()
    root = Path(args.experiment)
    stored = json.loads((root / "experiment.json").read_text())["config"]
    fields = {f.name for f in dataclasses.fields(ExperimentConfig)}
    config = ExperimentConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in stored.items() if k in fields})
    exp = _Experiment(config, root, Runtime(args.workers).resolved())
    acfg = exp.active_config(0)
    if args.rounds:
        acfg = dataclasses.replace(acfg, rounds=args.rounds)
    initial = exp.layout.model("initial", 0)
    sets = [str(exp.layout.heuristic_set(i)) for i in range(config.sizes.initial_sets)]
    work = Path(tempfile.mkdtemp(prefix="two_cores_", dir=root.parent))
    runs = {}
    for name, how in WAYS.items():
        with SimOracle(acfg.setup, workers=args.workers) as oracle:
            t0 = time.perf_counter()
            s = run_active(acfg, initial, sets, work / name, oracle, quiet=True, **how)
            runs[name] = {"wall_time_s": round(time.perf_counter() - t0, 1), "time_parts_s": s.get("time_parts_s"), **how}
        print(name, runs[name], flush=True)
    write(args.out, {"experiment": str(root.resolve()), "recipe": config.recipe, "rounds": acfg.rounds,
                     "queries_per_round": acfg.queries_per_round, "workers": args.workers, "runs": runs,
                     "same": _same(work / "in_turn", work / "both_cores"),
                     "speedup": round(runs["in_turn"]["wall_time_s"] / runs["both_cores"]["wall_time_s"], 3),
                     "run_folders": str(work)})


if __name__ == "__main__":
    main()
