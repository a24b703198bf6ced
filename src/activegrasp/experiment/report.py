"""The experiment's report (``activegrasp report DIR``): ``report.md`` and ``report.html`` with PNG
figures beside them (``figures/``), offline (nothing is fetched), the paper's numbers next to ours."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from activegrasp.errors import InputError
from activegrasp.experiment.config import EXPERIMENT_FORMAT_VERSION
from activegrasp.experiment.layout import (
    LEARNED,
    META_KINDS,
    METHODS,
    SECONDARY_SET,
    VARIANCE_SOURCES,
    Layout,
    records,
)
from activegrasp.experiment.reading import read_json
from activegrasp.geometry.grasp import CONFIG_NAMES
from activegrasp.metrics import cluster_rate, paired_difference
from activegrasp.outputs import atomic_path, check_output, is_png, write_text_atomic

PAPER = {
    "success": {"heuristic": None, "initial": 0.325, "passive": 0.525, "active": 0.50},
    "side": {"initial": 0.786, "passive": 1.0, "active": 0.933},
    "overhead": {"initial": 0.077, "passive": 0.345, "active": 0.24},
    "entropy_active": {"config": -6.1, "palm_pose": 0.1, "joints": -6.0},
    "entropy_heuristic": {"config": -33.6, "palm_pose": -1.5, "joints": -32.1},
    "arms": {"max_success": (0.965, 8.11, 933), "max_uncertainty": (0.922, 4.15, 522), "explore": (0.933, 2.53, 597)},
}
METHOD_COLOURS = {"heuristic": "tab:gray", "initial": "tab:blue", "passive": "tab:orange", "active": "tab:red",
                  "control": "tab:purple"}
"""One colour per method in every figure of the report."""
COMPARISONS = (("active", "passive"), ("active", "control"), ("active", "initial"), ("control", "initial"),
               ("passive", "initial"), ("initial", "heuristic"))
"""The paired differences the report judges: active - control is what the queries add; active -
passive is the paper's question."""
ALPHA = 0.05
"""A difference survives when its 95 % interval over objects x seeds excludes 0 and the sign-flip test over
objects gives p < ALPHA (:func:`activegrasp.metrics.paired_difference`)."""


def _outcomes(result: dict, seed) -> dict[tuple, bool]:
    """A result's scene outcomes keyed (seed, object, pose): the key paired_difference pairs on."""
    return {(seed, s["object"], int(s["pose"])): bool(s["success"]) for s in result.get("scenes", [])}


_LOADED: list[Path] = []  # the files this report read, the last one named when its content is wrong


def _load(path: Path, kind: type = dict):
    """A JSON file of the experiment, of top-level type ``kind``; a damaged one is a one-line error."""
    _LOADED.append(path)
    return read_json(path, kind)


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


