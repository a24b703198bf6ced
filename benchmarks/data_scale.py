"""Data at scale (issue 49, lever 1): the passive model's success against the size of its heuristic data.

``run``: in an experiment folder of the given scale, heuristic sets 0 ... N - 1 collected as the experiment collects
its sets (set i the same seed and objects; the paper's 10 sets are sets 0-9), and for every size in ``--sizes`` (sets;
the paper's 10 = 1x) and learning seed in ``--seeds``, a model trained on the first ``size`` sets exactly as the
experiment trains its passive models (its own autoencoder, 5 bootstrap members, 90 epochs), every seed holding out
seed 0's fifth of the training objects, in a child process whose peak memory is recorded. Each model is evaluated on its held-out
training objects (where a size is *chosen*) and on the experiment's test sets (reported), with the experiment's
scenes and planner. Sizes run smallest first, each size's models and evaluations before the next size's data; every
stage is recorded as it finishes, so a killed run continues where it stopped.

``pool``: per test set, every size's success (object x seed interval) and its paired difference from the smallest
size, the figure (success against heuristic grasps, log scale, one panel per set), the memory and disk each size
took; ``report.json``, ``report.md``, ``report.html`` and ``data_scale.png`` in ``--out``.

    python benchmarks/data_scale.py run --out runs/data_scale --sizes 10,30,100,300 --seeds 0,1,2 --objects-dir ../shared/objects/ycb
    python benchmarks/data_scale.py pool runs/data_scale --out benchmarks/results/data_scale
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

import _levers
from _common import machine, write


def _sizes(text: str) -> list[int]:
    try:
        sizes = sorted({int(v) for v in text.split(",")})
    except ValueError:
        raise SystemExit(f"--sizes {text!r}: give heuristic set counts, comma-separated (10 = the paper's data)") from None
    if not sizes or sizes[0] < 1:
        raise SystemExit(f"--sizes {text!r}: every size must be at least one set")
    return sizes


def _name(size: int, k: int) -> str:
    return f"passive_n{size}_s{k}"


def run(args) -> None:
    sizes, seeds = _sizes(args.sizes), [int(v) for v in args.seeds.split(",")]
    root = Path(args.out)
    exp = _levers.experiment(root, args.scale, args.workers, args.objects_dir, seeds=max(seeds) + 1)
    study = root / "study.json"
    if not study.exists():
        study.write_text(json.dumps({"study": "data_scale", "scale": args.scale, "sizes": sizes, "seeds": seeds,
                                     "grasps_per_set": exp.sz.objects_per_set * exp.sz.grasps_per_scene
                                     if exp.sz.objects_per_set else None, "started": time.strftime("%Y-%m-%dT%H:%M:%S")}))
    with exp.rt.session():
        for size in sizes:
            exp.sz = dataclasses.replace(exp.sz, n_sets=size)
            sets = [str(p) for p in exp.heuristic_data()]
            for k in seeds:
                name = _name(size, k)
                model = exp.layout.root / "models" / f"{name}.pt"
                exp.stage(f"learn_{name}", lambda sets=sets, model=model, k=k: _levers.train(sets, model, _levers.train_config(exp, k)),
                          kind="learn", method="passive", seed_index=k, n_sets=size)
                _levers.evaluations(exp, name, model)


def _disk_mb(root: Path, size: int) -> float:
    from activegrasp.experiment.layout import Layout

    return sum(Layout(root).heuristic_set(i).stat().st_size for i in range(size)) / 2**20


def pool(args) -> None:
    root = Path(args.folder)
    study = json.loads((root / "study.json").read_text())
    stages = json.loads((root / "stages.json").read_text())
    sizes, seeds = study["sizes"], study["seeds"]
    learned = {(s, k): stages[f"learn_{_name(s, k)}"] for s in sizes for k in seeds if f"learn_{_name(s, k)}" in stages}
    sizes = [s for s in sizes if any((s, k) in learned for k in seeds)]
    test_sets = sorted({p.name for p in (root / "eval").iterdir() if p.is_dir()}, key=lambda s: (s != _levers.HELDOUT, s))
    keyed = {set_name: {s: {} for s in sizes} for set_name in test_sets}
    for set_name in test_sets:
        for s in sizes:
            for k in seeds:
                f = root / "eval" / set_name / f"{_name(s, k)}.json"
                if f.is_file():
                    keyed[set_name][s].update(_levers.scenes(f, k))
    tests = [t for t in test_sets if t != _levers.HELDOUT]
    keyed["all tests"] = {s: {(k[0], f"{t}/{k[1]}", k[2]): v for t in tests for k, v in keyed[t][s].items()} for s in sizes}
    table = {t: _levers.against({str(s): keyed[t][s] for s in sizes if keyed[t][s]}, str(sizes[0])) for t in keyed}
    grasps = {s: float(np.mean([learned[(s, k)]["n_train_grasps"] for k in seeds if (s, k) in learned])) for s in sizes}
    cost = {str(s): {"heuristic_grasps_trained": grasps[s], "disk_mb": round(_disk_mb(root, s), 1),
                     "train_peak_rss_mb": round(max(learned[(s, k)].get("peak_rss_mb", 0) for k in seeds if (s, k) in learned), 1),
                     "train_time_s": round(float(np.mean([learned[(s, k)]["wall_time_s"] for k in seeds if (s, k) in learned])), 1),
                     "seeds": [k for k in seeds if (s, k) in learned]} for s in sizes}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _figure(table, cost, sizes, out / "data_scale.png")
    report = {"study": study, "sizes": [str(s) for s in sizes], "reference": str(sizes[0]), "table": table, "cost": cost,
              "choice_on": _levers.HELDOUT, "figure": "data_scale.png",
              "heuristic_stage_s": sum(v["wall_time_s"] for k, v in stages.items() if v.get("kind") == "heuristic")}
    write(out / "report.json", report)
    md = _markdown(report)
    (out / "report.md").write_text(md)
    from activegrasp.experiment.report import _html

    (out / "report.html").write_text(_html(md))


def _figure(table: dict, cost: dict, sizes: list[int], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = list(table)
    fig, axes = plt.subplots(1, len(sets), figsize=(3.2 * len(sets), 3.2), sharey=True, squeeze=False)
    for ax, t in zip(axes[0], sets, strict=True):
        xs = [cost[str(s)]["heuristic_grasps_trained"] for s in sizes if str(s) in table[t]]
        rs = [table[t][str(s)]["success"] for s in sizes if str(s) in table[t]]
        y = [r["success_rate"] for r in rs]
        err = np.array([[r["success_rate"] - r["ci95_objects"][0], r["ci95_objects"][1] - r["success_rate"]] for r in rs]).T
        ax.errorbar(xs, y, yerr=err, marker="o", capsize=3)
        ax.set_xscale("log")
        ax.set_title(t)
        ax.set_xlabel("heuristic grasps trained on")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success (passive model)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def _markdown(r: dict) -> str:
    m = machine()
    lines = ["# Data at scale: the passive model against the size of its heuristic data", "",
             f"Scale `{r['study']['scale']}`, seeds {r['study']['seeds']}; sizes in heuristic sets (10 = the paper's data). "
             f"The choice is read on `{r['choice_on']}` (each model's held-out training objects); the test sets report. "
             f"Intervals resample objects x seeds; differences are paired with the smallest size ({r['reference']} sets).", "",
             "![success against data size](data_scale.png)", ""]
    for t, rows in r["table"].items():
        lines += [f"## {t}", "", "| sets | grasps | success [%] | 95 % interval | minus reference [pts] | interval | p | verdict |",
                  "|---|---|---|---|---|---|---|---|"]
        for s, row in rows.items():
            su, d = row["success"], row.get("minus_reference")
            diff = ("-", "-", "-", "reference") if d is None else (
                f"{100 * d['difference']:+.1f}", f"[{100 * d['ci95'][0]:+.1f}, {100 * d['ci95'][1]:+.1f}]", f"{d['p_value']:.3f}", d["verdict"])
            lines.append(f"| {s} | {r['cost'][s]['heuristic_grasps_trained']:.0f} | {_pct(su['success_rate'])} | "
                         f"[{_pct(su['ci95_objects'][0])}, {_pct(su['ci95_objects'][1])}] | " + " | ".join(diff) + " |")
        lines.append("")
    lines += ["## What each size took", "", "| sets | disk [MB] | training peak memory [MB] | training time [s] | seeds |", "|---|---|---|---|---|"]
    for s, c in r["cost"].items():
        lines.append(f"| {s} | {c['disk_mb']} | {c['train_peak_rss_mb']} | {c['train_time_s']} | {c['seeds']} |")
    lines += ["", f"Heuristic collection: {r['heuristic_stage_s'] / 60:.1f} min in all. Machine: {m.get('cpu', '')}.", ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("run", help="collect, train and evaluate (resumable)")
    r.add_argument("--out", required=True)
    r.add_argument("--sizes", default="10,30,100,300", help="heuristic set counts, comma-separated (10: the paper's)")
    r.add_argument("--seeds", default="0,1,2")
    r.add_argument("--scale", default="paper")
    r.add_argument("--objects-dir", default=None, help="the YCB meshes (a test set)")
    r.add_argument("--workers", type=int, default=2)
    p = sub.add_parser("pool", help="the table, figure and report")
    p.add_argument("folder")
    p.add_argument("--out", required=True)
    args = ap.parse_args()
    (run if args.what == "run" else pool)(args)


if __name__ == "__main__":
    main()
