"""The experiment's report (``activegrasp report DIR``): ``report.md`` and ``report.html`` with PNG
figures beside them (``figures/``), offline (nothing is fetched), the paper's numbers next to ours."""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

import numpy as np

from activegrasp.errors import InputError
from activegrasp.geometry.grasp import CONFIG_NAMES
from activegrasp.metrics import mcnemar_exact, wilson_interval
from activegrasp.outputs import atomic_path, check_output, is_png, write_text_atomic

PAPER = {
    "success": {"heuristic": None, "initial": 0.325, "passive": 0.525, "active": 0.50},
    "side": {"initial": 0.786, "passive": 1.0, "active": 0.933},
    "overhead": {"initial": 0.077, "passive": 0.345, "active": 0.24},
    "entropy_active": {"config": -6.1, "palm_pose": 0.1, "joints": -6.0},
    "entropy_heuristic": {"config": -33.6, "palm_pose": -1.5, "joints": -32.1},
    "arms": {"max_success": (0.965, 8.11, 933), "max_uncertainty": (0.922, 4.15, 522), "explore": (0.933, 2.53, 597)},
}
METHODS = ("heuristic", "initial", "passive", "active")
COMPARISONS = (("active", "passive"), ("active", "initial"), ("passive", "initial"), ("initial", "heuristic"))
ALPHA = 0.05
"""A difference between two methods survives when it has the same sign in every learning seed and the
exact McNemar test on all paired attempts (the same scenes for both methods, pooled over the seeds)
gives p < ALPHA."""


def _outcomes(result: dict) -> dict[tuple, bool]:
    return {(s["object"], int(s["pose"])): bool(s["success"]) for s in result.get("scenes", [])}


def _paired_comparison(runs_a: list[dict], runs_b: list[dict]) -> dict:
    """Per-seed differences of success rate and the pooled paired test; a method with one run (the
    heuristic) is paired with every seed of the other."""
    diffs, xa, xb = [], [], []
    for k in range(max(len(runs_a), len(runs_b))):
        oa, ob = _outcomes(runs_a[min(k, len(runs_a) - 1)]), _outcomes(runs_b[min(k, len(runs_b) - 1)])
        keys = sorted(set(oa) & set(ob))
        if not keys:
            continue
        xa += [oa[q] for q in keys]
        xb += [ob[q] for q in keys]
        diffs.append(float(np.mean([oa[q] for q in keys]) - np.mean([ob[q] for q in keys])))
    if not diffs:
        return {}
    test = mcnemar_exact(np.array(xa), np.array(xb))
    same_sign = all(d > 0 for d in diffs) or all(d < 0 for d in diffs)
    if len(diffs) == 1:
        verdict = "one seed only" + (f" (p = {test['p_value']:.3f})" if test["p_value"] < ALPHA else ", not separated")
    else:
        if test["p_value"] >= ALPHA:
            verdict = "does not survive (not separated, p >= 0.05)"
        else:
            verdict = "survives" if same_sign else "does not survive (the sign flips in a seed)"
    return {"diffs": diffs, "n_pairs": len(xa), **test, "verdict": verdict}


_LOADED: list[Path] = []  # the files this report read, the last one named when its content is wrong


def _load(path: Path, kind: type = dict):
    """A JSON file of the experiment, of top-level type ``kind``; a damaged one is a one-line error."""
    _LOADED.append(path)
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        raise InputError(f"{path} is damaged (not JSON); rerun activegrasp experiment on the folder to redo it") from None
    if not isinstance(value, kind):
        raise InputError(f"{path} is damaged (a JSON {type(value).__name__}, expected a {kind.__name__})")
    return value


def _load_lines(path: Path) -> list[dict]:
    """A JSON-lines log (the bandit's decisions)."""
    _LOADED.append(path)
    try:
        lines = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    except (OSError, ValueError, UnicodeDecodeError):
        raise InputError(f"{path} is damaged (a line is not JSON); rerun activegrasp experiment on the folder") from None
    if not all(isinstance(x, dict) for x in lines):
        raise InputError(f"{path} is damaged (a line is not a JSON object)")
    return lines


