"""The report's results: the statistics it uses, success per test set and pooled with the paired differences,
the summary box, the checked-in paper-scale headline and label efficiency."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from activegrasp.evaluation.failures import FAILURE_REASONS, failure_counts
from activegrasp.experiment.layout import (
    LEARNED,
    METHODS,
    SECONDARY_SET,
    records,
)
from activegrasp.experiment.report.base import (
    ALPHA,
    COMPARISONS,
    METHOD_COLOURS,
    PAPER,
    _ci,
    _comparison,
    _difference_json,
    _pct,
    _pooled,
    _rate_json,
    _Report,
    _seeds_present,
)


def _other_recipe(name: str) -> str:
    from activegrasp.experiment.config import RECIPES

    return "(Other recipes: " + "; ".join(f"`--recipe {k}`: {r.description}" for k, r in RECIPES.items() if k != name) + ".)"


def _statistics_intro(rep: _Report) -> None:
    exp = rep.exp
    recipe = exp.get("recipe_settings") or {}
    present = _seeds_present(rep)
    seeds = f"{exp['seeds']} learning seed(s)" if present in (0, exp["seeds"]) else f"{present} of {exp['seeds']} learning seeds"
    world = f", robot `{exp['robot']}`" if exp.get("robot") else ""
    rep.md += [f"# activegrasp experiment: scale `{exp['scale']}`, recipe `{exp.get('recipe', 'paper')}`, seed {exp['seed']}, "
               f"{seeds}{world}", "",
               f"**Recipe `{exp.get('recipe', 'paper')}`:** {recipe.get('description', '')}. Every model of this experiment "
               "is trained and planned with these settings. " + _other_recipe(exp.get("recipe", "paper")), "",
               "Simulated reproduction of Lu, Van der Merwe and Hermans (IROS 2020). The paper's numbers are from a real "
               "robot (40 attempts per method); ours are simulated.", "",
               "**Statistics.** The poses of one object are not independent trials: the model sees almost the same input in "
               "every pose and plans the same mode, so success clusters by object, and by learning seed. Rates over several "
               "objects are given with a 95 % interval that resamples objects and seeds (the pigeonhole bootstrap), with the "
               "design effect (variance over the binomial one) and the effective number of attempts; a difference between "
               "methods is the paired per-object difference on the same scenes, with its interval over objects x seeds and "
               "a sign-flip test over objects. Wilson intervals are given for one object's rate only.", ""]


def _success_section(rep: _Report, set_name: str, by_method: dict[str, list]) -> None:
    plt = rep.plt
    present = [m for m in METHODS if by_method.get(m)]
    md = rep.md
    n_obj = len(by_method[present[0]][0][1]["objects"]) if present else 0
    md += [f"## Success on the test objects ({set_name}, {n_obj} objects)", "",
           "| method | success over objects x seeds [95 % CI] | per seed | mean ± sd over seeds | attempts (effective) | "
           "design effect | side / overhead (seed 0) | paper |", "|---|---|---|---|---|---|---|---|"]
    for m in present:
        runs = by_method[m]
        pooled = _pooled(runs)
        rates = [r["overall"]["success_rate"] for _, r in runs]
        spread = _spread(rates)
        r0 = runs[0][1]["overall"]
        deff = "-" if pooled["design_effect"] is None else f"{pooled['design_effect']:.1f}"
        rep.data["success"].setdefault(set_name, {})[m] = _rate_json(pooled, rates)
        md.append(f"| {m} | {_pct(pooled['success_rate'])} {_ci(pooled['ci95_objects'])} | "
                  f"{', '.join(f'{100 * x:.1f}' for x in rates)} | {spread} | {pooled['n']} ({pooled['effective_n']:.0f}) | "
                  f"{deff} | {_pct(r0['side']['success_rate'])} / {_pct(r0['overhead']['success_rate'])} | "
                  f"{_pct(PAPER['success'].get(m)) if set_name == 'builtin' else '-'} |")
    md.append("")
    rows = [(a, b, _comparison(by_method[a], by_method[b])) for a, b in COMPARISONS if by_method.get(a) and by_method.get(b)]
    rows = [r for r in rows if r[2]]
    if rows:
        n_seeds = max(len(by_method.get(m, [])) for m in LEARNED if m in by_method) if any(m in by_method for m in LEARNED) else 1
        md += [f"### Which differences survive ({set_name}, {n_seeds} learning seed(s))", "",
               f"A difference survives when its 95 % interval over objects x seeds excludes 0 and the sign-flip test over "
               f"objects gives p < {ALPHA}. " + ("The heuristic has one run per part (the parts ran on machines whose simulation "
                                                  "differs in its last bits), paired with that part's seeds." if any(
                   k is not None for k, _ in by_method.get("heuristic", [])) else "The heuristic has one run, paired with each seed."), "",
               "| comparison | difference per seed [points] | mean [95 % CI over objects x seeds] | wins / losses (scenes) | "
               "p (sign flip) | verdict |", "|---|---|---|---|---|---|"]
        for a, b, c in rows:
            rep.data["differences"].setdefault(set_name, {})[f"{a} - {b}"] = _difference_json(c)
            d = 100 * np.array(c["per_seed"])
            ci = "-" if not np.isfinite(c["ci95"][0]) else f"[{100 * c['ci95'][0]:+.1f}, {100 * c['ci95'][1]:+.1f}]"
            md.append(f"| {a} − {b} | {', '.join(f'{x:+.1f}' for x in d)} | {100 * c['difference']:+.1f} {ci} | "
                      f"{c['wins']} / {c['losses']} | {c['p_value']:.3g} | {c['verdict']} |")
        md.append("")
    objects = list(by_method[present[0]][0][1]["objects"]) if present else []
    per_object = rep.data.setdefault("per_object", {})[set_name] = {
        m: {o: [sum(r["objects"][o]["successes"] for _, r in by_method[m] if o in r["objects"]),
                sum(r["objects"][o]["n"] for _, r in by_method[m] if o in r["objects"])] for o in objects} for m in present}
    rep.data.setdefault("failures", {})[set_name] = {
        m: failure_counts([s for _, r in by_method[m] for s in r.get("scenes", [])]) for m in present}
    md += [f"Per object, successes over all seeds ({set_name}):", "",
           "| object | " + " | ".join(present) + " |", "|---|" + "---|" * len(present)]
    for o in objects:
        md.append(f"| {o} | " + " | ".join(f"{per_object[m][o][0]}/{per_object[m][o][1]}" for m in present) + " |")
    md.append("")
    fig, ax = plt.subplots(figsize=(min(22, max(6, 0.45 * len(objects) * max(1, len(present)) / 2 + 2)), 3.8))
    w = 0.8 / max(1, len(present))
    for j, m in enumerate(present):
        vals = [np.mean([r["objects"][o]["success_rate"] or 0.0 for _, r in by_method[m]]) for o in objects]
        pooled = _pooled(by_method[m])
        vals.append(pooled["success_rate"] or 0.0)
        x = np.arange(len(vals)) + (j - (len(present) - 1) / 2) * w
        ax.bar(x, vals, w, label=m, color=METHOD_COLOURS.get(m))
        lo, hi = pooled["ci95_objects"]
        ax.errorbar(x[-1], vals[-1], yerr=[[max(0, vals[-1] - lo)], [max(0, hi - vals[-1])]], color="k", capsize=3)
    ax.set_xticks(np.arange(len(objects) + 1), [*objects, "ALL"], rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("success rate (mean over seeds)")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7, ncol=len(present))
    ax.set_title(f"success per object, {set_name} (ALL: 95 % interval over objects x seeds)", fontsize=9)
    rep.save(fig, f"success_{set_name}.png", f"Success per object and overall, {set_name}")
    # calibration: predicted against observed success of executed grasps, per model (all seeds)
    from activegrasp.evaluation.evaluate import planned_calibration

    cal_rows = []
    for m in present:
        recs = [s for _, r in by_method[m] for s in r.get("scenes", [])]
        c = planned_calibration(recs) if m != "heuristic" else None
        if c:
            rep.data.setdefault("calibration", {}).setdefault(set_name, {})[m] = {
                k: c[k] for k in ("n", "predicted", "achieved", "gap", "ece")}
            cal_rows.append(f"| {m} | {c['n']} | {c['predicted']:.3f} | {c['achieved']:.3f} | {c['gap']:+.3f} | {c['ece']:.3f} | "
                            + (f"{c['mean_bald']:.3f}" if c["mean_bald"] is not None else "-") + " |")
    if cal_rows:
        md.extend([f"Predicted against achieved success on each model's own planned (executed) grasps, {set_name}, all seeds "
                   "(a positive gap: the planner found where the model is wrong in its favour):", "",
                   "| model | grasps | predicted | achieved | gap | ECE | mean BALD [nats] |", "|---|---|---|---|---|---|---|",
                   *cal_rows, ""])
    fig, ax = plt.subplots(figsize=(4.2, 3.6))
    ax.plot([0, 1], [0, 1], "k:", lw=1)
    for m in present:
        recs = [s for _, r in by_method[m] for s in r.get("scenes", []) if s.get("p_success") is not None]
        if m == "heuristic" or not recs:
            continue
        p = np.array([s["p_success"] for s in recs])
        y = np.array([s["success"] for s in recs], dtype=float)
        bins = np.clip((p * 5).astype(int), 0, 4)
        xs = [p[bins == b].mean() for b in range(5) if (bins == b).any()]
        ys = [y[bins == b].mean() for b in range(5) if (bins == b).any()]
        ax.plot(xs, ys, "o-", label=f"{m} (mean {p.mean():.2f} vs {y.mean():.2f})", color=METHOD_COLOURS.get(m))
    ax.set_xlabel("predicted p(success)")
    ax.set_ylabel("observed success")
    if ax.get_legend_handles_labels()[0]:  # no model executed a grasp here: an empty plot, no legend
        ax.legend(fontsize=7)
    ax.set_title(f"calibration, {set_name}", fontsize=9)
    rep.save(fig, f"calibration_{set_name}.png", f"Calibration of the models, {set_name}")


def _spread(rates: list[float]) -> str:
    """Mean ± sample standard deviation over the learning seeds, in points ("-" for one seed)."""
    return f"{100 * np.mean(rates):.1f} ± {100 * np.std(rates, ddof=1):.1f}" if len(rates) > 1 else "-"


def _per_seed_rates(runs: list[tuple[int | None, dict]]) -> list[float]:
    """One method's success per learning seed over every test set at once (attempts pooled), in seed order."""
    k_n: dict = {}
    for k, r in runs:
        got = k_n.setdefault(k, [0, 0])
        got[0] += sum(bool(s["success"]) for s in r.get("scenes", []))
        got[1] += len(r.get("scenes", []))
    return [k / n for _, (k, n) in sorted(k_n.items(), key=lambda x: (x[0] is None, x[0] or 0)) if n]


