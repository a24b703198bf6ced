"""One network against an ensemble (issue 18) on paper-scale heuristic data: passive and initial
models, several head seeds on one shared encoder, every planner objective, on the built-in, novel and
mesh test sets with object-level statistics.

    python benchmarks/ensemble_paper.py run OUT OBJECTS_DIR CACHE_DIR [SEEDS [AE_EPOCHS [ENCODERS]]]
    python benchmarks/ensemble_paper.py summarise OUT --out benchmarks/results/ensemble.json

``run`` collects the experiment's 10 paper-scale heuristic sets (as ``passive_paper.py``), trains one
encoder (the initial sets' shape-completion autoencoder, AE_EPOCHS epochs, default 10: the paper's 30
did not fit a session beside the rest), then for each head seed a one-network and a 5-member model on
the initial sets and on all 10 sets (the passive model), and evaluates each with the planners below
on the same scenes; resumable (finished files are kept). ``summarise`` gives, per model and
planner, success with object-level intervals per seed and pooled over seeds (objects x seeds
resampled), the spread across seeds, predicted vs achieved success on the planned grasps, and the
paired ensemble - one network differences. With ENCODERS > 1, ENCODERS - 1 more encoders (other
autoencoder seeds) get a one-network and an ensemble passive model with head seed 0 (``enc{e}``
methods): the spread that the encoder's seed adds beside the heads'.
"""
import json
import sys
from pathlib import Path

import numpy as np

from activegrasp.evaluation.evaluate import EvalConfig, evaluate
from activegrasp.planning.config import MapConfig
from activegrasp.rng import child_seed
from activegrasp.training import TrainConfig, train_model
from passive_paper import load_log, start

PLANNERS = {  # name -> (members, bootstrap, MapConfig changes)
    "one_network_map": (1, False, {}),
    "ensemble_mean": (5, True, {}),
    "ensemble_lcb1": (5, True, {"pessimism": 1.0}),
    "ensemblenb_mean": (5, False, {}),
    "ensemblenb_lcb1": (5, False, {"pessimism": 1.0}),
}


def model_name(method: str, k: int, bootstrap: bool, s: int) -> str:
    return f"{method}_k{k}{'' if bootstrap or k == 1 else 'nb'}_s{s}"
MODELS = ("passive", "initial")


def run(out, ycb, cache, seeds="3", ae_epochs="10", encoders="1"):
    out, sz, reg, log, stage, sets = start(out, ycb, cache)
    enc = out / "encoder.pt"
    if not enc.exists():
        tc = TrainConfig(epochs=sz.epochs, ae_epochs=int(ae_epochs), seed=child_seed(0, 0x1EA2, 0) % (2**31), ensemble=1)
        stage("encoder", lambda: train_model(sets[: sz.initial_sets], enc, tc, quiet=True))
    test_sets = {"builtin": (tuple(reg.names("test")), None, sz.poses_per_object),
                 "novel": (tuple(reg.names("novel")), None, sz.poses_large),
                 "meshes": (tuple(reg.names("dir")), ycb, sz.poses_large)}
    for s in range(int(seeds)):
        for method in MODELS:
            data = sets if method == "passive" else sets[: sz.initial_sets]
            for k, boot in sorted({(m, b) for m, b, _ in PLANNERS.values()}):
                model = out / f"{model_name(method, k, boot, s)}.pt"
                if not model.exists():
                    tc = TrainConfig(epochs=sz.epochs, ae_epochs=0, seed=child_seed(0, 0x1EA2, s) % (2**31), heldout_fraction=0.2,
                                     ensemble=k, bootstrap=boot)
                    r = stage(model.stem, lambda tc=tc, model=model, data=data: train_model(data, model, tc, encoder=str(enc), quiet=True))
                    log.setdefault("train", {})[model.stem] = {key: v for key, v in r.items() if key.startswith("heldout.")}
            for planner, (k, boot, changes) in PLANNERS.items():
                mc = MapConfig(n_starts=sz.map_starts, max_iter=sz.map_iter, **changes)
                for set_name, (objs, odir, poses) in test_sets.items():
                    f = out / f"eval_{set_name}_{method}_{planner}_s{s}.json"
                    if f.exists():
                        continue
                    ec = EvalConfig(objects=objs, poses_per_object=poses, planner="model", model_path=str(out / f"{model_name(method, k, boot, s)}.pt"),
                                    seed=0, objects_dir=odir, map=mc)
                    stage(f.stem, lambda ec=ec, f=f: evaluate(ec, f, workers=2, quiet=True, cache_dir=cache,
                                                               observations=str(out / "observations")))
    for e in range(1, int(encoders)):
        enc_e = out / f"encoder_{e}.pt"
        if not enc_e.exists():
            tc = TrainConfig(epochs=sz.epochs, ae_epochs=int(ae_epochs), seed=child_seed(0, 0x1EA2, 100 + e) % (2**31), ensemble=1)
            stage(enc_e.stem, lambda tc=tc, enc_e=enc_e: train_model(sets[: sz.initial_sets], enc_e, tc, quiet=True))
        for planner in ("one_network_map", "ensemble_lcb1", "ensemblenb_lcb1"):
            k, boot, changes = PLANNERS[planner]
            model = out / f"{model_name(f'enc{e}', k, boot, 0)}.pt"
            if not model.exists():
                tc = TrainConfig(epochs=sz.epochs, ae_epochs=0, seed=child_seed(0, 0x1EA2, 0) % (2**31), heldout_fraction=0.2,
                                 ensemble=k, bootstrap=boot)
                r = stage(model.stem, lambda tc=tc, model=model, enc_e=enc_e: train_model(sets, model, tc, encoder=str(enc_e), quiet=True))
                log.setdefault("train", {})[model.stem] = {key: v for key, v in r.items() if key.startswith("heldout.")}
            mc = MapConfig(n_starts=sz.map_starts, max_iter=sz.map_iter, **changes)
            for set_name, (objs, odir, poses) in test_sets.items():
                f = out / f"eval_{set_name}_enc{e}_{planner}_s0.json"
                if not f.exists():
                    ec = EvalConfig(objects=objs, poses_per_object=poses, planner="model", model_path=str(model), seed=0,
                                    objects_dir=odir, map=mc)
                    stage(f.stem, lambda ec=ec, f=f: evaluate(ec, f, workers=2, quiet=True, cache_dir=cache,
                                                               observations=str(out / "observations")))
    print("done", flush=True)


