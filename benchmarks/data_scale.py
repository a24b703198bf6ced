"""Data at scale (issue 49, levers 1 and 2): the model's success against the size and the kind of its data.

``run``: in an experiment folder of the given scale, heuristic sets 0 ... N - 1 collected as the experiment collects
its sets (set i the same seed and objects; the paper's 10 sets are sets 0-9), and for every size in ``--sizes`` (sets;
the paper's 10 = 1x) and learning seed in ``--seeds``, a model trained on the first ``size`` sets exactly as the
experiment trains its passive models (on the frozen encoder of the seed's initial model, fitted on the first 5 sets as
the experiment's; 5 bootstrap members, 90 epochs), every seed holding out seed 0's fifth of the training objects, in a
child process whose peak memory is recorded. ``--on-policy B1,B2,...``: per seed, the self-training curve beside it
(:func:`_on_policy`: the initial model's own planned grasps, labelled by the oracle, a set's worth a round), a model
fitted at each budget as the passive ones are. Each model is evaluated on the held-out training objects (where a
size is *chosen*) and on the experiment's test sets (reported), with the experiment's scenes and planner. Sizes run
smallest first, each size's models and evaluations before the next size's data; every stage is recorded as it
finishes, so a killed run continues where it stopped.

``pool``: per test set, every point's success (object x seed interval) and its paired difference from the first
(the smallest heuristic size), the figure (success against grasps trained on, log scale, one panel per set, both
curves), the memory, disk and time each point took; ``report.json``, ``report.md``, ``report.html`` and
``data_scale.png`` in ``--out``.

    python benchmarks/data_scale.py run --out runs/data_scale --sizes 10,30,100,300 --on-policy 10,30 --seeds 0,1,2 \
        --objects-dir ../shared/objects/ycb
    python benchmarks/data_scale.py pool runs/data_scale --out benchmarks/results/data_scale
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

import _levers
from _common import machine


def _sizes(text: str) -> list[int]:
    try:
        sizes = sorted({int(v) for v in text.split(",")})
    except ValueError:
        raise SystemExit(f"--sizes {text!r}: give heuristic set counts, comma-separated (10 = the paper's data)") from None
    if not sizes or sizes[0] < 1:
        raise SystemExit(f"--sizes {text!r}: every size must be at least one set")
    return sizes


def _per_set(exp) -> int:
    return len(exp.set_objects(0)) * exp.sz.scenes_per_object * exp.sz.grasps_per_scene


def _name(size: int, k: int) -> str:
    return f"passive_n{size}_s{k}"


def run(args) -> None:
    sizes, seeds = _sizes(args.sizes), [int(v) for v in args.seeds.split(",")]
    on_policy = _sizes(args.on_policy) if args.on_policy else []
    root = Path(args.out)
    exp = _levers.experiment(root, args.scale, args.workers, args.objects_dir, seeds=max(seeds) + 1)
    study = root / "study.json"
    had = json.loads(study.read_text()) if study.exists() else {"sizes": [], "seeds": [], "on_policy": [],
                                                                 "started": time.strftime("%Y-%m-%dT%H:%M:%S")}
    study.write_text(json.dumps({**had, "study": "data_scale", "scale": args.scale, "grasps_per_set": _per_set(exp),
                                 **{k: sorted(set(had.get(k) or []) | set(v)) for k, v in
                                    (("sizes", sizes), ("seeds", seeds), ("on_policy", on_policy))}}))
    L = exp.layout
    with exp.rt.session():
        for size in sizes:
            exp.sz = dataclasses.replace(exp.sz, n_sets=max(size, exp.sz.initial_sets))
            sets = [str(p) for p in exp.heuristic_data()][:size]
            for k in seeds:
                initial = L.model("initial", k)
                exp.stage(L.learn_stage("initial", k), lambda k=k, initial=initial: _levers.train(
                    [str(L.heuristic_set(i)) for i in range(exp.sz.initial_sets)], initial, _levers.train_config(exp, k),
                    encoder_store=L.encoders), kind="learn", method="initial", seed_index=k)
                name = _name(size, k)
                model = L.root / "models" / f"{name}.pt"
                exp.stage(f"learn_{name}", lambda sets=sets, model=model, k=k, initial=initial: _levers.train(
                    sets, model, _levers.train_config(exp, k), encoder=initial, encoder_store=L.encoders),
                    kind="learn", method="passive", seed_index=k, n_sets=size)
                _levers.evaluations(exp, name, model)
        for k in seeds if on_policy else ():
            _on_policy(exp, k, on_policy)


def _on_policy(exp, k: int, budgets: list[int]) -> None:
    """Seed ``k``'s self-training curve: from its initial model, rounds of one set's worth of grasps each planned by
    the current model (the max-success arm alone, no bandit) and labelled by the oracle, the model updated after every
    round as the recipe updates it; at each budget (sets' worth of grasps in all, the initial sets included) a model
    fitted on the initial sets and the queries so far as the passive models are, and evaluated as they are."""
    from activegrasp.active import SimOracle, run_active
    from activegrasp.experiment.runner import first_queries

    L, sz = exp.layout, exp.sz
    per_set = _per_set(exp)
    if min(budgets) <= sz.initial_sets:
        raise SystemExit(f"--on-policy: every budget must be above the {sz.initial_sets} initial sets")
    rounds = max(budgets) - sz.initial_sets
    initial = L.model("initial", k)
    initial_sets = [str(L.heuristic_set(i)) for i in range(sz.initial_sets)]
    run_dir = L.root / f"onpolicy_s{k}"
    exp.sz = dataclasses.replace(sz, rounds=rounds, queries_per_round=per_set, full_update_every=1)
    acfg = exp.active_config(k, strategy="success")
    exp.sz = sz

    def active() -> dict:
        with SimOracle(acfg.setup, **exp.rt.sim) as oracle:
            return run_active(acfg, initial, initial_sets, run_dir, oracle, quiet=True, device=exp.rt.device)

    exp.stage(f"onpolicy_run_s{k}", active, kind="learn", method="onpolicy", seed_index=k)
    for b in budgets:
        name = f"onpolicy_n{b}_s{k}"
        queries = L.root / "onpolicy" / f"first_{b}_s{k}.h5"
        model = L.root / "models" / f"{name}.pt"

        def fit(b=b, queries=queries, model=model) -> dict:
            queries.parent.mkdir(exist_ok=True)
            if not queries.exists():
                first_queries(run_dir / "active.h5", (b - sz.initial_sets) * per_set, queries)
            return _levers.train([*initial_sets, str(queries)], model, _levers.train_config(exp, k), encoder=initial,
                                 encoder_store=L.encoders)

        exp.stage(f"learn_{name}", fit, kind="learn", method="onpolicy", seed_index=k, n_sets=b)
        _levers.evaluations(exp, name, model)


def _disk_mb(root: Path, size: int) -> float:
    from activegrasp.experiment.layout import Layout

    return sum(Layout(root).heuristic_set(i).stat().st_size for i in range(size)) / 2**20


ARMS = {"heuristic": "passive_n{n}_s{k}", "on-policy": "onpolicy_n{n}_s{k}"}
"""The curves: heuristic grasps (lever 1), the model's own planned grasps (lever 2); each model's name."""


def pool(args) -> None:
    root = Path(args.folder)
    study = json.loads((root / "study.json").read_text())
    stages = json.loads((root / "stages.json").read_text())
    seeds = study["seeds"]
    budgets = {"heuristic": study["sizes"], "on-policy": study.get("on_policy") or []}
    learned = {(a, n, k): stages[f"learn_{ARMS[a].format(n=n, k=k)}"] for a, ns in budgets.items() for n in ns for k in seeds
               if f"learn_{ARMS[a].format(n=n, k=k)}" in stages}
    points = [(a, n) for a, ns in budgets.items() for n in ns if any((a, n, k) in learned for k in seeds)]
    label = {p: f"{p[1]}" if p[0] == "heuristic" else f"{p[1]} on-policy" for p in points}
    test_sets = sorted({p.name for p in (root / "eval").iterdir() if p.is_dir()}, key=lambda s: (s != _levers.HELDOUT, s))
    keyed = {t: {p: {} for p in points} for t in test_sets}
    for t in test_sets:
        for a, n in points:
            for k in seeds:
                f = root / "eval" / t / f"{ARMS[a].format(n=n, k=k)}.json"
                if f.is_file():
                    keyed[t][(a, n)].update(_levers.scenes(f, k))
    tests = [t for t in test_sets if t != _levers.HELDOUT]
    keyed["all tests"] = {p: {(k[0], f"{t}/{k[1]}", k[2]): v for t in tests for k, v in keyed[t][p].items()} for p in points}
    reference = label[points[0]]
    table = {t: _levers.against({label[p]: keyed[t][p] for p in points if keyed[t][p]}, reference) for t in keyed}

    def mean_of(p, key):
        return float(np.mean([learned[(*p, k)][key] for k in seeds if (*p, k) in learned]))

    cost = {label[p]: {"curve": p[0], "sets": p[1], "grasps_trained": mean_of(p, "n_train_grasps"),
                       "disk_mb": round(_disk_mb(root, p[1]), 1) if p[0] == "heuristic" else None,
                       "train_peak_rss_mb": round(max(learned[(*p, k)].get("peak_rss_mb", 0) for k in seeds if (*p, k) in learned), 1),
                       "train_time_s": round(mean_of(p, "wall_time_s"), 1),
                       "seeds": [k for k in seeds if (*p, k) in learned]} for p in points}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _figure(table, cost, out / "data_scale.png")
    report = {"study": study, "points": list(cost), "reference": reference, "table": table, "cost": cost,
              "choice_on": _levers.HELDOUT, "figure": "data_scale.png",
              "heuristic_stage_s": sum(v["wall_time_s"] for v in stages.values() if v.get("kind") == "heuristic"),
              "on_policy_runs_s": {k: v["wall_time_s"] for k, v in stages.items() if k.startswith("onpolicy_run_")}}
    _levers.write_report(out, report, _markdown(report))


def _figure(table: dict, cost: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = list(table)
    fig, axes = plt.subplots(1, len(sets), figsize=(3.3 * len(sets), 3.3), sharey=True, squeeze=False)
    for ax, t in zip(axes[0], sets, strict=True):
        for curve, style in (("heuristic", "o-"), ("on-policy", "s--")):
            names = [n for n, c in cost.items() if c["curve"] == curve and n in table[t]]
            if not names:
                continue
            rs = [table[t][n]["success"] for n in names]
            y = [r["success_rate"] for r in rs]
            err = np.array([[r["success_rate"] - r["ci95_objects"][0], r["ci95_objects"][1] - r["success_rate"]] for r in rs]).T
            ax.errorbar([cost[n]["grasps_trained"] for n in names], y, yerr=err, fmt=style, capsize=3, label=curve)
        ax.set_xscale("log")
        ax.set_title(t)
        ax.set_xlabel("grasps trained on")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def _machine_line(m: dict) -> str:
    cpu = m.get("cpu") or {}
    return f"{cpu.get('model', '?')} (family/model {cpu.get('family_model', '?')}), {m.get('logical_cpus', '?')} logical CPUs"


def _markdown(r: dict) -> str:
    m = machine()
    lines = ["# Data at scale: the model against the size and the kind of its data", "",
             f"Scale `{r['study']['scale']}`, seeds {r['study']['seeds']}; sizes in sets' worth of grasps (10 = the paper's data), "
             "heuristic grasps (lever 1) or, beside the initial model's heuristic sets, grasps the model planned itself and the "
             "oracle labelled (on-policy, lever 2). "
             f"The choice is read on `{r['choice_on']}` (each model's held-out training objects); the test sets report. "
             f"Intervals resample objects x seeds; differences are paired with the first row ({r['reference']} sets).", "",
             "![success against data size](data_scale.png)", ""]
    for t, rows in r["table"].items():
        lines += [f"## {t}", "", "| data (sets) | grasps | success [%] | 95 % interval | minus reference [pts] | interval | p | verdict |",
                  "|---|---|---|---|---|---|---|---|"]
        for s, row in rows.items():
            su, d = row["success"], row.get("minus_reference")
            diff = _levers.diff_cells(d)
            lines.append(f"| {s} | {r['cost'][s]['grasps_trained']:.0f} | {_pct(su['success_rate'])} | "
                         f"[{_pct(su['ci95_objects'][0])}, {_pct(su['ci95_objects'][1])}] | " + " | ".join(diff) + " |")
        lines.append("")
    lines += ["## What each size took", "", "| data (sets) | heuristic data on disk [MB] | training peak memory [MB] | training time [s] | seeds |",
              "|---|---|---|---|---|"]
    for s, c in r["cost"].items():
        lines.append(f"| {s} | {c['disk_mb']} | {c['train_peak_rss_mb']} | {c['train_time_s']} | {c['seeds']} |")
    lines += ["", f"Heuristic collection: {r['heuristic_stage_s'] / 60:.1f} min in all; on-policy runs (s): "
              f"{r['on_policy_runs_s'] or 'none'}. Machine: {_machine_line(m)}.", ""]
    return "\n".join(lines)


def _options(r) -> None:
    r.add_argument("--sizes", default="10,30,100,300", help="heuristic set counts, comma-separated (10: the paper's)")
    r.add_argument("--seeds", default="0,1,2")
    r.add_argument("--on-policy", default="", help="budgets of the self-training curve, in sets' worth of grasps in all "
                                                  "(each above the 5 initial sets; empty: none)")

if __name__ == "__main__":
    _levers.main(__doc__, run, pool, _options)