def _is_report_md(p: Path) -> bool:
    try:
        with open(p, "rb") as f:
            return f.read(64).startswith(b"# activegrasp experiment")
    except OSError:
        return False


def _is_report_html(p: Path) -> bool:
    try:
        with open(p, "rb") as f:
            return b"<title>activegrasp report</title>" in f.read(400)
    except OSError:
        return False


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _num(x, digits: int = 3) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _rate_ci(k: int, n: int) -> str:
    if not n:
        return "-"
    lo, hi = wilson_interval(k, n)
    return f"{100 * k / n:.1f} % [{100 * lo:.0f}, {100 * hi:.0f}] ({k}/{n})"


def _eval_results(out: Path) -> dict[str, dict[str, list[dict]]]:
    """set -> method -> list over seeds of the evaluation result files."""
    res: dict[str, dict[str, list[dict]]] = {}
    for f in sorted((out / "eval").glob("*.json")):
        parts = f.stem.split("_")
        set_name, method = parts[0], parts[1]
        res.setdefault(set_name, {}).setdefault(method, []).append(_load(f))
    return res


def _sweep_results(out: Path, main: dict[str, list[dict]]) -> dict[str, dict[float, dict]]:
    """model -> prior weight -> overall block, the sweep's files plus the main evaluation at its weight."""
    res: dict[str, dict[float, dict]] = {}
    for f in sorted((out / "sweep").glob("builtin_*_s0_w*.json")) if (out / "sweep").is_dir() else []:
        method, w = f.stem.split("_")[1], float(f.stem.rsplit("_w", 1)[1])
        res.setdefault(method, {})[w] = _load(f)["overall"]
    for method in res:
        if main.get(method):
            r = main[method][0]
            res[method][float(r["config"]["map"]["prior_weight"])] = r["overall"]
    return res


def check_report_outputs(out: Path) -> None:
    """The report's files in ``out`` are absent or were written by this command."""
    check_output(out / "report.md", "report", "a report", _is_report_md)
    check_output(out / "report.html", "report", "a report", _is_report_html)
    for f in (out / "figures").glob("*.png") if (out / "figures").is_dir() else []:
        check_output(f, "report", "a figure", is_png)