def _is_report_json(p: Path) -> bool:
    try:
        d = json.loads(p.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    return isinstance(d, dict) and {"experiment", "success", "differences"} <= set(d)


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


def check_report_outputs(out: Path) -> None:
    """The report's files in ``out`` are absent or were written by this command."""
    check_output(out / "report.md", "report", "a report", _is_report_md)
    check_output(out / "report.html", "report", "a report", _is_report_html)
    check_output(out / "report.json", "report", "a report", _is_report_json)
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
    meta = _load(out / "experiment.json")
    if meta.get("format_version") != EXPERIMENT_FORMAT_VERSION:
        raise InputError(f"{out} holds an experiment of format {meta.get('format_version')!r}; this report reads "
                         f"{EXPERIMENT_FORMAT_VERSION} (rerun activegrasp experiment into a new folder)")
    check_report_outputs(out)
    _LOADED.clear()
    try:
        return _write_report(out)
    except (KeyError, TypeError, IndexError, AttributeError, ValueError) as exc:  # valid JSON, not what we wrote
        where = _LOADED[-1] if _LOADED else out
        raise InputError(f"{where} does not hold what activegrasp experiment writes ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''}); rerun activegrasp experiment on {out}") from None


class _Report:
    """What the sections share: the folder's layout and records, the markdown and the figures."""

    def __init__(self, out: Path) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self.plt = plt
        self.layout = Layout(out)
        self.exp = _load(self.layout.meta)["config"]
        self.stages = _load(self.layout.stages) if self.layout.stages.is_file() else {}
        self.md: list[str] = []
        self.images: list[tuple[str, str]] = []
        self.pngs: dict[str, bytes] = {}  # written at the end, once every file read was good
        self._results: dict[Path, dict] = {}
        self.data: dict = {"experiment": self.exp, "success": {}, "differences": {}}  # report.json: every number shown

    def result(self, path: Path) -> dict:
        if path not in self._results:
            self._results[path] = _load(path)
        return self._results[path]

    def evals(self) -> dict[str, dict[str, list[tuple[int | None, dict]]]]:
        """test set -> method -> [(seed index, evaluation result)], from the stage records."""
        res: dict[str, dict[str, list]] = {}
        for rec in records(self.stages, "eval"):
            f = self.layout.eval_file(rec["test_set"], rec["method"], rec["seed_index"])
            res.setdefault(rec["test_set"], {}).setdefault(rec["method"], []).append((rec["seed_index"], self.result(f)))
        return res

    def save(self, fig, name: str, caption: str) -> None:
        import io

        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, dpi=100, format="png")
        self.pngs[name] = buf.getvalue()
        self.plt.close(fig)
        self.images.append((name, caption))
        self.md.extend([f"![{caption}](figures/{name})", ""])


def _pooled(runs: list[tuple[int | None, dict]]) -> dict:
    """The object-level rate of one method over its seeds (objects x seeds resampled)."""
    succ, obj, seed = [], [], []
    for k, r in runs:
        for s in r.get("scenes", []):
            succ.append(bool(s["success"]))
            obj.append(s["object"])
            seed.append(-1 if k is None else k)
    return cluster_rate(succ, obj, seed)


def _rate_json(pooled: dict, rates: list) -> dict:
    return {"success_rate": pooled["success_rate"], "ci95_objects": list(pooled["ci95_objects"]), "n": pooled["n"],
            "effective_n": pooled["effective_n"], "design_effect": pooled["design_effect"], "per_seed": [float(x) for x in rates]}


def _difference_json(c: dict) -> dict:
    return {k: (list(c[k]) if k == "ci95" else [float(x) for x in c[k]] if k == "per_seed" else c[k])
            for k in ("difference", "ci95", "per_seed", "wins", "losses", "p_value", "verdict", "n_objects") if k in c}


def _ci(lo_hi) -> str:
    return f"[{100 * lo_hi[0]:.0f}, {100 * lo_hi[1]:.0f}]"


def _comparison(runs_a: list[tuple[int | None, dict]], runs_b: list[tuple[int | None, dict]]) -> dict:
    a, b = {}, {}
    for k, r in runs_a:
        a.update(_outcomes(r, k))
    for k, r in runs_b:
        b.update(_outcomes(r, k))
    return paired_difference(a, b, alpha=ALPHA)


def _other_recipe(name: str) -> str:
    from activegrasp.experiment.config import RECIPES

    return "(Other recipes: " + "; ".join(f"`--recipe {k}`: {r.description}" for k, r in RECIPES.items() if k != name) + ".)"


def _seeds_present(rep: _Report) -> int:
    """The learning seeds the folder's evaluations hold (a part or a merge of some of the experiment's)."""
    return len({r["seed_index"] for r in records(rep.stages, "eval") if r.get("seed_index") is not None})