def _pooled_section(rep: _Report, evals: dict) -> None:
    """The headline: every method and the paired differences over the objects of every test set at once
    (86 objects at paper scale with the YCB meshes resolve what the paper's 8 cannot)."""
    if len(evals) < 2:
        return
    by_method: dict[str, list] = {}
    for by_m in evals.values():
        for m, runs in by_m.items():
            by_method.setdefault(m, []).extend(runs)
    present = [m for m in METHODS if by_method.get(m)]
    n_obj = sum(len(by_m[next(iter(by_m))][0][1]["objects"]) for by_m in evals.values())
    md = rep.md
    md += [f"## Pooled over every test set ({', '.join(evals)}: {n_obj} objects)", "",
           "| method | success over objects x seeds [95 % CI] | per seed | mean ± sd over seeds | attempts (effective) |", "|---|---|---|---|---|"]
    for m in present:
        pooled = _pooled(by_method[m])
        rates = _per_seed_rates(by_method[m])
        rep.data["success"].setdefault("pooled", {})[m] = _rate_json(pooled, rates)
        md.append(f"| {m} | {_pct(pooled['success_rate'])} {_ci(pooled['ci95_objects'])} | {', '.join(f'{100 * x:.1f}' for x in rates)} | "
                  f"{_spread(rates)} | {pooled['n']} ({pooled['effective_n']:.0f}) |")
    md.append("")
    fails = {m: failure_counts([s for _, r in by_method[m] for s in r.get("scenes", [])]) for m in present}
    rep.data.setdefault("failures", {})["pooled"] = fails
    md += ["Why the attempts failed (pooled, share of every attempt): " + "; ".join(
        f"*{k}*: {v}" for k, v in FAILURE_REASONS.items()) + ".", "",
        "| method | attempts | success | " + " | ".join(FAILURE_REASONS) + " |", "|---|---|---|" + "---|" * len(FAILURE_REASONS)]
    for m, f in fails.items():
        md.append(f"| {m} | {f['n']} | {_pct(f['successes'] / f['n'] if f['n'] else None)} | "
                  + " | ".join(_pct(f["reasons"][k] / f["n"] if f["n"] else None) for k in FAILURE_REASONS) + " |")
    md.append("")
    rows = [(a, b, _comparison(by_method[a], by_method[b])) for a, b in COMPARISONS if by_method.get(a) and by_method.get(b)]
    rows = [r for r in rows if r[2]]
    if rows:
        md += ["| comparison (pooled) | mean [95 % CI over objects x seeds] | per seed | wins / losses (scenes) | objects | p (sign flip) | "
               "verdict |", "|---|---|---|---|---|---|---|"]
        for a, b, c in rows:
            rep.data["differences"].setdefault("pooled", {})[f"{a} - {b}"] = _difference_json(c)
            ci = "-" if not np.isfinite(c["ci95"][0]) else f"[{100 * c['ci95'][0]:+.1f}, {100 * c['ci95'][1]:+.1f}]"
            per_seed = ", ".join(f"{100 * x:+.1f}" for x in c["per_seed"]) if len(c["per_seed"]) > 1 else "-"
            md.append(f"| {a} − {b} | {100 * c['difference']:+.1f} {ci} | {per_seed} | {c['wins']} / {c['losses']} | {c['n_objects']} | "
                      f"{c['p_value']:.3g} | {c['verdict']} |")
        md.append("")


