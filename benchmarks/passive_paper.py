"""Heuristic and passive model (seed 0) at paper scale on the built-in, novel and mesh test sets, and the
comparison of two such runs (the before / after measurement of a change to the world).

    python benchmarks/passive_paper.py run OUT OBJECTS_DIR CACHE_DIR      # 10 heuristic sets, initial +
        # passive models, 6 evaluations; resumable (finished files are kept); about 45 min on 2 cores
    python benchmarks/passive_paper.py compare BEFORE AFTER --out benchmarks/results/world_coverage.json

Run ``run`` from a checkout of each commit to compare (each with the same OBJECTS_DIR), then ``compare``:
success with object-level intervals per run, and the paired per-object difference after - before.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np

from activegrasp.collect import CollectConfig, collect
from activegrasp.evaluation.evaluate import EvalConfig, evaluate
from activegrasp.experiment.config import SCALE_PRESETS
from activegrasp.planning.config import MapConfig
from activegrasp.rng import child_seed
from activegrasp.sim.catalogue import ObjectRegistry
from activegrasp.training import TrainConfig, train_model


def load_log(out: Path) -> dict:
    return json.loads((out / "log.json").read_text()) if (out / "log.json").exists() else {"times": {}}


def stage_logger(out: Path, log: dict):
    """``stage(name, fn)``: runs fn, records its wall time in ``log`` and writes ``out/log.json``."""
    def stage(name, fn):
        t0 = time.perf_counter()
        r = fn()
        log["times"][name] = round(time.perf_counter() - t0, 1)
        print(name, log["times"][name], flush=True)
        (out / "log.json").write_text(json.dumps(log, indent=1))
        return r
    return stage


def heuristic_sets(out: Path, cache, log: dict, stage) -> list[str]:
    """The experiment's 10 paper-scale heuristic sets (its seeds and object shares), collected unless present."""
    sz = SCALE_PRESETS["paper"]
    reg = ObjectRegistry.default(None, cache_dir=cache)
    train = tuple(reg.names("train"))
    k = getattr(sz, "objects_per_set", None)
    log["train_objects"] = len(train)

    def set_objects(i):
        if k is None or k >= len(train):
            return train
        order = np.random.default_rng(child_seed(0, 0x0B5E7) % (2**31)).permutation(len(train))
        return tuple(train[order[(i * k + j) % len(train)]] for j in range(k))

    sets = []
    for i in range(sz.n_sets):
        p = out / f"heuristic_{i}.h5"
        sets.append(str(p))
        if p.exists() and f"heuristic_{i}" in log["times"]:
            continue
        cfg = CollectConfig(objects=set_objects(i), scenes_per_object=sz.scenes_per_object, grasps_per_scene=sz.grasps_per_scene,
                            seed=child_seed(0, 0x5E7, i) % (2**31))
        s = stage(f"heuristic_{i}", lambda cfg=cfg, p=p: collect(cfg, p, workers=2, quiet=True, cache_dir=cache))
        log.setdefault("heuristic_sets", []).append({"n_grasps": s["n_grasps"], "n_success": s["n_success"], "n_infeasible": s["n_infeasible"]})
    return sets


def start(out, ycb, cache):
    """The run folder, the paper scale, the object registry (with ``ycb``), the log, its stage runner and
    the 10 heuristic sets (collected unless present)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log = load_log(out)
    stage = stage_logger(out, log)
    return out, SCALE_PRESETS["paper"], ObjectRegistry.default(ycb, cache_dir=cache), log, stage, heuristic_sets(out, cache, log, stage)


def run(out, ycb, cache):
    out, sz, reg, log, stage, sets = start(out, ycb, cache)
    seed0 = child_seed(0, 0x1EA2, 0) % (2**31)
    tc = TrainConfig(epochs=sz.epochs, ae_epochs=sz.ae_epochs, seed=seed0, heldout_fraction=0.2, ensemble=1)
    if not (out / "initial.pt").exists():
        stage("initial", lambda: train_model(sets[: sz.initial_sets], out / "initial.pt", tc, quiet=True))
    if not (out / "passive.pt").exists():
        stage("passive", lambda: train_model(sets, out / "passive.pt", tc, encoder=str(out / "initial.pt"), quiet=True))
    mc = MapConfig(n_starts=sz.map_starts, max_iter=sz.map_iter)
    test_sets = {"builtin": (tuple(reg.names("test")), None, sz.poses_per_object), "novel": (tuple(reg.names("novel")), None, sz.poses_large),
                 "meshes": (tuple(reg.names("dir")), ycb, sz.poses_large)}
    for set_name, (objs, odir, poses) in test_sets.items():
        for method in ("heuristic", "passive"):
            f = out / f"eval_{set_name}_{method}.json"
            if f.exists():
                continue
            ec = EvalConfig(objects=objs, poses_per_object=poses, planner="heuristic" if method == "heuristic" else "model",
                            model_path=None if method == "heuristic" else str(out / "passive.pt"), seed=0, objects_dir=odir, map=mc)
            r = stage(f"eval_{set_name}_{method}", lambda ec=ec, f=f: evaluate(ec, f, workers=2, quiet=True, cache_dir=cache,
                                                                              observations=str(out / "observations")))
            log.setdefault("eval", {})[f"{set_name}/{method}"] = r["overall"]
            (out / "log.json").write_text(json.dumps(log, indent=1))
    print("done", flush=True)


def _scenes(path: Path) -> dict:
    return {(0, r["object"], int(r["pose"])): bool(r["success"]) for r in json.loads(path.read_text())["scenes"]}


def compare(before: str, after: str, out: str) -> None:
    from activegrasp.metrics import paired_difference

    res = {"before": str(before), "after": str(after), "runs": {}, "after_minus_before": {}}
    for name, d in (("before", Path(before)), ("after", Path(after))):
        log = json.loads((d / "log.json").read_text())
        hs = log["heuristic_sets"]
        n, s = sum(h["n_grasps"] for h in hs), sum(h["n_success"] for h in hs)
        run = {"train_objects": log["train_objects"], "heuristic_sets": {"n_grasps": n, "n_success": s, "success_rate": s / n,
               "infeasible_rate": sum(h["n_infeasible"] for h in hs) / n}, "wall_time_s": log["times"], "eval": {}}
        for f in sorted(d.glob("eval_*.json")):
            o = json.loads(f.read_text())["overall"]
            run["eval"][f.stem[5:]] = {k: o[k] for k in ("success_rate", "ci95_objects", "n", "n_objects", "effective_n", "design_effect")}
        res["runs"][name] = run
    for f in sorted(Path(after).glob("eval_*.json")):
        b = Path(before) / f.name
        if b.exists():
            res["after_minus_before"][f.stem[5:]] = paired_difference(_scenes(f), _scenes(b))
    from _common import write

    write(out, res)


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "run":
        run(*sys.argv[2:])
    elif len(sys.argv) == 6 and sys.argv[1] == "compare" and sys.argv[4] == "--out":
        compare(sys.argv[2], sys.argv[3], sys.argv[5])
    else:
        sys.exit("usage: passive_paper.py run OUT OBJECTS_DIR CACHE_DIR | compare BEFORE AFTER --out FILE")