def write_report(out: str | Path) -> dict:
    """Write ``report.md`` and ``report.html`` (and ``figures/*.png``) for the experiment in ``out``.
    A folder whose files are damaged or were not written by ``activegrasp experiment`` is refused in
    one line naming the file; a report or figure there that this command did not write is never replaced."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out} is a file, not an experiment folder")
    if not (out / "experiment.json").is_file():
        raise InputError(f"{out} is not an experiment folder (no experiment.json)")
    check_report_outputs(out)
    _LOADED.clear()
    try:
        return _write_report(out)
    except (KeyError, TypeError, IndexError, AttributeError, ValueError) as exc:  # valid JSON, not what we wrote
        where = _LOADED[-1] if _LOADED else out
        raise InputError(f"{where} does not hold what activegrasp experiment writes ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''}); rerun activegrasp experiment on {out}") from None


def _write_report(out: Path) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    exp = _load(out / "experiment.json")["config"]
    stages = _load(out / "stages.json") if (out / "stages.json").is_file() else {}
    evals = _eval_results(out)
    figs = out / "figures"
    if figs.exists() and not figs.is_dir():
        raise InputError(f"{figs} is a file; the report writes its figures in that folder")
    md: list[str] = [f"# activegrasp experiment: scale `{exp['scale']}`, seed {exp['seed']}, {exp['seeds']} learning seed(s)", ""]
    md += ["Simulated reproduction of Lu, Van der Merwe and Hermans (IROS 2020). The paper's numbers are from a real "
           "robot (40 attempts per method); ours are simulated, with 95 % Wilson intervals.", ""]
    images: list[tuple[str, str]] = []
    pngs: dict[str, bytes] = {}  # written at the end, once every file read was good

    def save(fig, name: str, caption: str) -> None:
        import io

        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, dpi=100, format="png")
        pngs[name] = buf.getvalue()
        plt.close(fig)
        images.append((name, caption))
        md.extend([f"![{caption}](figures/{name})", ""])

    # ---- success rates (paper Fig. 6)
    for set_name, by_method in evals.items():
        md += [f"## Success on the test objects ({set_name})", "",
               "| method | success (per run, seed 0) | mean ± std over seeds | side | overhead | paper | paper side / overhead |",
               "|---|---|---|---|---|---|---|"]
        for m in METHODS:
            runs = by_method.get(m, [])
            if not runs:
                continue
            r0 = runs[0]["overall"]
            rates = [r["overall"]["success_rate"] for r in runs]
            spread = f"{100 * np.mean(rates):.1f} ± {100 * np.std(rates):.1f} %" if len(rates) > 1 else "-"
            side, over = r0["side"], r0["overhead"]
            md.append(f"| {m} | {_rate_ci(r0['successes'], r0['n'])} | {spread} | {_rate_ci(side['successes'], side['n'])} | "
                      f"{_rate_ci(over['successes'], over['n'])} | {_pct(PAPER['success'].get(m))} | "
                      f"{_pct(PAPER['side'].get(m))} / {_pct(PAPER['overhead'].get(m))} |")
        md.append("")
        rows = [(a, b, _paired_comparison(by_method[a], by_method[b])) for a, b in COMPARISONS
                if by_method.get(a) and by_method.get(b)]
        rows = [r for r in rows if r[2]]
        if rows:
            n_seeds = max(len(by_method.get(m, [])) for m in METHODS)
            md += [f"### Which differences survive ({set_name}, {n_seeds} learning seed(s))", "",
                   f"A difference survives when it has the same sign in every seed and the exact McNemar test on the paired "
                   f"attempts (same scenes, pooled over seeds) gives p < {ALPHA}. The heuristic has one run, paired with each seed.", "",
                   "| comparison | difference per seed [points] | mean ± std | wins / losses (paired) | p | verdict |",
                   "|---|---|---|---|---|---|"]
            for a, b, c in rows:
                d = 100 * np.array(c["diffs"])
                md.append(f"| {a} − {b} | {', '.join(f'{x:+.1f}' for x in d)} | {d.mean():+.1f} ± {d.std():.1f} | "
                          f"{c['only_a']} / {c['only_b']} | {c['p_value']:.3g} | {c['verdict']} |")
            md.append("")
        objects = list(by_method["heuristic"][0]["objects"]) if "heuristic" in by_method else []
        md += ["| object | " + " | ".join(m for m in METHODS if m in by_method) + " |",
               "|---|" + "---|" * sum(m in by_method for m in METHODS)]
        for o in objects:
            md.append(f"| {o} | " + " | ".join(
                f"{by_method[m][0]['objects'][o]['successes']}/{by_method[m][0]['objects'][o]['n']}"
                for m in METHODS if m in by_method) + " |")
        md.append("")
        fig, ax = plt.subplots(figsize=(max(6, 1.3 * len(objects) + 2), 3.6))
        present = [m for m in METHODS if m in by_method]
        w = 0.8 / max(1, len(present))
        for j, m in enumerate(present):
            blocks = [by_method[m][0]["objects"][o] for o in objects] + [by_method[m][0]["overall"]]
            vals = np.array([b["success_rate"] or 0.0 for b in blocks])
            lo = np.array([b["ci95"][0] for b in blocks])
            hi = np.array([b["ci95"][1] for b in blocks])
            x = np.arange(len(blocks)) + (j - (len(present) - 1) / 2) * w
            ax.bar(x, vals, w, label=m, yerr=[np.clip(vals - lo, 0, None), np.clip(hi - vals, 0, None)], capsize=2)
        ax.set_xticks(np.arange(len(objects) + 1), [*objects, "ALL"], rotation=30, ha="right", fontsize=8)
        ax.set_ylabel("success rate")
        ax.set_ylim(0, 1)
        ax.legend(fontsize=8)
        ax.set_title(f"success per object, {set_name} (95 % Wilson intervals)", fontsize=9)
        save(fig, f"success_{set_name}.png", f"Success per object and overall, {set_name}")
        # calibration: predicted against observed success of executed grasps, per model
        fig, ax = plt.subplots(figsize=(4.2, 3.6))
        ax.plot([0, 1], [0, 1], "k:", lw=1)
        for m in present:
            if m == "heuristic":
                continue
            recs = [s for s in by_method[m][0].get("scenes", []) if s.get("p_success") is not None]
            if not recs:
                continue
            p = np.array([s["p_success"] for s in recs])
            y = np.array([s["success"] for s in recs], dtype=float)
            bins = np.clip((p * 5).astype(int), 0, 4)
            xs = [p[bins == b].mean() for b in range(5) if (bins == b).any()]
            ys = [y[bins == b].mean() for b in range(5) if (bins == b).any()]
            ax.plot(xs, ys, "o-", label=f"{m} (mean {p.mean():.2f} vs {y.mean():.2f})")
        ax.set_xlabel("predicted p(success)")
        ax.set_ylabel("observed success")
        ax.legend(fontsize=7)
        ax.set_title(f"calibration, {set_name}", fontsize=9)
        save(fig, f"calibration_{set_name}.png", f"Calibration of the models, {set_name}")

    # ---- label efficiency: success against the number of training grasps
    lab = {m: sorted([(v["extra_grasps"], v) for k, v in stages.items() if k.startswith(f"label_{m}")], key=lambda x: x[0])
           for m in ("active", "passive")}
    main = {m: stages.get(f"eval_builtin_{m}_s0") for m in ("initial", "active")}
    if lab["active"] or lab["passive"]:
        n0 = sum(v["n_grasps"] for k, v in stages.items() if k.startswith("heuristic_set_")) * exp["sizes"]["initial_sets"] // max(1, exp["sizes"]["n_sets"])
        if main["active"]:
            lab["active"].append((exp["sizes"]["rounds"] * exp["sizes"]["queries_per_round"], main["active"]))
        md += ["## Label efficiency (built-in test set, seed 0)", "",
               f"Test success against the training grasps beyond the initial model's {n0} heuristic grasps: the active "
               "model's round checkpoints (its queries) against passive models given the same numbers of extra heuristic grasps.", "",
               "| extra grasps | active | passive |", "|---|---|---|"]
        ns = sorted({n for m in lab for n, _ in lab[m]})
        by = {m: dict(lab[m]) for m in lab}
        if main["initial"]:
            md.append(f"| 0 (initial model) | {_rate_ci(main['initial']['successes'], main['initial']['n'])} | same |")
        for n in ns:
            md.append(f"| {n} | " + " | ".join(_rate_ci(by[m][n]["successes"], by[m][n]["n"]) if n in by[m] else "-"
                                              for m in ("active", "passive")) + " |")
        md.append("")
        fig, ax = plt.subplots(figsize=(5, 3.4))
        for m in ("active", "passive"):
            pts = ([(0, main["initial"])] if main["initial"] else []) + lab[m]
            if len(pts) < 2:
                continue
            x = np.array([n0 + n for n, _ in pts])
            v = np.array([b["success_rate"] for _, b in pts])
            lo = np.array([b["ci95"][0] for _, b in pts])
            hi = np.array([b["ci95"][1] for _, b in pts])
            ax.errorbar(x, v, yerr=[np.clip(v - lo, 0, None), np.clip(hi - v, 0, None)], marker="o", capsize=3, label=m)
        ax.set_xlabel("training grasps (heuristic + extra)")
        ax.set_ylabel("test success")
        ax.set_ylim(0, 1)
        ax.legend(fontsize=8)
        save(fig, "label_efficiency.png", "Label efficiency: test success against training grasps")

    # ---- the prior weight of the MAP objective
    sweep = _sweep_results(out, evals.get("builtin", {}))
    if sweep:
        weights = sorted({w for per in sweep.values() for w in per})
        md += ["## The prior weight of the MAP objective (built-in test set, seed 0; the paper uses 0.5)", "",
               "| model | " + " | ".join(f"w = {w:g}" for w in weights) + " |", "|---|" + "---|" * len(weights)]
        for m, per in sweep.items():
            md.append(f"| {m} | " + " | ".join(
                _rate_ci(per[w]["successes"], per[w]["n"]) + f", {per[w]['planning_failures']} plan fails" if w in per else "-"
                for w in weights) + " |")
        md.append("")
        fig, ax = plt.subplots(figsize=(5, 3.4))
        for m, per in sweep.items():
            ws = sorted(per)
            v = np.array([per[w]["success_rate"] for w in ws])
            lo = np.array([per[w]["ci95"][0] for w in ws])
            hi = np.array([per[w]["ci95"][1] for w in ws])
            ax.errorbar(np.arange(len(ws)), v, yerr=[np.clip(v - lo, 0, None), np.clip(hi - v, 0, None)], marker="o", capsize=3, label=m)
            ax.set_xticks(np.arange(len(ws)), [f"{w:g}" for w in ws])
        ax.set_xlabel("prior weight w")
        ax.set_ylabel("success rate")
        ax.set_ylim(0, 1)
        ax.legend(fontsize=8)
        save(fig, "prior_weight_sweep.png", "Success against the prior weight of the MAP objective")

    # ---- entropy (paper Tables II-III)
    if (out / "entropy.json").is_file():
        ent = _load(out / "entropy.json")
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

    # ---- bandit ablations: other query strategies in place of UCB (seed 0, built-in test set)
    abl = {k[len("ablation_"):]: v for k, v in stages.items() if k.startswith("ablation_")}
    if abl:
        ucb_eval = evals.get("builtin", {}).get("active", [None])[0]
        rows = ([("ucb (the active model)", _load(out / "active_s0" / "arms.json"), ucb_eval, None)]
                if ucb_eval and (out / "active_s0" / "arms.json").is_file() else [])
        for strategy, rec in abl.items():
            f = out / "ablation" / f"builtin_{strategy}.json"
            res = _load(f) if f.is_file() else None
            test = _paired_comparison([res], [ucb_eval]) if res and ucb_eval else None
            rows.append((strategy, rec["arms"], res, test))
        md += ["## Bandit ablations (seed 0, built-in test set)", "",
               "Active learning from the same initial model with another query strategy in place of UCB; "
               "p: exact McNemar test against the UCB model on the same scenes.", "",
               "| strategy | pulls (max success / max uncertainty / explore) | query success | test success | p vs UCB |",
               "|---|---|---|---|---|"]
        for name, arms, res, test in rows:
            pulls = " / ".join(str(arms.get(a, {}).get("pulls", 0)) for a in PAPER["arms"])
            n_q = sum(arms.get(a, {}).get("pulls", 0) for a in PAPER["arms"])
            q_succ = sum(arms.get(a, {}).get("pulls", 0) * (arms.get(a, {}).get("query_success_rate") or 0) for a in PAPER["arms"])
            o = res["overall"] if res else None
            p_str = f"{test['p_value']:.3g}" if test else "-"
            md.append(f"| {name} | {pulls} | {_pct(q_succ / n_q) if n_q else '-'} | "
                      f"{_rate_ci(o['successes'], o['n']) if o else '-'} | {p_str} |")
        md.append("")

    # ---- the bandit (paper Table I) and the arms over the rounds
    for run in sorted(out.glob("active_s*")):
        if not (run / "arms.json").is_file():
            continue
        arms = _load(run / "arms.json")
        md += [f"## Bandit statistics, {run.name} (paper Table I)", "",
               "| arm | pulls | mean reward | mean query time [s] | query success | paper: reward / time [s] / pulls |",
               "|---|---|---|---|---|---|"]
        for a, s in arms.items():
            pr = PAPER["arms"][a]
            md.append(f"| {a} | {s['pulls']} | {_num(s['mean_reward'])} | {_num(s['mean_query_time_s'])} | "
                      f"{_pct(s['query_success_rate'])} | {pr[0]} / {pr[1]} / {pr[2]} |")
        md.append("")
        log = _load_lines(run / "bandit.jsonl")
        if log:
            fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
            for a in arms:
                pulls = np.cumsum([x["arm"] == a for x in log])
                axes[0].plot(pulls, label=a)
                rs = [(x["t"], x["reward"]) for x in log if x["arm"] == a]
                if rs:
                    axes[1].plot(*zip(*rs, strict=True), ".", ms=3, label=a)
            axes[0].set_xlabel("query")
            axes[0].set_ylabel("cumulative pulls")
            axes[1].set_xlabel("query")
            axes[1].set_ylabel("reward")
            for ax in axes:
                ax.legend(fontsize=7)
            save(fig, f"arms_{run.name}.png", f"Arm pulls and rewards over the queries, {run.name}")

    # ---- pictures of planned grasps and of example queries (made by the experiment's pictures stage)
    pics = stages.get("pictures", {})
    if pics:
        md += ["## Pictures: planned grasps of the active model, and one query of each arm (the paper's Fig. 5)", ""]
        if "skipped" in pics:
            md += [f"Pictures were skipped: {pics['skipped']}.", ""]
        for name in pics.get("written", []):
            if (figs / name).is_file():
                images.append((name, name[:-4].replace("_", " ")))
                md += [f"![{name[:-4].replace('_', ' ')}](figures/{name})", ""]

    # ---- training curves
    for curves in sorted((out / "models").glob("*.curves.png")):
        name = f"training_{curves.stem.replace('.curves', '')}.png"
        pngs[name] = curves.read_bytes()
        images.append((name, f"Training curves, {curves.stem.replace('.curves', '')}"))
        md += [f"![training curves](figures/{name})", ""]

    # ---- stage times
    md += ["## Stages", "", "| stage | wall time [s] |", "|---|---|"]
    md += [f"| {k} | {v.get('wall_time_s', '-')} |" for k, v in stages.items()]
    md.append("")
    figs.mkdir(exist_ok=True)
    for name, data in pngs.items():
        with atomic_path(figs / name) as tmp:
            tmp.write_bytes(data)
    write_text_atomic(out / "report.md", "\n".join(md))
    write_text_atomic(out / "report.html", _html("\n".join(md)))
    return {"report_md": str(out / "report.md"), "report_html": str(out / "report.html"),
            "figures": [n for n, _ in images]}


def _html(md: str) -> str:
    """The report's markdown as a plain offline HTML page (tables, headings, images, paragraphs)."""
    body, table = [], []

    def flush_table():
        if table:
            rows = [r for r in table if not set(r.replace("|", "").strip()) <= {"-"}]
            cells = [[html.escape(c.strip()) for c in r.strip().strip("|").split("|")] for r in rows]
            body.append("<table><thead><tr>" + "".join(f"<th>{c}</th>" for c in cells[0]) + "</tr></thead><tbody>"
                        + "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in cells[1:]) + "</tbody></table>")
            table.clear()

    for line in md.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush_table()
        if line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("### "):
            body.append(f"<h3>{html.escape(line[4:])}</h3>")
        elif line.startswith("!["):
            alt, src = line[2:].split("](", 1)
            body.append(f'<figure><img src="{html.escape(src.rstrip(")"))}" alt="{html.escape(alt)}"><figcaption>{html.escape(alt)}</figcaption></figure>')
        elif line.strip():
            body.append(f"<p>{html.escape(line)}</p>")
    flush_table()
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
             "table{border-collapse:collapse;margin:1em 0;font-size:14px}td,th{border:1px solid #bbb;padding:4px 8px}"
             "th{background:#eee}img{max-width:100%}figcaption{font-size:12px;color:#555}")
    return f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>activegrasp report</title><style>{style}</style></head><body>{''.join(body)}</body></html>"