def _label_section(rep: _Report, evals: dict) -> None:
    """Test success against training grasps, every seed, on every test set and pooled over them, with the
    object-level intervals and the paired active - passive difference at every point."""
    lab = records(rep.stages, "label")
    if not lab:
        return
    exp, L = rep.exp, rep.layout
    by_set: dict[str, dict[str, dict[int, list]]] = {}
    for rec in lab:
        set_name = rec.get("test_set", SECONDARY_SET)
        r = rep.result(L.label_file(rec["method"], rec["seed_index"], rec["extra_grasps"], set_name))
        by_set.setdefault(set_name, {"active": {}, "passive": {}})[rec["method"]].setdefault(rec["extra_grasps"], []).append(
            (rec["seed_index"], r))
    n_full = exp["sizes"]["rounds"] * exp["sizes"]["queries_per_round"]
    for set_name, pts in by_set.items():
        main = evals.get(set_name, {})
        if main.get("initial"):
            for m in pts:
                pts[m][0] = main["initial"]
        if main.get("active"):
            pts["active"][n_full] = main["active"]
    sets = [s for s in (SECONDARY_SET, *sorted(by_set)) if s in by_set]
    sets = list(dict.fromkeys(sets))
    if len(sets) > 1:  # pooled: the sets' runs of one seed together (object names differ between sets)
        pooled_pts = {"active": {}, "passive": {}}
        for m in ("active", "passive"):
            ns = set.intersection(*(set(by_set[s][m]) for s in sets))
            for n in ns:
                seeds = sorted({k for s in sets for k, _ in by_set[s][m][n]}, key=repr)
                pooled_pts[m][n] = [(k, {"scenes": [sc for s in sets for kk, r in by_set[s][m][n] if kk == k
                                                    for sc in r.get("scenes", [])]}) for k in seeds]
        by_set = {"pooled": pooled_pts, **by_set}
        sets = ["pooled", *sets]
    heur = records(rep.stages, "heuristic")
    n0 = sum(v["n_grasps"] for v in heur) * exp["sizes"]["initial_sets"] // max(1, exp["sizes"]["n_sets"])
    rep.md += ["## Label efficiency (every test set, every seed)", "",
               f"Test success against the training grasps beyond the initial model's {n0} heuristic grasps: the active "
               "model's round checkpoints (its queries) against passive models given the same numbers of extra heuristic "
               "grasps (the same seeds and encoder); 95 % intervals over objects x seeds; active − passive is paired on the "
               "same scenes.", ""]
    out = rep.data.setdefault("label_efficiency", {})
    fig, axes = rep.plt.subplots(1, len(sets), figsize=(4.2 * len(sets), 3.4), squeeze=False)
    for ax, set_name in zip(axes[0], sets, strict=True):
        pts = by_set[set_name]
        rep.md += [f"### {set_name}", "", "| extra grasps | active | passive | active − passive [95 % CI] | p | verdict |",
                   "|---|---|---|---|---|---|"]
        ns = sorted({n for m in pts for n in pts[m]})
        pooled = {m: {n: _pooled(runs) for n, runs in pts[m].items()} for m in pts}
        for n in ns:
            cells = [f"{_pct(pooled[m][n]['success_rate'])} {_ci(pooled[m][n]['ci95_objects'])} ({len(pts[m][n])} seeds)"
                     if n in pooled[m] else "-" for m in pts]
            row = {m: {"success_rate": pooled[m][n]["success_rate"], "ci95_objects": list(pooled[m][n]["ci95_objects"])}
                   for m in pts if n in pooled[m]}
            c = _comparison(pts["active"][n], pts["passive"][n]) if n in pts["active"] and n in pts["passive"] and n > 0 else {}
            if c:
                row["active - passive"] = _difference_json(c)
                ci = "-" if not np.isfinite(c["ci95"][0]) else f"[{100 * c['ci95'][0]:+.1f}, {100 * c['ci95'][1]:+.1f}]"
                cells += [f"{100 * c['difference']:+.1f} {ci}", f"{c['p_value']:.3g}", c["verdict"]]
            else:
                cells += ["-", "-", "-"]
            out.setdefault(set_name, {})[str(n)] = row
            rep.md.append(f"| {n} | " + " | ".join(cells) + " |")
        rep.md.append("")
        for m in pts:
            xs = sorted(pooled[m])
            if len(xs) < 2:
                continue
            v = np.array([pooled[m][n]["success_rate"] for n in xs])
            lo = np.array([pooled[m][n]["ci95_objects"][0] for n in xs])
            hi = np.array([pooled[m][n]["ci95_objects"][1] for n in xs])
            ax.errorbar(n0 + np.array(xs), v, yerr=[np.clip(v - lo, 0, None), np.clip(hi - v, 0, None)], marker="o", capsize=3,
                        label=m, color=METHOD_COLOURS.get(m))
        ax.set_title(set_name, fontsize=9)
        ax.set_xlabel("training grasps (heuristic + extra)")
        ax.set_ylabel("test success")
        ax.set_ylim(0, 1)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    rep.save(fig, "label_efficiency.png", "Label efficiency: test success against training grasps, per test set and pooled")


