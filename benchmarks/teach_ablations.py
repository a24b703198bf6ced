"""The teach recipe's changes, each turned off alone, at a reduced scale (issue 25): from the seed-0
initial model of a paper-scale experiment folder (``experiment --scale paper --part seed-0``), ROUNDS x
16 queries of active learning per variant (the same scenes, seed and initial model), the no-query
controls of teach and ensemble, and every final model on the built-in, novel and (with the folder's
--objects-dir) mesh test sets, paired per object.

    python benchmarks/teach_ablations.py run EXP_DIR OUT [ROUNDS]
    python benchmarks/teach_ablations.py summarise OUT --out benchmarks/results/teach_ablations.json

Per variant: success per set and pooled with object-level intervals, the paired difference to teach
and to the initial model, what the planner predicted against what its grasps achieved, the queries
without a free grasp, the updates' held-out loss, and the wall time. Resumes: finished runs and
evaluations are skipped, an unfinished run continues.
"""
import json
import sys
import time
from pathlib import Path

VARIANTS = {  # name: (recipe, recipe changes, strategy)
    "teach": ("teach", {}, "ucb"),
    "no-finetune": ("teach", {"full_schedule": "step", "full_epochs": 30, "full_lr": 1e-3}, "ucb"),
    "no-query-weight": ("teach", {"query_share": 0.0}, "ucb"),
    "no-replans": ("teach", {"replans": 0}, "ucb"),
    "no-infeasible-labels": ("teach", {"learn_infeasible": False}, "ucb"),
    "no-on-policy": ("teach", {"on_policy": []}, "ucb"),
    "no-common-draws": ("teach", {"common_draws": False}, "ucb"),
    "ensemble-rounds": ("teach", {"round_epochs": 5, "round_lr": 1e-3}, "ucb"),
    "uncertainty-alone": ("teach", {}, "uncertainty"),
    "success-alone": ("teach", {}, "success"),
    "ensemble": ("ensemble", {}, "ucb"),
    "with-fallback": ("teach", {"fallback_samples": 32}, "ucb"),
}
CONTROLS = ("teach", "ensemble")


def _setup(exp_dir: Path):
    from activegrasp.experiment.config import ExperimentConfig
    from activegrasp.planning.config import MapConfig
    from activegrasp.sim.catalogue import ObjectRegistry

    exp = json.loads((exp_dir / "experiment.json").read_text())
    c = exp["config"]
    cfg = ExperimentConfig(scale=c["scale"], seed=c["seed"], objects_dir=c.get("objects_dir"), recipe=c["recipe"])
    sz, rec = cfg.sizes, cfg.recipe_settings
    reg = ObjectRegistry.default(cfg.objects_dir)
    sets = {"builtin": (tuple(reg.names("test")), None, sz.poses_per_object), "novel": (tuple(reg.names("novel")), None, sz.poses_large)}
    if cfg.objects_dir:
        sets["meshes"] = (tuple(reg.names("dir")), cfg.objects_dir, sz.poses_large)
    mc = MapConfig(n_starts=sz.map_starts, max_iter=sz.map_iter, pessimism=rec.pessimism, n_candidates=rec.n_candidates)
    return cfg, sz, tuple(reg.names("train")), sets, mc


def run(exp_dir, out, rounds="32"):
    import dataclasses

    from activegrasp.active import ActiveConfig, SimOracle, run_active, run_control
    from activegrasp.evaluation.evaluate import EvalConfig, evaluate
    from activegrasp.rng import child_seed

    exp_dir, out = Path(exp_dir), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg, sz, train, sets, mc = _setup(exp_dir)
    from activegrasp.experiment.layout import Layout

    layout = Layout(exp_dir)
    heur = [str(layout.heuristic_set(i)) for i in range(sz.initial_sets)]
    init = layout.model("initial", 0)
    log_path = out / "log.json"
    log = json.loads(log_path.read_text()) if log_path.exists() else {"times": {}, "summaries": {}}
    from activegrasp.provenance import provenance

    log.update({"experiment": str(exp_dir), "rounds": int(rounds), "variants": VARIANTS, "run_provenance": provenance()})
    base = ActiveConfig(objects=train, rounds=int(rounds), queries_per_round=sz.queries_per_round,
                        full_update_every=sz.full_update_every, seed=child_seed(cfg.seed, 0x1EA2, 0) % (2**31), map=mc)
    observations = str(layout.observations)

    def save():
        log_path.write_text(json.dumps(log, indent=1))

    models = {"initial": init}
    for name, (recipe, changes, strategy) in VARIANTS.items():
        d = out / f"active_{name}"
        acfg = dataclasses.replace(base, recipe=recipe, recipe_changes=changes, strategy=strategy, arm_names=None)
        if not (d / "final.pt").exists():
            t0 = time.perf_counter()
            with SimOracle(acfg.setup, workers=2, observations=observations) as oracle:
                r = run_active(acfg, init, heur, d, oracle, quiet=True)
            log["summaries"][name] = {k: r[k] for k in ("arms", "infeasible_share", "near_duplicate_share", "query_success_rate",
                                                        "updates", "time_parts_s")}
            log["times"][d.name] = round(time.perf_counter() - t0, 1)
            save()
        models[name] = d / "final.pt"
    for recipe in CONTROLS:
        d = out / f"control_{recipe}"
        if not (d / "final.pt").exists():
            t0 = time.perf_counter()
            run_control(dataclasses.replace(base, recipe=recipe, arm_names=None), init, heur, d, quiet=True)
            log["times"][d.name] = round(time.perf_counter() - t0, 1)
            save()
        models[f"control-{recipe}"] = d / "final.pt"
    for kind, model in models.items():
        for set_name, (objects, objects_dir, poses) in sets.items():
            f = out / "eval" / set_name / f"{kind}.json"
            if f.exists():
                continue
            f.parent.mkdir(parents=True, exist_ok=True)
            ec = EvalConfig(objects=objects, poses_per_object=poses, planner="model", model_path=str(model), seed=cfg.seed,
                            objects_dir=objects_dir, map=mc)
            t0 = time.perf_counter()
            evaluate(ec, f, workers=2, quiet=True, observations=observations)
            log["times"][f"eval_{set_name}_{kind}"] = round(time.perf_counter() - t0, 1)
            save()
    print("done", flush=True)


