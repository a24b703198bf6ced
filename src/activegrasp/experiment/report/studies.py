"""The report's seed-0 studies: where the seed spread comes from, the prior weight sweep, the entropy of the
queries and the bandit ablations."""

from __future__ import annotations

import numpy as np

from activegrasp.experiment.layout import (
    SECONDARY_SET,
    VARIANCE_SOURCES,
    records,
)
from activegrasp.experiment.report.base import (
    METHOD_COLOURS,
    PAPER,
    _ci,
    _comparison,
    _load,
    _pct,
    _Report,
)
from activegrasp.geometry.grasp import CONFIG_NAMES


def _variance_section(rep: _Report, evals: dict) -> None:
    """Where the seed spread comes from: each source varied alone around the seed-0 passive model."""
    found = records(rep.stages, "variance")
    passive = dict(evals.get(SECONDARY_SET, {}).get("passive", []))
    if not found or 0 not in passive:
        return
    rates: dict[str, list[float]] = {"all (learning seed)": [passive[k]["overall"]["success_rate"] for k in sorted(passive)]}
    for source in VARIANCE_SOURCES:
        rs = {0: passive[0]}
        rs.update({rec["seed_index"]: rep.result(rep.layout.variance_file(source, rec["seed_index"]))
                   for rec in found if rec["source"] == source})
        rates[source] = [rs[k]["overall"]["success_rate"] for k in sorted(rs)]
    total = np.var(rates["all (learning seed)"], ddof=1) if len(rates["all (learning seed)"]) > 1 else float("nan")
    # before --encoders existed every run shared seed 0's encoder
    seeds_hold = ("each learning seed has an encoder of its own, so the seeds hold the encoder row's source too"
                  if rep.exp.get("encoders") == "per-seed" else
                  "the learning seeds share one frozen encoder, so the encoder row is a source the seeds do not hold")
    rep.md += [f"## Where the seed spread comes from ({SECONDARY_SET} test set, passive model)", "",
               "Each source varied alone around the seed-0 passive model (variant 0 is that model): the autoencoder's seed "
               "(heads of seed 0), the heads' seed (encoder of seed 0), the planner's start seed (same model and scenes), "
               "the test scenes (same model); the first row varies the learning seed (heads, planner and update seeds; "
               f"{seeds_hold}). Share: the "
               "source's variance over the learning seeds' (sources are not additive: each also holds the evaluation's noise).", "",
               "| source | success per variant [%] | mean ± std [points] | share of the seeds' variance |", "|---|---|---|---|"]
    for source, v in rates.items():
        v = np.array(v) * 100
        var = np.var(v / 100, ddof=1) if len(v) > 1 else float("nan")
        share = f"{var / total:.2f}" if np.isfinite(var) and np.isfinite(total) and total > 0 else "-"
        rep.data.setdefault("variance", {})[source] = {
            "rates": [float(x) / 100 for x in v], "mean": float(v.mean()) / 100,
            "sd": float(v.std(ddof=1)) / 100 if len(v) > 1 else None,
            "share": float(var / total) if np.isfinite(var) and np.isfinite(total) and total > 0 else None}
        rep.md.append(f"| {source} | {', '.join(f'{x:.1f}' for x in v)} | {v.mean():.1f} ± {v.std(ddof=1) if len(v) > 1 else 0:.1f} | {share} |")
    rep.md.append("")


def _sweep_section(rep: _Report, evals: dict) -> None:
    sweep: dict[str, dict[float, dict]] = {}
    for rec in records(rep.stages, "sweep"):
        sweep.setdefault(rec["method"], {})[float(rec["prior_weight"])] = rep.result(
            rep.layout.sweep_file(rec["method"], rec["prior_weight"]))["overall"]
    if not sweep:
        return
    main = evals.get(SECONDARY_SET, {})
    for method in sweep:
        seed0 = [r for k, r in main.get(method, []) if k == 0]
        if seed0:
            sweep[method][float(seed0[0]["config"]["map"]["prior_weight"])] = seed0[0]["overall"]
    weights = sorted({w for per in sweep.values() for w in per})
    rep.md += [f"## The prior weight of the MAP objective ({SECONDARY_SET} test set, seed 0; the paper uses 0.5)", "",
               "| model | " + " | ".join(f"w = {w:g}" for w in weights) + " |", "|---|" + "---|" * len(weights)]
    for m, per in sweep.items():
        rep.md.append(f"| {m} | " + " | ".join(
            f"{_pct(per[w]['success_rate'])} {_ci(per[w]['ci95_objects'])}, {per[w]['planning_failures']} plan fails" if w in per else "-"
            for w in weights) + " |")
    rep.md.append("")
    fig, ax = rep.plt.subplots(figsize=(5, 3.4))
    for m, per in sweep.items():
        ws = sorted(per)
        v = np.array([per[w]["success_rate"] for w in ws])
        lo = np.array([per[w]["ci95_objects"][0] for w in ws])
        hi = np.array([per[w]["ci95_objects"][1] for w in ws])
        ax.errorbar(np.arange(len(ws)), v, yerr=[np.clip(v - lo, 0, None), np.clip(hi - v, 0, None)], marker="o", capsize=3, label=m,
                    color=METHOD_COLOURS.get(m))
        ax.set_xticks(np.arange(len(ws)), [f"{w:g}" for w in ws])
    ax.set_xlabel("prior weight w")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
    rep.save(fig, "prior_weight_sweep.png", "Success against the prior weight of the MAP objective")


