"""The planner's budget (issue 49, lever 4): one set of trained models planned with more starts, with prior samples
ranked by the classifier before the refinement (a start pool), with best-of-N candidates and with other weights of
the lower confidence bound; success, calibration and planning time against the recipe's planner, on the same scenes.

``run``: in a study folder of the paper-scale experiment's settings (its test sets and scenes), every model of
``--models K=PATH,...`` (seed K's final model, e.g. an experiment's ``active_sK/final.pt``) evaluated with each
variant of ``--variants`` (:data:`VARIANTS`: changes of the experiment's planner) on the model's held-out training
objects (where a variant is *chosen*) and on every test set (reported); each evaluation a recorded stage, so a killed
run goes on where it stopped.

``pool``: per test set, each variant's success (object x seed interval), its paired difference from ``default``,
the median planning time per scene and the calibration gap (mean predicted p_success of the planned grasps minus
their success); report.json/md/html in ``--out``.

    python benchmarks/planner_budget.py run --out runs/planner_budget --models 0=runs/s0/active_s0/final.pt,1=... \\
        --objects-dir ../shared/objects/ycb
    python benchmarks/planner_budget.py pool runs/planner_budget --out benchmarks/results/planner_budget
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

import _levers

VARIANTS = {
    "default": {},
    "starts-64": {"n_starts": 64},
    "starts-256": {"n_starts": 256},
    "pool-256": {"start_pool": 256},
    "pool-1024": {"start_pool": 1024},
    "candidates-256": {"n_candidates": 256},
    "kappa-0": {"pessimism": 0.0},
    "kappa-0.5": {"pessimism": 0.5},
    "kappa-2": {"pessimism": 2.0},
}
"""Planner changes, each alone, against the recipe's planner (16 starts, 40 iterations, kappa 1 for the ensemble)."""


def _models(text: str) -> dict[int, Path]:
    out = {}
    for item in text.split(","):
        k, sep, path = item.partition("=")
        if not sep or not k.strip().isdigit() or not Path(path).is_file():
            raise SystemExit(f"--models: {item!r} is not SEED=PATH of a checkpoint file")
        out[int(k)] = Path(path)
    return out


def run(args) -> None:
    models = _models(args.models)
    names = [v.strip() for v in args.variants.split(",")]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        raise SystemExit(f"--variants: {', '.join(unknown)} unknown; known: {', '.join(VARIANTS)}")
    exp = _levers.experiment(Path(args.out), args.scale, args.workers, args.objects_dir, seeds=max(models) + 1)
    study = Path(args.out) / "study.json"
    had = json.loads(study.read_text()) if study.exists() else {}
    study.write_text(json.dumps({"study": "planner_budget", "variants": sorted(set(had.get("variants", [])) | set(names)),
                                 "models": {**had.get("models", {}), **{str(k): str(p.resolve()) for k, p in models.items()}},
                                 "base_planner": dataclasses.asdict(exp.map_config)}))
    with exp.rt.session():
        for name in names:
            cfg = dataclasses.replace(exp.map_config, **VARIANTS[name])
            for k, model in models.items():
                _levers.evaluations(exp, f"{name}_s{k}", model, map_config=cfg)


def _scene_rows(path: Path) -> list[dict]:
    return json.loads(path.read_text())["scenes"]


def pool(args) -> None:
    root = Path(args.folder)
    study = json.loads((root / "study.json").read_text())
    seeds = sorted(int(k) for k in study["models"])
    variants = [v for v in VARIANTS if v in study["variants"]]
    sets = sorted({p.name for p in (root / "eval").iterdir() if p.is_dir()}, key=lambda s: (s != _levers.HELDOUT, s))
    table, timing = {}, {}
    for t in [*sets, "all tests"]:
        keyed, rows_of = {}, {}
        for v in variants:
            keyed[v], rows_of[v] = {}, []
            for s in (sets if t == "all tests" else [t]):
                if t == "all tests" and s == _levers.HELDOUT:
                    continue
                for k in seeds:
                    f = root / "eval" / s / f"{v}_s{k}.json"
                    if f.is_file():
                        keyed[v].update({(k, f"{s}/{o}", p): ok for (_, o, p), ok in _levers.scenes(f, k).items()})
                        rows_of[v] += _scene_rows(f)
        table[t] = _levers.against({v: keyed[v] for v in variants if keyed[v]}, "default")
        for v in variants:
            rows = rows_of[v]
            if not rows or v not in table[t]:
                continue
            p = [r["p_success"] for r in rows if r.get("p_success") is not None and np.isfinite(r["p_success"])]
            ok = [bool(r["success"]) for r in rows if r.get("p_success") is not None and np.isfinite(r["p_success"])]
            table[t][v]["calibration_gap"] = float(np.mean(p) - np.mean(ok)) if p else None
            table[t][v]["plan_time_s_median"] = float(np.median([r["plan_time_s"] for r in rows]))
            timing.setdefault(v, []).extend(r["plan_time_s"] for r in rows)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = {"study": study, "variants": variants, "seeds": seeds, "choice_on": _levers.HELDOUT, "table": table,
              "plan_time_s_median": {v: float(np.median(ts)) for v, ts in timing.items()}, "changes": {v: VARIANTS[v] for v in variants}}
    _levers.write_report(out, report, _markdown(report))


def _markdown(r: dict) -> str:
    changes = ", ".join(f"`{v}`: {c or 'as it is'}" for v, c in r["changes"].items())
    lines = ["# The planner's budget: one set of models, planned several ways", "",
             f"Seeds {r['seeds']}; each variant changes the recipe's planner in one setting ({changes}). "
             f"The choice is read on `{r['choice_on']}` (the models' held-out training objects); the test sets report. "
             "Intervals resample objects x seeds; differences are paired with `default` on the same scenes. Calibration gap: mean "
             "predicted p_success of the planned grasps minus their success (positive: overconfident).", ""]
    for t, rows in r["table"].items():
        lines += [f"## {t}", "", "| variant | success [%] | 95 % interval | minus default [pts] | interval | p | verdict | calibration gap | planning [s, median] |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for v, row in rows.items():
            su, d = row["success"], row.get("minus_reference")
            diff = _levers.diff_cells(d)
            gap = row.get("calibration_gap")
            lines.append(f"| {v} | {100 * su['success_rate']:.1f} | [{100 * su['ci95_objects'][0]:.1f}, {100 * su['ci95_objects'][1]:.1f}] | "
                         + " | ".join(diff) + f" | {'-' if gap is None else format(gap, '+.3f')} | {row.get('plan_time_s_median', float('nan')):.3f} |")
        lines.append("")
    return "\n".join(lines)


def _options(r) -> None:
    r.add_argument("--models", required=True, help="SEED=CHECKPOINT,... (the final models of an experiment's seeds)")
    r.add_argument("--variants", default=",".join(VARIANTS))

if __name__ == "__main__":
    _levers.main(__doc__, run, pool, _options, "evaluate every model with every variant (resumable)")