def summarise(out_dir, out):
    import numpy as np

    from activegrasp.metrics import cluster_rate, paired_difference

    d = Path(out_dir)
    log = json.loads((d / "log.json").read_text())
    sets = sorted(p.name for p in (d / "eval").iterdir())
    kinds = ["initial", *VARIANTS, *(f"control-{c}" for c in CONTROLS)]
    scenes, planned = {}, {}
    for k in kinds:
        sc, pr = {}, []
        for s in sets:
            f = d / "eval" / s / f"{k}.json"
            if not f.exists():
                continue
            for r in json.loads(f.read_text())["scenes"]:
                sc[(0, f"{s}/{r['object']}", int(r["pose"]))] = bool(r["success"])
                if r.get("p_success") is not None:
                    pr.append((s, float(r["p_success"]), float(r["success"])))
        if sc:
            scenes[k], planned[k] = sc, pr

    def rate(sc):
        keys = sorted(sc)
        c = cluster_rate([sc[x] for x in keys], [x[1] for x in keys])
        return {"success_rate": c["success_rate"], "ci95_objects": c["ci95_objects"], "n_scenes": len(keys)}

    def diff(a, b):
        p = paired_difference(a, b)
        return {k: p[k] for k in ("difference", "ci95", "p_value", "survives", "wins", "losses", "n_objects")} if p else None

    res = {"run_provenance": log.get("run_provenance"), "experiment": log["experiment"], "rounds": log["rounds"], "queries": log["rounds"] * 16, "variants": log["variants"],
           "wall_time_s": log["times"], "success": {}, "differences": {}, "calibration": {}, "runs": {}}
    for k, sc in scenes.items():
        res["success"][k] = {"pooled": rate(sc), **{s: rate({x: v for x, v in sc.items() if x[1].startswith(s + "/")}) for s in sets}}
        pr = planned[k]
        res["calibration"][k] = {s: {"predicted": float(np.mean([p for t, p, _ in pr if t == s])),
                                     "achieved": float(np.mean([y for t, _, y in pr if t == s]))} for s in sets
                                 if any(t == s for t, _, _ in pr)}
        for ref in ("initial", "teach"):
            if k not in (ref, "initial") and ref in scenes:
                res["differences"][f"{k} - {ref}"] = {"pooled": diff(sc, scenes[ref]),
                                                      **{s: diff({x: v for x, v in sc.items() if x[1].startswith(s + "/")},
                                                                 {x: v for x, v in scenes[ref].items() if x[1].startswith(s + "/")})
                                                         for s in sets}}
    for pair in (("control-teach", "initial"), ("control-ensemble", "initial"), ("teach", "control-teach"),
                 ("ensemble", "control-ensemble")):
        if all(p in scenes for p in pair):
            res["differences"][f"{pair[0]} - {pair[1]}"] = {"pooled": diff(scenes[pair[0]], scenes[pair[1]])}
    for name in VARIANTS:
        run = d / f"active_{name}"
        ups = [json.loads(x) for x in (run / "updates.jsonl").read_text().splitlines()] if (run / "updates.jsonl").exists() else []
        s = log["summaries"].get(name, {})
        full = [u for u in ups if u["update"] == "full" and u.get("heldout_loss_after") is not None]
        res["runs"][name] = {"infeasible_share": s.get("infeasible_share"), "query_success_rate": s.get("query_success_rate"),
                             "pulls": {a: v["pulls"] for a, v in (s.get("arms") or {}).items()},
                             "replanned": sum(u.get("replanned", 0) for u in ups),
                             "heldout_loss": [ups[0]["heldout_loss_before"], ups[-1]["heldout_loss_after"]] if ups and
                             ups[0].get("heldout_loss_before") is not None else None,
                             "full_update_epochs_run": [u["epochs_run"] for u in full],
                             "full_update_kept_epoch": [u["clf_kept_epoch"] for u in full]}
    from _common import write

    write(out, res)


if __name__ == "__main__":
    from _common import run_or_summarise

    run_or_summarise(sys.argv, run, summarise, "usage: teach_ablations.py run EXP_DIR OUT [ROUNDS] | summarise OUT --out FILE")