PAPER_HEADLINE = Path(__file__).parent.parent / "paper_headline.json"
"""The checked-in paper-scale runs' pooled numbers (``benchmarks/paper_headline.py`` writes it from their report.json)."""


def _paper_headline(rep: _Report) -> list[str]:
    """Below a run at a smaller scale: the checked-in paper-scale headline, which that run cannot reproduce."""
    if rep.exp.get("scale") == "paper" or not PAPER_HEADLINE.is_file():
        return []
    runs = json.loads(PAPER_HEADLINE.read_text())["runs"]
    out = [f"**This run is at the `{rep.exp.get('scale')}` scale**: a few dozen attempts per method, numbers that change with "
           "the CPU and the BLAS build and rank nothing. The checked-in paper-scale runs (pooled over the 86 test objects; "
           "intervals over objects x seeds; `benchmarks/results/`):", "",
           "| run | " + " | ".join(METHODS) + " | active − passive | active − control | control − initial |",
           "|---|" + "---|" * (len(METHODS) + 3)]
    for r in runs:
        cells = [f"{_pct(r['success'][m]['success_rate'])} {_ci(r['success'][m]['ci95_objects'])}" if m in r["success"] else "-"
                 for m in METHODS]
        for k in ("active - passive", "active - control", "control - initial"):
            d = r["differences"].get(k)
            cells.append("-" if d is None else f"{100 * d['difference']:+.1f} [{100 * d['ci95'][0]:+.1f}, {100 * d['ci95'][1]:+.1f}]"
                         + (" (survives)" if d.get("verdict") == "survives" else ""))
        out.append(f"| `{r['recipe']}`, {r['seeds']} seed(s) | " + " | ".join(cells) + " |")
    return out + [""]