def _entropy_section(rep: _Report) -> None:
    if not rep.layout.entropy.is_file():
        return
    ent = _load(rep.layout.entropy)
    md = rep.md
    md += ["## Diversity: differential entropy of a Gaussian fit [nats] (paper Tables II-III)", "",
           "| set | config (14-D) | palm pose (6-D) | joints (8-D) |", "|---|---|---|---|"]
    for key, e in ent.items():
        if key != "heuristic_all" and "skipped" in e:
            md.append(f"| {key} | {e['skipped']} | | |")
        elif key != "heuristic_all":
            md.append(f"| {key} queries (n = {e['n']}) | " + " | ".join(f"{e['data'][b]:.2f}" for b in ("config", "palm_pose", "joints")) + " |")
            md.append(f"| heuristic, 4 subsets of {e['n']} | " + " | ".join(
                f"{e['reference'][b]['mean']:.2f} ± {e['reference'][b]['std']:.2f}" for b in ("config", "palm_pose", "joints")) + " |")
    md.append("| paper: active | " + " | ".join(str(PAPER["entropy_active"][b]) for b in ("config", "palm_pose", "joints")) + " |")
    md.append("| paper: heuristic (thumb j0 constant) | " + " | ".join(str(PAPER["entropy_heuristic"][b]) for b in ("config", "palm_pose", "joints")) + " |")
    md.append("")
    a0 = next((e for k, e in ent.items() if k.startswith("active") and "data" in e), None)
    if a0:
        md += ["Marginal entropy per dimension (active queries / heuristic subsets): " + ", ".join(
            f"{k} {a0['data_marginal'][k]:.2f} / {a0['reference_marginal'][k]:.2f}" for k in CONFIG_NAMES), ""]


def _ablation_section(rep: _Report, evals: dict) -> None:
    abl = records(rep.stages, "ablation")
    if not abl:
        return
    L = rep.layout
    from activegrasp.active.recipes import recipe

    own = recipe(rep.exp.get("recipe") or "ensemble").strategy  # the active model's strategy: ucb but for ensemble-uncertainty
    ucb = [(k, r) for k, r in evals.get(SECONDARY_SET, {}).get("active", []) if k == 0]
    rows = []
    if ucb and (L.run_dir("active", 0) / "arms.json").is_file():
        rows.append((f"{own} (the active model)", _load(L.run_dir("active", 0) / "arms.json"), ucb[0][1], None))
    for rec in abl:
        f = L.ablation_file(rec["strategy"])
        res = rep.result(f) if f.is_file() else None
        test = _comparison([(0, res)], ucb) if res and ucb else None
        rows.append((rec["strategy"], rec["arms"], res, test))
    names = list(dict.fromkeys(a for _, arms, _, _ in rows for a in arms))  # every arm any run played, in order
    rep.md += [f"## Bandit ablations (seed 0, {SECONDARY_SET} test set)", "",
               f"Active learning from the same initial model with another query strategy in place of the recipe's ({own}); the "
               "difference from the active model on the same scenes, with its interval over objects and the sign-flip test.", "",
               f"| strategy | pulls ({' / '.join(a.replace('_', ' ') for a in names)}) | query success | "
               f"test success [95 % CI over objects] | − {own} [points] | p |", "|---|---|---|---|---|---|"]
    for name, arms, res, test in rows:
        pulls = " / ".join(str(arms.get(a, {}).get("pulls", 0)) for a in names)
        n_q = sum(arms.get(a, {}).get("pulls", 0) for a in arms)
        q_succ = sum(arms[a].get("pulls", 0) * (arms[a].get("query_success_rate") or 0) for a in arms)
        o = res["overall"] if res else None
        diff = (f"{100 * test['difference']:+.1f} [{100 * test['ci95'][0]:+.1f}, {100 * test['ci95'][1]:+.1f}]"
                if test and np.isfinite(test["ci95"][0]) else "-")
        rate = f"{_pct(o['success_rate'])} {_ci(o['ci95_objects'])}" if o else "-"
        p_str = f"{test['p_value']:.3g}" if test else "-"
        rep.md.append(f"| {name} | {pulls} | {_pct(q_succ / n_q) if n_q else '-'} | {rate} | {diff} | {p_str} |")
    rep.md.append("")