def _scenes(path: Path, seed) -> dict:
    return {(seed, r["object"], int(r["pose"])): r for r in json.loads(path.read_text())["scenes"]}


def summarise(out_dir: str, out: str) -> None:
    from activegrasp.metrics import cluster_rate, expected_calibration_error, paired_difference

    d = Path(out_dir)
    log = load_log(d)
    res = {"run": str(d), "wall_time_s": log["times"], "train": log.get("train", {}), "eval": {}, "ensemble_minus_one_network": {}}
    files = sorted(d.glob("eval_*_s[0-9]*.json"))
    groups: dict[tuple, dict] = {}
    for f in files:
        set_name, method, *planner, seed = f.stem[5:].split("_")
        groups.setdefault((set_name, method, "_".join(planner)), {}).update(_scenes(f, int(seed[1:])))
    for (set_name, method, planner), scenes in sorted(groups.items()):
        keys = sorted(scenes, key=repr)
        succ = [bool(scenes[k]["success"]) for k in keys]
        seeds = sorted({k[0] for k in keys})
        per_seed = []
        for s in seeds:
            ks = [k for k in keys if k[0] == s]
            c = cluster_rate([scenes[k]["success"] for k in ks], [k[1] for k in ks])
            per_seed.append({"seed": s, "success_rate": c["success_rate"], "ci95_objects": c["ci95_objects"]})
        pooled = cluster_rate(succ, [k[1] for k in keys], [k[0] for k in keys])
        executed = [scenes[k] for k in keys if not scenes[k]["planning_failure"] and scenes[k].get("p_success") is not None]
        pred = np.array([r["p_success"] for r in executed])
        got = np.array([r["success"] for r in executed], dtype=float)
        res["eval"][f"{set_name}/{method}/{planner}"] = {
            "n_seeds": len(seeds), "n_objects": pooled["n_objects"], "n": len(keys),
            "success_rate": pooled["success_rate"], "ci95_objects_seeds": pooled["ci95_objects"],
            "std_across_seeds": float(np.std([p["success_rate"] for p in per_seed], ddof=1)) if len(seeds) > 1 else None,
            "per_seed": per_seed,
            "planned_predicted": float(pred.mean()) if len(pred) else None,
            "planned_achieved": float(got.mean()) if len(got) else None,
            "planned_ece": expected_calibration_error(got, pred) if len(pred) else None,
            "planning_failures": sum(scenes[k]["planning_failure"] for k in keys)}
    for (set_name, method, planner), scenes in sorted(groups.items()):
        base = groups.get((set_name, method, "one_network_map"))
        if planner == "one_network_map" or base is None:
            continue
        res["ensemble_minus_one_network"][f"{set_name}/{method}/{planner}"] = paired_difference(
            {k: bool(v["success"]) for k, v in scenes.items()}, {k: bool(v["success"]) for k, v in base.items()})
    res["bootstrap_minus_no_bootstrap"] = {}
    for (set_name, method, planner), scenes in sorted(groups.items()):
        nb = groups.get((set_name, method, planner.replace("ensemble_", "ensemblenb_")))
        if planner.startswith("ensemble_") and nb is not None:
            res["bootstrap_minus_no_bootstrap"][f"{set_name}/{method}/{planner}"] = paired_difference(
                {k: bool(v["success"]) for k, v in scenes.items()}, {k: bool(v["success"]) for k, v in nb.items()})
    # where the spread comes from: head seeds (one encoder) against encoder seeds (head seed 0)
    res["spread"] = {}
    for (set_name, method, planner), scenes in sorted(groups.items()):
        if method != "passive":
            continue
        encs = [g for (sn, m, pl), g in groups.items() if sn == set_name and pl == planner and m.startswith("enc")]
        if not encs:
            continue

        def rate(sc, seed):
            v = [bool(x["success"]) for k, x in sc.items() if k[0] == seed]
            return float(np.mean(v)) if v else None

        by_encoder = [rate(scenes, 0), *[rate(g, 0) for g in encs]]
        by_heads = [p["success_rate"] for p in res["eval"][f"{set_name}/{method}/{planner}"]["per_seed"]]
        res["spread"][f"{set_name}/{planner}"] = {
            "heads_seeds_rates": by_heads, "std_heads": float(np.std(by_heads, ddof=1)) if len(by_heads) > 1 else None,
            "encoder_seeds_rates": by_encoder, "std_encoders": float(np.std(by_encoder, ddof=1)) if len(by_encoder) > 1 else None}
    from _common import write

    write(out, res)


if __name__ == "__main__":
    if len(sys.argv) in (5, 6, 7, 8) and sys.argv[1] == "run":
        run(*sys.argv[2:])
    elif len(sys.argv) == 5 and sys.argv[1] == "summarise" and sys.argv[3] == "--out":
        summarise(sys.argv[2], sys.argv[4])
    else:
        sys.exit("usage: ensemble_paper.py run OUT OBJECTS_DIR CACHE_DIR [SEEDS [AE_EPOCHS [ENCODERS]]] | summarise OUT --out FILE")