def _statistics_intro(rep: _Report) -> None:
    exp = rep.exp
    recipe = exp.get("recipe_settings") or {}
    present = _seeds_present(rep)
    seeds = f"{exp['seeds']} learning seed(s)" if present in (0, exp["seeds"]) else f"{present} of {exp['seeds']} learning seeds"
    rep.md += [f"# activegrasp experiment: scale `{exp['scale']}`, recipe `{exp.get('recipe', 'paper')}`, seed {exp['seed']}, "
               f"{seeds}", "",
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
           "| method | success over objects x seeds [95 % CI] | per seed | mean ± std over seeds | attempts (effective) | "
           "design effect | side / overhead (seed 0) | paper |", "|---|---|---|---|---|---|---|---|"]
    for m in present:
        runs = by_method[m]
        pooled = _pooled(runs)
        rates = [r["overall"]["success_rate"] for _, r in runs]
        spread = f"{100 * np.mean(rates):.1f} ± {100 * np.std(rates):.1f}" if len(rates) > 1 else "-"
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
    md += [f"Per object, successes over all seeds ({set_name}):", "",
           "| object | " + " | ".join(present) + " |", "|---|" + "---|" * len(present)]
    for o in objects:
        cells = []
        for m in present:
            k = sum(r["objects"][o]["successes"] for _, r in by_method[m] if o in r["objects"])
            n = sum(r["objects"][o]["n"] for _, r in by_method[m] if o in r["objects"])
            cells.append(f"{k}/{n}")
        md.append(f"| {o} | " + " | ".join(cells) + " |")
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
           "| method | success over objects x seeds [95 % CI] | attempts (effective) |", "|---|---|---|"]
    for m in present:
        pooled = _pooled(by_method[m])
        rep.data["success"].setdefault("pooled", {})[m] = _rate_json(pooled, [])
        md.append(f"| {m} | {_pct(pooled['success_rate'])} {_ci(pooled['ci95_objects'])} | {pooled['n']} ({pooled['effective_n']:.0f}) |")
    md.append("")
    rows = [(a, b, _comparison(by_method[a], by_method[b])) for a, b in COMPARISONS if by_method.get(a) and by_method.get(b)]
    rows = [r for r in rows if r[2]]
    if rows:
        md += ["| comparison (pooled) | mean [95 % CI over objects x seeds] | wins / losses (scenes) | objects | p (sign flip) | verdict |",
               "|---|---|---|---|---|---|"]
        for a, b, c in rows:
            rep.data["differences"].setdefault("pooled", {})[f"{a} - {b}"] = _difference_json(c)
            ci = "-" if not np.isfinite(c["ci95"][0]) else f"[{100 * c['ci95'][0]:+.1f}, {100 * c['ci95'][1]:+.1f}]"
            md.append(f"| {a} − {b} | {100 * c['difference']:+.1f} {ci} | {c['wins']} / {c['losses']} | {c['n_objects']} | "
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
    rep.md += [f"## Where the seed spread comes from ({SECONDARY_SET} test set, passive model)", "",
               "Each source varied alone around the seed-0 passive model (variant 0 is that model): the autoencoder's seed "
               "(heads of seed 0), the heads' seed (encoder of seed 0), the planner's start seed (same model and scenes), "
               "the test scenes (same model); the first row varies the learning seed (heads, planner and update seeds; the "
               "learning seeds share one frozen encoder, so the encoder row is a source the seeds do not hold). Share: the "
               "source's variance over the learning seeds' (sources are not additive: each also holds the evaluation's noise).", "",
               "| source | success per variant [%] | mean ± std [points] | share of the seeds' variance |", "|---|---|---|---|"]
    for source, v in rates.items():
        v = np.array(v) * 100
        var = np.var(v / 100, ddof=1) if len(v) > 1 else float("nan")
        share = f"{var / total:.2f}" if np.isfinite(var) and np.isfinite(total) and total > 0 else "-"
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
    ucb = [(k, r) for k, r in evals.get(SECONDARY_SET, {}).get("active", []) if k == 0]
    rows = []
    if ucb and (L.run_dir("active", 0) / "arms.json").is_file():
        rows.append(("ucb (the active model)", _load(L.run_dir("active", 0) / "arms.json"), ucb[0][1], None))
    for rec in abl:
        f = L.ablation_file(rec["strategy"])
        res = rep.result(f) if f.is_file() else None
        test = _comparison([(0, res)], ucb) if res and ucb else None
        rows.append((rec["strategy"], rec["arms"], res, test))
    names = list(dict.fromkeys(a for _, arms, _, _ in rows for a in arms))  # every arm any run played, in order
    rep.md += [f"## Bandit ablations (seed 0, {SECONDARY_SET} test set)", "",
               "Active learning from the same initial model with another query strategy in place of UCB; the difference "
               "from the UCB model on the same scenes, with its interval over objects and the sign-flip test.", "",
               f"| strategy | pulls ({' / '.join(a.replace('_', ' ') for a in names)}) | query success | "
               "test success [95 % CI over objects] | − UCB [points] | p |", "|---|---|---|---|---|---|"]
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


def arm_table(arms: dict) -> list[str]:
    """Markdown rows of an ``arms.json`` (any registered arm; the paper's figures beside its own three)."""
    out = ["| arm | pulls | mean reward [range] | mean query time [s] | query success | no free grasp | near-duplicates | "
           "paper: reward / time [s] / pulls |", "|---|---|---|---|---|---|---|---|"]
    for a, s in arms.items():
        pr = PAPER["arms"].get(a)
        rng = s.get("reward_range")
        out.append(f"| {a} | {s['pulls']} | {_num(s['mean_reward'])}" + (f" [{rng[0]:.2f}, {rng[1]:.2f}]" if rng else "")
                   + f" | {_num(s['mean_query_time_s'])} | {_pct(s['query_success_rate'])} | {s.get('infeasible', '-')} | "
                   f"{s.get('near_duplicates', '-')} | " + (f"{pr[0]} / {pr[1]} / {pr[2]}" if pr else "-") + " |")
    return out


def update_table(ups: list[dict]) -> list[str]:
    """How much the updates moved the model: mean |delta p| on the round's new labels and on a fixed probe
    set of heuristic grasps, and the error on the new labels before and after, per kind of update."""
    out = ["| update | n | grasps each (mean) | mean abs change of p: new labels | probe set | "
           "abs error on new labels: before → after |", "|---|---|---|---|---|---|"]
    for kind in ("round", "full"):
        xs = [x for x in ups if x["update"] == kind]
        if not xs:
            continue

        def m(key, xs=xs):
            v = [x[key] for x in xs if x.get(key) is not None]
            return float(np.mean(v)) if v else None

        out.append(f"| {kind} | {len(xs)} | {m('n_grasps'):.0f} | {_num(m('new_abs_dp_mean'))} | {_num(m('probe_abs_dp_mean'))} | "
                   f"{_num(m('new_abs_error_before'))} → {_num(m('new_abs_error_after'))} |")
    return out


def _bandit_section(rep: _Report) -> None:
    for rec in records(rep.stages, "learn"):
        if rec["method"] != "active":
            continue
        run = rep.layout.run_dir("active", rec["seed_index"])
        if not (run / "arms.json").is_file():
            continue
        arms = _load(run / "arms.json")
        rep.md += [f"## Bandit statistics, {run.name} (paper Table I)", "", *arm_table(arms), ""]
        ups = _load_lines(run / "updates.jsonl")
        if ups:
            rep.md += update_table(ups) + [""]
        log = _load_lines(run / "bandit.jsonl")
        if log:
            fig, axes = rep.plt.subplots(1, 2, figsize=(9, 3.2))
            for a in arms:
                axes[0].plot(np.cumsum([x["arm"] == a for x in log]), label=a)
                rs = [(x["t"], x["reward"]) for x in log if x["arm"] == a]
                if rs:
                    axes[1].plot(*zip(*rs, strict=True), ".", ms=3, label=a)
            axes[0].set_xlabel("query")
            axes[0].set_ylabel("cumulative pulls")
            axes[1].set_xlabel("query")
            axes[1].set_ylabel("reward")
            for ax in axes:
                ax.legend(fontsize=7)
            rep.save(fig, f"arms_{run.name}.png", f"Arm pulls and rewards over the queries, {run.name}")


def _pictures_section(rep: _Report) -> None:
    found = records(rep.stages, "pictures")
    if not found:
        return
    pics = found[0]
    rep.md += ["## Pictures: planned grasps of the active model, and one query of each arm (the paper's Fig. 5)", ""]
    if "skipped" in pics:
        rep.md += [f"Pictures were skipped: {pics['skipped']}.", ""]
    for name in pics.get("written", []):
        if (rep.layout.figures / name).is_file():
            rep.images.append((name, name[:-4].replace("_", " ")))
            rep.md += [f"![{name[:-4].replace('_', ' ')}](figures/{name})", ""]


def _training_section(rep: _Report) -> None:
    for curves in sorted(rep.layout.models_dir.glob("*.curves.png")):
        name = f"training_{curves.stem.replace('.curves', '')}.png"
        rep.pngs[name] = curves.read_bytes()
        rep.images.append((name, f"Training curves, {curves.stem.replace('.curves', '')}"))
        rep.md += [f"![training curves](figures/{name})", ""]


STUDY_KINDS = ("variance", "sweep", "ablation")
"""Stage kinds outside the experiment's core (every seed's models, active run, control, evaluations, label efficiency)."""


def _stages_section(rep: _Report) -> None:
    from activegrasp.timing import PARTS

    stages = {k: v for k, v in rep.stages.items() if v.get("kind") not in META_KINDS}
    total = sum(v.get("wall_time_s", 0) or 0 for v in stages.values())
    core = sum(v.get("wall_time_s", 0) or 0 for v in stages.values() if v.get("kind") not in STUDY_KINDS)
    by_kind: dict[str, float] = {}
    for v in stages.values():
        by_kind[v.get("kind", "-")] = by_kind.get(v.get("kind", "-"), 0.0) + (v.get("wall_time_s", 0) or 0)
    parts = _load(rep.layout.meta).get("parts")
    rep.data["stage_times"] = {"total_s": round(total, 1), "core_s": round(core, 1), "by_kind_s": {k: round(t, 1) for k, t in by_kind.items()},
                               "stages": {k: {"kind": v.get("kind"), "wall_time_s": v.get("wall_time_s"), "part": v.get("part"),
                                              "time_parts_s": v.get("time_parts_s"), "worker_time_s": v.get("worker_time_s")}
                                          for k, v in stages.items()}, "parts": parts}
    rep.md += ["## Stages", "", f"Total wall time {total / 3600:.2f} h (the core, without the variance runs, the sweep and the "
               f"ablations: {core / 60:.0f} min): " + ", ".join(
                   f"{k} {t / 60:.1f} min" for k, t in sorted(by_kind.items(), key=lambda kv: -kv[1])) + ".", ""]
    if parts:
        meta = _load(rep.layout.meta)
        machines = meta.get("machines") or {}
        rep.md += [f"Merged from {len(parts)} parts, each run in its own folder (the stages that two parts both ran, such as "
                   "the heuristic data, are counted once above; each part's own total is its wall time, without the stages it "
                   "reused from another part):", "",
                   "| part | stages | wall time [min] | commit | machine | heuristic successes per set |", "|---|---|---|---|---|---|"]
        rep.md += [f"| {p['part']} | {p['stages']} | {p['wall_time_s'] / 60:.1f} | "
                   f"{(p.get('provenance') or {}).get('git_commit') or '-'}{' (dirty)' if (p.get('provenance') or {}).get('git_dirty') else ''} | "
                   f"{'; '.join(_machine_words(machines.get(k)) for k in p.get('machines', [])) or '-'} | "
                   f"{' / '.join(str(x) for x in p.get('heuristic_successes', [])) or '-'} |" for p in parts]
        rep.md.append("")
        if meta.get("differ_by_machine"):
            rep.md += [f"Stages that came out differently on the parts' machines (contact simulation amplifies the last bits of "
                       f"another CPU's arithmetic): {', '.join(meta['differ_by_machine'])}. "
                       + ("Each part's heuristic evaluation is paired with its own seeds." if meta.get("heuristic_per_seed") else ""), ""]
    rep.md += ["Parts of the driver's wall time (simulation: trials and settling in workers or the oracle; perception: observing "
               "the scenes; planning; training; saving checkpoints). An evaluation's workers plan and simulate side by side: "
               "its planning column is their summed planning seconds, not wall time.", "",
               "| stage | kind | wall time [s] | " + " | ".join(PARTS) + " |", "|---|---|---|" + "---|" * len(PARTS)]
    for k, v in stages.items():
        tp = v.get("time_parts_s") or {}
        wt = v.get("worker_time_s") or {}
        cells = [f"{tp[p]:.0f}" if p in tp else (f"({wt[p]:.0f})" if p in wt else "") for p in PARTS]
        rep.md.append(f"| {k} | {v.get('kind', '-')} | {v.get('wall_time_s', '-')} | " + " | ".join(cells) + " |")
    rep.md.append("")


def _machine_words(m: dict | None) -> str:
    """A machine record in a few words: CPU, cores, GPU, torch's kernels and threads."""
    if not m:
        return "-"
    cpu = (m.get("cpu") or {}).get("model") or "?"
    gpu = f", {m['gpu']}" if m.get("gpu") else ""
    return f"{cpu} ({m.get('logical_cpus')} cores{gpu}, {m.get('torch_cpu_capability')}, {m.get('torch_threads')} threads)"


def _write_report(out: Path) -> dict:
    rep = _Report(out)
    figs = rep.layout.figures
    if figs.exists() and not figs.is_dir():
        raise InputError(f"{figs} is a file; the report writes its figures in that folder")
    evals = rep.evals()
    _statistics_intro(rep)
    head = len(rep.md)
    for set_name, by_method in evals.items():
        _success_section(rep, set_name, by_method)
    _pooled_section(rep, evals)
    _label_section(rep, evals)
    _variance_section(rep, evals)
    _sweep_section(rep, evals)
    _entropy_section(rep)
    _ablation_section(rep, evals)
    _bandit_section(rep)
    _pictures_section(rep)
    _training_section(rep)
    _stages_section(rep)
    rep.md[head:head] = _summary_box(rep) + _paper_headline(rep)
    figs.mkdir(exist_ok=True)
    for name, data in rep.pngs.items():
        with atomic_path(figs / name) as tmp:
            tmp.write_bytes(data)
    write_text_atomic(rep.layout.report_md, "\n".join(rep.md))
    write_text_atomic(rep.layout.report_json, json.dumps(_finite(rep.data), indent=1, sort_keys=True, default=str))
    write_text_atomic(rep.layout.report_html, _html("\n".join(rep.md)))
    return {"report_md": str(rep.layout.report_md), "report_html": str(rep.layout.report_html), "report_json": str(rep.layout.report_json),
            "figures": [n for n, _ in rep.images]}


def _finite(x):
    """JSON without NaN (an interval not judged is null)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, np.generic):
        return _finite(x.item())
    return x


PAPER_HEADLINE = Path(__file__).with_name("paper_headline.json")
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


def _html(md: str) -> str:
    """The report's markdown as an offline HTML page, rendered by markdown-it-py (CommonMark with tables; raw
    HTML in the text is escaped, not passed through)."""
    from markdown_it import MarkdownIt

    body = MarkdownIt("commonmark", {"html": False}).enable("table").render(md)
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
             "table{border-collapse:collapse;margin:1em 0;font-size:14px}td,th{border:1px solid #bbb;padding:4px 8px}"
             "th{background:#eee}img{max-width:100%}blockquote{border:2px solid #4a7;background:#f3faf5;margin:1em 0;"
             "padding:.2em 1em;border-radius:6px}")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>activegrasp report</title><style>{style}</style></head>"
            f"<body>{body}</body></html>")
