"""Plans ahead against the chain (issue 48): round r + 1 planned with the model before round r's update, while that
update runs (recipe ``plan_ahead``), against Algorithm 1's chain, on the same seeds, paired over objects.

``run``: from an experiment folder holding the heuristic data and seed K's initial model (``activegrasp experiment
--part seed-K``, stopped once ``initial_sK`` is stored, or finished), seed K's active run made in one process in
each of ``--ways`` (``chain``: the recipe as it is; ``ahead``: with ``plan_ahead``), both cores as the experiment
runs it (a two-process oracle, observations ahead, plans in the workers); each way's wall time and parts, and
its models at the experiment's label-efficiency points (the round checkpoints at a quarter, half and three
quarters of the run) and its final model evaluated on the experiment's test sets, on the experiment's scenes.
``--chain-records DIR``: a merged experiment of the same settings (``benchmarks/results/decisive_default``) whose
seed-K evaluations stand for the chain's where the chain is not run here (the run's ``bandit.jsonl`` compared
with the records' where it is, to show the two are the same run).

``pool``: the seed records pooled: per point (equal labels, the final model) and test set, ahead − chain paired
over objects x seeds (:func:`activegrasp.metrics.paired_difference`), the verdict (*level*: no difference
survives, on any set or pooled, and every point's mean difference pooled over the test sets is within ±2 points)
and the wall time saved.

    python benchmarks/plan_ahead.py run --experiment runs/ah_s0 --seed 0 [--objects-dir DIR] [--ways chain,ahead]
        [--chain-records benchmarks/results/decisive_default] --out benchmarks/results/plan_ahead/seed_0.json
    python benchmarks/plan_ahead.py pool benchmarks/results/plan_ahead/seed_*.json --out benchmarks/results/plan_ahead.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import write

WAYS = {"chain": {}, "ahead": {"plan_ahead": True}}
LEVEL = 0.02  # the bound on every mean difference for "level"


def _experiment(root: Path, workers: int, objects_dir: str | None):
    """The part's experiment; an objects folder it names by reference is ``objects_dir`` (checked by its digest)."""
    from activegrasp.experiment.config import ExperimentConfig
    from activegrasp.experiment.runner import _Experiment
    from activegrasp.portable import folder_ref, is_ref
    from activegrasp.runtime import Runtime

    stored = json.loads((root / "experiment.json").read_text())["config"]
    fields = {f.name for f in dataclasses.fields(ExperimentConfig)}
    c = {k: (tuple(v) if isinstance(v, list) else v) for k, v in stored.items() if k in fields}
    if is_ref(c.get("objects_dir")):
        if not objects_dir or folder_ref(objects_dir) != c["objects_dir"]:
            raise SystemExit(f"--experiment {root} was run on the objects folder {c['objects_dir']}: give it with --objects-dir")
        c["objects_dir"] = objects_dir
    return _Experiment(ExperimentConfig(**c), root, Runtime(workers).resolved())


def _scenes(path: Path) -> dict[str, int]:
    """``object#pose`` -> success of an evaluation record."""
    return {f"{sc['object']}#{int(sc['pose'])}": int(bool(sc["success"])) for sc in json.loads(path.read_text())["scenes"]}


def _points(exp) -> list[str]:
    M = exp.sz.queries_per_round
    return [str(r * M) for r in exp.quarters()] + ["final"]


def _evaluate(exp, run_dir: Path, out_dir: Path) -> dict:
    """point -> test set -> scenes, each of the run's models evaluated as the experiment does."""
    M, res = exp.sz.queries_per_round, {}
    models = {str(r * M): run_dir / "checkpoints" / f"round_{r:04d}.pt" for r in exp.quarters()} | {"final": run_dir / "final.pt"}
    for point, model in models.items():
        for set_name, (objects, objects_dir) in exp.test_sets.items():
            f = out_dir / f"eval_{point}_{set_name}.json"
            exp.evaluate(objects, objects_dir, exp.config.poses_of(set_name), str(model), f)
            res.setdefault(point, {})[set_name] = _scenes(f)
    return res


def _recorded(exp, records: Path, k: int) -> dict:
    """The same points from a merged experiment's checked-in evaluations of seed ``k``'s active run."""
    from activegrasp.experiment.layout import Layout

    L, M, res = Layout(records), exp.sz.queries_per_round, {}
    for set_name in exp.test_sets:
        for r in exp.quarters():
            res.setdefault(str(r * M), {})[set_name] = _scenes(L.label_file("active", k, r * M, set_name))
        res.setdefault("final", {})[set_name] = _scenes(L.eval_file(set_name, "active", k))
    return res


