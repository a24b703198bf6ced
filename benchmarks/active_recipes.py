"""The two recipes of the active learner side by side (issue 19), at a reduced scale: from the
paper-scale initial models of ``ensemble_paper.py`` (one network for the paper recipe, the 5-member
ensemble for the ensemble recipe), ROUNDS x 16 queries of active learning and the no-query control,
then the initial, active and control models on the built-in and novel test sets, paired per object.

    python benchmarks/active_recipes.py run RUN_DIR OUT [ROUNDS]   # RUN_DIR: ensemble_paper.py's folder
    python benchmarks/active_recipes.py summarise OUT --out benchmarks/results/active_recipes.json

Per recipe: success with object-level intervals, active - initial and active - control (paired,
objects resampled), the arms' pulls, rewards and query success, the share of queries without a free
grasp and of near-duplicates, the updates' mean change of the predictions, the 14-D entropy of the
queries against heuristic subsets of the same size, and the wall time of the active stage.
"""
import json
import sys
import time
from pathlib import Path

from activegrasp.active import ActiveConfig, SimOracle, run_active, run_control
from activegrasp.evaluation.evaluate import EvalConfig, evaluate
from activegrasp.experiment.config import RECIPES, SCALE_PRESETS
from activegrasp.planning.config import MapConfig
from activegrasp.rng import child_seed
from activegrasp.sim.catalogue import ObjectRegistry

MODELS = {"paper": "initial_k1_s0.pt", "ensemble": "initial_k5_s0.pt"}  # the recipes' kinds of model
ABLATIONS = ("bald", "thompson", "success")
"""The ensemble recipe's runs with one arm alone in place of UCB (the same scenes, seed and initial model)."""
TEST_SETS = ("builtin", "novel")


def run(run_dir, out, rounds="32"):
    run_dir, out = Path(run_dir), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sz = SCALE_PRESETS["paper"]
    reg = ObjectRegistry.default()
    heur = [str(run_dir / f"heuristic_{i}.h5") for i in range(sz.initial_sets)]
    log_path = out / "log.json"
    log = json.loads(log_path.read_text()) if log_path.exists() else {"times": {}}
    log["heuristic_dir"] = str(run_dir)
    for name, model_file in MODELS.items():
        rec = RECIPES[name]
        mc = MapConfig(n_starts=sz.map_starts, max_iter=sz.map_iter, pessimism=rec.pessimism, n_candidates=rec.n_candidates)
        cfg = ActiveConfig(objects=tuple(reg.names("train")), rounds=int(rounds), queries_per_round=sz.queries_per_round,
                           full_update_every=sz.full_update_every, seed=child_seed(0, 0x1EA2, 0) % (2**31), map=mc, recipe=name)
        init = run_dir / model_file
        for kind in ("active", "control"):
            d = out / f"{kind}_{name}"
            if not (d / "final.pt").exists():
                t0 = time.perf_counter()
                if kind == "active":
                    with SimOracle(cfg.setup, workers=2, observations=str(out / "observations")) as oracle:
                        r = run_active(cfg, init, heur, d, oracle, quiet=True)
                    log[f"active_{name}_summary"] = {k: r[k] for k in ("arms", "infeasible_share", "near_duplicate_share", "updates",
                                                                       "query_success_rate")}
                else:
                    run_control(cfg, init, heur, d, quiet=True)
                log["times"][d.name] = round(time.perf_counter() - t0, 1)
                log_path.write_text(json.dumps(log, indent=1))
        evals = [("initial", init), ("active", out / f"active_{name}" / "final.pt"), ("control", out / f"control_{name}" / "final.pt")]
        if name == "ensemble":
            import dataclasses

            for strategy in ABLATIONS:
                d = out / f"ablation_{strategy}"
                if not (d / "final.pt").exists():
                    t0 = time.perf_counter()
                    with SimOracle(cfg.setup, workers=2, observations=str(out / "observations")) as oracle:
                        r = run_active(dataclasses.replace(cfg, strategy=strategy), init, heur, d, oracle, quiet=True)
                    log[f"ablation_{strategy}_summary"] = {k: r[k] for k in ("arms", "infeasible_share", "near_duplicate_share",
                                                                             "query_success_rate")}
                    log["times"][d.name] = round(time.perf_counter() - t0, 1)
                    log_path.write_text(json.dumps(log, indent=1))
                evals.append((f"ablation-{strategy}", d / "final.pt"))
        for kind, model in evals:
            for set_name in TEST_SETS:
                f = out / f"eval_{set_name}_{kind}_{name}.json"
                if f.exists():
                    continue
                objs = tuple(reg.names("test" if set_name == "builtin" else "novel"))
                poses = sz.poses_per_object if set_name == "builtin" else sz.poses_large
                ec = EvalConfig(objects=objs, poses_per_object=poses, planner="model", model_path=str(model), seed=0, map=mc)
                t0 = time.perf_counter()
                evaluate(ec, f, workers=2, quiet=True, observations=str(run_dir / "observations"))
                log["times"][f.stem] = round(time.perf_counter() - t0, 1)
                log_path.write_text(json.dumps(log, indent=1))
    print("done", flush=True)


def summarise(out_dir, out):
    import numpy as np

    from activegrasp.evaluation.entropy import entropy_table, read_configs
    from activegrasp.metrics import cluster_rate, paired_difference

    d = Path(out_dir)
    log = json.loads((d / "log.json").read_text())
    res = {"run": str(d), "wall_time_s": log["times"], "recipes": {}}

    def scenes(f):
        return {(0, r["object"], int(r["pose"])): bool(r["success"]) for r in json.loads(f.read_text())["scenes"]}

    for name in MODELS:
        block = {"active": log.get(f"active_{name}_summary"), "eval": {}, "differences": {},
                 "ablations": {s: log.get(f"ablation_{s}_summary") for s in ABLATIONS if name == "ensemble"}}
        kinds = ("initial", "active", "control", *(f"ablation-{s}" for s in ABLATIONS))
        for set_name in TEST_SETS:
            sc = {k: scenes(d / f"eval_{set_name}_{k}_{name}.json") for k in kinds
                  if (d / f"eval_{set_name}_{k}_{name}.json").exists()}
            for k, v in sc.items():
                keys = sorted(v)
                c = cluster_rate([v[x] for x in keys], [x[1] for x in keys])
                block["eval"][f"{set_name}/{k}"] = {"success_rate": c["success_rate"], "ci95_objects": c["ci95_objects"], "n": len(keys)}
            for a, b in (("active", "initial"), ("active", "control"), ("control", "initial"),
                         *((f"ablation-{s}", "active") for s in ABLATIONS)):
                if a in sc and b in sc:
                    block["differences"][f"{set_name}/{a}-{b}"] = paired_difference(sc[a], sc[b])
        run = d / f"active_{name}"
        if (run / "active.h5").exists():
            sets = sorted(Path(log["heuristic_dir"]).glob("heuristic_*.h5"))
            heur = np.concatenate([read_configs(p) for p in sets]) if sets else None
            q = read_configs(run / "active.h5")
            from activegrasp.errors import DatasetError

            try:
                block["entropy"] = entropy_table(q, heur, subsets=4, seed=0) if heur is not None else entropy_table(q)
            except DatasetError as exc:  # too few queries for a 14-D fit
                block["entropy"] = {"skipped": str(exc)}
        res["recipes"][name] = block
    from _common import write

    write(out, res)


if __name__ == "__main__":
    from _common import run_or_summarise

    run_or_summarise(sys.argv, run, summarise, "usage: active_recipes.py run RUN_DIR OUT [ROUNDS] | summarise OUT --out FILE")