def _summary_box(rep: _Report) -> list[str]:
    """What this run shows, first: the headline paired differences (pooled over every test set when there
    are several, else the one set) that survive, and those that do not."""
    diffs = rep.data["differences"]
    where = "pooled" if "pooled" in diffs else next(iter(diffs), None)
    if where is None:
        return []
    shown = {"survives": [], "not": []}
    for name, c in diffs[where].items():
        ci = c.get("ci95") or [float("nan")] * 2
        interval = f" [{100 * ci[0]:+.1f}, {100 * ci[1]:+.1f}]" if np.isfinite(ci[0]) else ""
        line = f"{name.replace(' - ', ' − ')}: {100 * c['difference']:+.1f} points{interval}, p = {c['p_value']:.2g}"
        shown["survives" if c.get("verdict") == "survives" else "not"].append(line)
    scope = "pooled over every test set" if where == "pooled" else f"the {where} test set"
    seeds = _seeds_present(rep) or 1
    out = ["> **What this run shows** (" + scope + f", {seeds} learning seed(s) of the experiment's {rep.exp.get('seeds', 1)}; "
           "paired per object, "
           "95 % intervals over objects x seeds)", ">"]
    out += ["> Differences that survive: " + ("; ".join(shown["survives"]) if shown["survives"] else "none") + ".", ">",
            "> Differences that do not survive: " + ("; ".join(shown["not"]) if shown["not"] else "none") + ".", ""]
    return out