def run(args) -> None:
    from activegrasp.active import SimOracle, run_active

    root, k = Path(args.experiment), args.seed
    exp = _experiment(root, args.workers, args.objects_dir)
    ways = [w.strip() for w in args.ways.split(",")]
    if not ways or any(w not in WAYS for w in ways):
        raise SystemExit(f"--ways {args.ways!r}: give some of {', '.join(WAYS)}, comma-separated")
    initial = exp.layout.model("initial", k)
    if not initial.is_file():
        raise SystemExit(f"--experiment {root}: no initial model of seed {k} ({initial}); run its part until initial_s{k} is stored")
    sets = [str(exp.layout.heuristic_set(i)) for i in range(exp.sz.initial_sets)]
    work = Path(args.work or tempfile.mkdtemp(prefix="plan_ahead_", dir=root.parent))
    record = {"experiment": str(root.resolve()), "recipe": exp.config.recipe, "seed": k, "rounds": exp.sz.rounds,
              "queries_per_round": exp.sz.queries_per_round, "workers": args.workers, "points": _points(exp),
              "test_sets": {s: len(objs) for s, (objs, _) in exp.test_sets.items()}, "ways": {}}
    for name in ways:
        acfg = exp.active_config(k, recipe_changes=WAYS[name])
        with SimOracle(acfg.setup, workers=args.workers) as oracle:
            t0 = time.perf_counter()
            s = run_active(acfg, initial, sets, work / name, oracle, quiet=True)
            wall = time.perf_counter() - t0
        way = {"recipe_changes": WAYS[name], "wall_time_s": round(wall, 1), "time_parts_s": s.get("time_parts_s"),
               "n_queries": s.get("n_queries"), "query_success": s.get("query_success")}
        if name == "chain" and args.chain_records:
            recorded = Path(args.chain_records) / f"active_s{k}" / "bandit.jsonl"
            way["same_run_as_records"] = recorded.is_file() and recorded.read_text() == (work / name / "bandit.jsonl").read_text()
        print(name, {a: b for a, b in way.items() if a != "time_parts_s"}, flush=True)
        t0 = time.perf_counter()
        way["scenes"] = _evaluate(exp, work / name, work / f"{name}_eval")
        way["evaluation_wall_time_s"] = round(time.perf_counter() - t0, 1)
        record["ways"][name] = way
        write(args.out, {**record, "run_folders": str(work)})  # each way's figures as soon as they are in
    if "chain" not in ways and args.chain_records:
        record["ways"]["chain"] = {"from_records": str(Path(args.chain_records)), "scenes": _recorded(exp, Path(args.chain_records), k)}
    if {"chain", "ahead"} <= set(ways):
        record["speedup_ahead_over_chain"] = round(record["ways"]["chain"]["wall_time_s"] / record["ways"]["ahead"]["wall_time_s"], 3)
    write(args.out, {**record, "run_folders": str(work)})


def _keyed(records: list[dict], way: str, point: str, set_name: str | None) -> dict:
    """(seed, set/object, pose) -> success over the seed records, one set or all (None)."""
    out = {}
    for rec in records:
        for s, scenes in rec["ways"][way]["scenes"][point].items():
            if set_name in (None, s):
                for key, ok in scenes.items():
                    obj, pose = key.rsplit("#", 1)
                    out[(rec["seed"], f"{s}/{obj}", int(pose))] = bool(ok)
    return out


def pool(args) -> None:
    from activegrasp.metrics import paired_difference

    records = sorted((json.loads(Path(p).read_text()) for p in args.records), key=lambda r: r["seed"])
    records = [r for r in records if {"chain", "ahead"} <= set(r["ways"])]
    if not records:
        raise SystemExit("no seed record holds both ways")
    points, sets = records[0]["points"], list(records[0]["test_sets"])
    table = {}
    for point in points:
        for set_name in [*sets, None]:
            a, b = _keyed(records, "ahead", point, set_name), _keyed(records, "chain", point, set_name)
            d = paired_difference(a, b)
            d.pop("per_object", None)
            table[f"{point}/{set_name or 'all'}"] = {"ahead": float(np.mean(list(a.values()))), "chain": float(np.mean(list(b.values()))),
                                                      "ahead_minus_chain": d}
    survives = [k for k, v in table.items() if v["ahead_minus_chain"].get("survives")]
    # the verdict's bound on the mean differences: at each point, pooled over the test sets (one set's 8-44
    # objects at three seeds move by more than 2 points between any two runs; they are shown, not judged)
    outside = [k for k, v in table.items() if k.endswith("/all") and abs(v["ahead_minus_chain"]["difference"]) > LEVEL]
    timed = [r for r in records if "wall_time_s" in r["ways"]["chain"] and "wall_time_s" in r["ways"]["ahead"]]
    times = {r["seed"]: {w: r["ways"][w]["wall_time_s"] for w in ("chain", "ahead")} for r in timed}
    saved = {"per_seed": times,
             "speedup_ahead_over_chain": [round(t["chain"] / t["ahead"], 3) for t in times.values()],
             "saved_s_mean": round(float(np.mean([t["chain"] - t["ahead"] for t in times.values()])), 1) if times else None}
    verdict = "level" if not survives and not outside else "not level"
    out = {"seeds": [r["seed"] for r in records], "points": points, "test_sets": records[0]["test_sets"], "table": table,
           "differences_surviving": survives, f"mean_differences_beyond_{LEVEL}": outside, "verdict": verdict,
           "wall_time": saved, "chain_from_records": {r["seed"]: r["ways"]["chain"].get("from_records") for r in records},
           "chain_same_run_as_records": {r["seed"]: r["ways"]["chain"].get("same_run_as_records") for r in records}}
    write(args.out, out)
    for key, v in table.items():
        d = v["ahead_minus_chain"]
        print(f"{key:>18}: ahead {v['ahead']:.3f} chain {v['chain']:.3f}  diff {d['difference']:+.3f} "
              f"[{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}] p={d['p_value']:.3f} {d['verdict']}")
    print("verdict:", verdict, "| speedup ahead/chain per seed:", saved["speedup_ahead_over_chain"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("run", help="one seed's runs and evaluations")
    r.add_argument("--experiment", required=True)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--ways", default="chain,ahead")
    r.add_argument("--chain-records", default=None, help="a merged experiment of these settings (its seed's chain evaluations)")
    r.add_argument("--objects-dir", default=None, help="the objects folder the part names by reference")
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--work", default=None, help="where the run folders go (default: a new folder beside --experiment)")
    r.add_argument("--out", required=True)
    p = sub.add_parser("pool", help="the seed records pooled")
    p.add_argument("records", nargs="+")
    p.add_argument("--out", default="benchmarks/results/plan_ahead.json")
    args = ap.parse_args()
    (run if args.what == "run" else pool)(args)


if __name__ == "__main__":
    main()
