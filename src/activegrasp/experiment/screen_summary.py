"""The screen's table (``summary.json`` and ``summary.md`` of an ``activegrasp screen`` folder): per variant, pooled
over the test sets and the seeds it ran on, its online model and its fresh fit against passive models given as
many random heuristic labels, its control, the initial model and the default; intervals over objects x seeds,
the sign-flip test over objects (:func:`activegrasp.metrics.paired_difference`). Read from the evaluations only:
the parts' (initial, passive, the default's runs) and the screen's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from activegrasp.active.recipes import recipe as active_recipe
from activegrasp.errors import InputError
from activegrasp.experiment.layout import Layout
from activegrasp.experiment.reading import read_json
from activegrasp.jsonl import read_jsonl
from activegrasp.outputs import write_text_atomic

ALPHA = 0.05


OUTCOME_KEYS = ("object", "pose", "success", "p_success")
"""What the table reads of an evaluation's scenes; the screen keeps them beside each of its evaluations
(``<model>.outcomes.json``, a few KB, what a records folder commits) and may drop the full record."""


def outcomes_file(path: Path) -> Path:
    return path.with_name(path.stem + ".outcomes.json")


def write_outcomes(path: Path) -> dict:
    """The outcomes of the evaluation record ``path``, written beside it; returns {"n": scenes}."""
    r = read_json(path, hint="rerun activegrasp screen to redo it")
    scenes = [{k: s.get(k) for k in OUTCOME_KEYS} for s in r.get("scenes", [])]
    write_text_atomic(outcomes_file(path), json.dumps({"scenes": scenes}))
    return {"n": len(scenes)}


def _scenes(path: Path, k: int, set_name: str) -> tuple[dict, list] | None:
    """(outcomes keyed (seed, set/object, pose), [(p_success, success)] of the planned grasps), or None: not there.
    Read from the evaluation record or, without it, its outcomes file."""
    if not path.is_file():
        path = outcomes_file(path)
        if not path.is_file():
            return None
    r = read_json(path, hint="rerun activegrasp screen (or the part) to redo it")
    sc = {(k, f"{set_name}/{s['object']}", int(s["pose"])): bool(s["success"]) for s in r.get("scenes", [])}
    planned = [(float(s["p_success"]), float(s["success"])) for s in r.get("scenes", []) if s.get("p_success") is not None]
    return sc, planned


class _Seed:
    """What one seed's part and the screen hold for it: outcomes per (variant, model)."""

    def __init__(self, out: Path, k: int, part: Path) -> None:
        from activegrasp.experiment.screen_variants import DEFAULT, eval_file

        self.k, self.L = k, Layout(part)
        stages = read_json(self.L.stages, hint="the part's records are needed to summarise the screen")
        self.part_stages = stages
        self.sets = sorted({v["test_set"] for v in stages.values() if isinstance(v, dict) and v.get("kind") == "eval"
                            and v.get("method") == "initial"})
        self.label_counts = sorted({int(v["extra_grasps"]) for v in stages.values() if isinstance(v, dict)
                                    and v.get("kind") == "label" and v.get("method") == "passive"})
        L = self.L
        base = {"initial": lambda s: L.eval_file(s, "initial", k), "passive": lambda s: L.eval_file(s, "passive", k)}
        base.update({f"passive_n{n}": (lambda s, n=n: L.label_file("passive", k, n, s)) for n in self.label_counts})
        default = {"online": lambda s: L.eval_file(s, "active", k), "control": lambda s: L.eval_file(s, "control", k),
                   "fresh": lambda s: eval_file(out, k, DEFAULT, s, "fresh")}
        default.update({f"online_n{n}": (lambda s, n=n: L.label_file("active", k, n, s)) for n in self.label_counts})
        default.update({f"fresh_n{n}": (lambda s, n=n: eval_file(out, k, DEFAULT, s, f"fresh_n{n}")) for n in self.label_counts})
        self.base = {m: self._read(f) for m, f in base.items()}
        self.default = {m: self._read(f) for m, f in default.items()}
        self.out = out

    def _read(self, file_of) -> tuple[dict, list] | None:
        """A model's outcomes over every test set (None unless every set is there)."""
        sc, planned = {}, []
        for s in self.sets:
            got = _scenes(file_of(s), self.k, s)
            if got is None:
                return None
            sc.update(got[0])
            planned.extend(got[1])
        return sc, planned

    def variant(self, name: str, models: tuple[str, ...]) -> dict:
        from activegrasp.experiment.screen_variants import DEFAULT, eval_file

        if name == DEFAULT:
            return dict(self.default)
        return {m: self._read(lambda s, m=m: eval_file(self.out, self.k, name, s, m)) for m in models}


def _diff(a: dict | None, b: dict | None) -> dict | None:
    from activegrasp.metrics import paired_difference

    if not a or not b:
        return None
    p = paired_difference(a, b, alpha=ALPHA)
    if not p:
        return None
    return {k: (list(p[k]) if k == "ci95" else p[k]) for k in ("difference", "ci95", "per_seed", "p_value", "survives", "verdict",
                                                             "wins", "losses", "n_objects", "n_seeds") if k in p}


def _rate(sc: dict | None) -> dict | None:
    from activegrasp.metrics import cluster_rate

    if not sc:
        return None
    keys = sorted(sc, key=repr)
    c = cluster_rate([sc[x] for x in keys], [x[1] for x in keys], [x[0] for x in keys])
    return {"success_rate": c["success_rate"], "ci95_objects": list(c["ci95_objects"]), "n_scenes": len(keys)}


def _pool(seeds: list[_Seed], get) -> dict | None:
    """The union over seeds of one model's outcomes (None when a seed lacks it)."""
    out = {}
    for s in seeds:
        got = get(s)
        if got is None:
            return None
        out.update(got[0])
    return out or None


def targets(counts: list[int]) -> dict[str, str]:
    """Issue 31's targets for the chosen default (name: what it asks), at the screen's equal-label points ``counts``
    (its first two and last: 512, 1,024 and 2,048 at paper scale)."""
    first, second, last = counts[0], counts[min(1, len(counts) - 1)], counts[-1]
    return {
        f"n{last} >= +5, above 0": f"final model - passive given {last} random labels at least +5 points, its interval's lower bound above 0",
        f"n{first} above 0": f"... given {first}: lower bound above 0",
        f"n{second} above 0": f"... given {second}: lower bound above 0",
        "control - initial above -3": "the no-query control - initial model's lower bound above -3 points (a fresh final fit's "
                                      "control is the initial model)",
        "active - control above 0": "final model - its control: lower bound above 0",
        "calibration no worse": "planned-grasp calibration gap no larger in size than the initial model's",
        "no free grasp < 5 %": "queries whose alternatives all collide: under 5 %",
    }


def _targets(row: dict, counts: list[int]) -> dict:
    """Which of :func:`targets` a variant's online model and its fresh fit meet (None: not measured)."""
    d, cal = row["differences"], row["calibration"]
    nofree = [f["queries"]["infeasible_share"] for f in row["per_seed"].values() if f["queries"].get("infeasible_share") is not None]
    first, second, last = counts[0], counts[min(1, len(counts) - 1)], counts[-1]

    partial: dict[str, list[str]] = {"online": [], "fresh": []}

    def above(x, bound=0.0, least=None):
        if not x:
            return None
        return bool(x["ci95"][0] > bound and (least is None or x["difference"] >= least))

    def seeds_short(m, names_and_diffs):
        for name, x in names_and_diffs:
            if x and x.get("n_seeds", len(row["seeds"])) < len(row["seeds"]):
                partial[m].append(name)

    out = {}
    for m in ("online", "fresh"):
        c, ci = cal.get(m), cal.get("initial")
        out[m] = dict(zip(targets(counts), (
            above(d.get(f"{m} - passive_n{last}"), 0.0, 0.05),
            above(d.get(f"{m} - passive_n{first}")),
            above(d.get(f"{m} - passive_n{second}")),
            above(d.get("control - initial"), -0.03) if m == "online" else True,  # fresh: the control is the initial model
            above(d.get("online - control" if m == "online" else "fresh - initial")),
            None if not (c and ci) else bool(abs(c["gap"]) <= abs(ci["gap"])),
            None if not nofree else bool(float(np.mean(nofree)) < 0.05),
        ), strict=True))
        names = list(targets(counts))
        seeds_short(m, [(names[0], d.get(f"{m} - passive_n{last}")), (names[1], d.get(f"{m} - passive_n{first}")),
                        (names[2], d.get(f"{m} - passive_n{second}"))])
    return {**out, "on_fewer_seeds": partial}


def _calibration(seeds: list[_Seed], get) -> dict | None:
    pr = []
    for s in seeds:
        got = get(s)
        if got is None:
            return None
        pr.extend(got[1])
    if not pr:
        return None
    p, y = np.array(pr).T
    return {"predicted": float(p.mean()), "achieved": float(y.mean()), "gap": float(p.mean() - y.mean())}


def query_entropy(queries: Path) -> dict:
    """The Gaussian entropy of a run's query configurations (14-D), or why there is none (too few for the fit)."""
    from activegrasp.evaluation.entropy import gaussian_entropy, read_configs

    try:
        return {"query_entropy": gaussian_entropy(read_configs(queries), "queries")}
    except Exception as exc:  # DatasetError: too few queries for a 14-D fit (a tiny screen)
        return {"query_entropy": None, "query_entropy_skipped": str(exc).splitlines()[0]}


def _run_facts(out: Path, stages: dict, seed: _Seed, name: str) -> dict:
    """The variant's queries on this seed: without a free grasp, their success, their entropy; the wall time."""
    from activegrasp.experiment.screen_variants import DEFAULT, VARIANTS, run_dir

    k = seed.k
    if name == DEFAULT:
        rec = seed.part_stages.get(f"active_s{k}", {})
        run = seed.L.run_dir("active", k)
        wall = sum(float(seed.part_stages.get(f"{m}_s{k}", {}).get("wall_time_s", 0.0)) for m in ("active", "control"))
    else:
        rec = stages.get(f"s{k}/{name}/active", {})
        run = run_dir(out, k, name) / "active"
        wall = 0.0
    wall += sum(float(v.get("wall_time_s", 0.0)) for key, v in stages.items() if key.startswith(f"s{k}/{name}/"))
    facts = {"infeasible_share": rec.get("infeasible_share"), "query_success_rate": rec.get("query_success_rate"),
             "pulls": {a: v.get("pulls") for a, v in (rec.get("arms") or {}).items()}, "wall_time_s": round(wall, 1)}
    judged = [x for x in (read_jsonl(run / "updates.jsonl") if (run / "updates.jsonl").is_file() else [])
              if x.get("judge_success") is not None]
    if judged:  # the planner's success on the judge's held-out scenes, per judged round
        facts["judge_success"] = [round(float(x["judge_success"]), 4) for x in judged]
        if VARIANTS[name].changes.get("judge_selects", True):  # else the judge only watched: nothing was kept by it
            facts["judge_kept_epoch"] = [x.get("clf_kept_epoch") for x in judged]
    recorded = stages.get(f"s{k}/{name}/fresh", {})
    if "query_entropy" in recorded:
        facts.update({x: recorded[x] for x in ("query_entropy", "query_entropy_skipped") if x in recorded})
    elif (run / "active.h5").is_file():  # a fresh fit recorded before the entropy was
        facts.update(query_entropy(run / "active.h5"))
    return facts


def summarise(out: str | Path, parts: dict[int, Path] | None = None) -> dict:
    """The screen's table from what its folder and its parts hold now (variants and seeds so far). ``parts``: where
    each seed's part records are now (a part's folder, or a merged records folder holding it), in place of the
    folders the screen ran from (``screen.json``)."""
    from activegrasp.experiment.screen_variants import DEFAULT, VARIANTS, changing

    out = Path(out)
    meta = read_json(out / "screen.json", hint="not an activegrasp screen folder")
    stages = read_json(out / "stages.json") if (out / "stages.json").is_file() else {}
    where = {int(k): Path(out) / p for k, p in meta.get("parts", {}).items()}  # relative to the screen folder
    if parts is not None:
        missing = sorted(set(where) - set(parts))
        if missing:
            raise InputError(f"the screen ran seeds {', '.join(map(str, missing))} too; give their parts' records as well")
        where = {k: parts[k] for k in where}
    seeds = [_Seed(out, k, where[k]) for k in sorted(where)]
    counts = seeds[0].label_counts if seeds else []
    res = {"experiment": meta.get("experiment"), "parts": meta.get("parts"), "machines": meta.get("machines"),
           "label_counts": counts, "variants": {}}
    default_online = {s.k: s.default.get("online") for s in seeds}
    default_fresh = {s.k: s.default.get("fresh") for s in seeds}
    recipe_name = (meta.get("experiment") or {}).get("recipe") or "ensemble"
    recipe_strategy = active_recipe(recipe_name).strategy
    for name in changing(recipe_name, None):  # a variant that changes nothing of the parts' recipe has no row
        v = VARIANTS[name]
        models = ("online", "fresh", *(f"online_n{n}" for n in counts), *(f"fresh_n{n}" for n in counts),
                  *(("control",) if v.own_control else ()), *(("initial",) if v.own_initial else ()))
        per = {s.k: s.variant(name, models) for s in seeds}
        ran = [s for s in seeds if per[s.k].get("online") is not None]
        stopped = sorted(int(key.split("/")[0][1:]) for key in stages if key.endswith(f"/{name}/stopped"))
        row: dict = {"description": v.description, "strategy": v.strategy or recipe_strategy, "changes": v.changes, "seeds": [s.k for s in ran],
                     "stopped_on_seeds": stopped}
        if not ran:
            res["variants"][name] = row
            continue

        def model(m, per=per):
            return lambda sd: per[sd.k].get(m) if m in per[sd.k] else None

        def own_or_default_control(s, per=per, v=v):
            return per[s.k].get("control") if v.own_control else s.default.get("control")

        def base(m):
            return lambda sd: sd.base.get(m)

        get = {m: model(m) for m in models}
        get["control"] = own_or_default_control
        get.update({m: base(m) for m in ("initial", "passive", *(f"passive_n{n}" for n in counts))})
        own_initial = model("initial") if v.own_initial else base("initial")  # the variant's initial model
        if v.own_initial:
            get["part initial"], get["initial"] = base("initial"), own_initial
        pool = {m: _pool(ran, g) for m, g in get.items()}
        # the fresh fit's comparisons pool the seeds that have it: the default's row reads every part's run, and a
        # screen may not have fitted them all yet
        fitted = [s for s in ran if per[s.k].get("fresh") is not None]
        fresh = {m: _pool(fitted, g) for m, g in get.items()} if len(fitted) < len(ran) else pool
        both = [s for s in fitted if default_fresh[s.k] is not None]  # the seeds with this fresh fit and the default's
        d_online, d_fresh = _pool(ran, lambda s: default_online[s.k]), _pool(both, lambda s: default_fresh[s.k])
        final = counts[-1] if counts else None
        diffs = {f"online - passive_n{n}": _diff(pool.get(f"online_n{n}") if n != final else pool["online"], pool.get(f"passive_n{n}"))
                 for n in counts}
        for n in counts[:-1]:  # fresh fits after n queries, over the seeds that have them (added to the screen after its seed 0)
            have = [s for s in ran if per[s.k].get(f"fresh_n{n}") is not None]
            diffs[f"fresh - passive_n{n}"] = _diff(_pool(have, model(f"fresh_n{n}")), _pool(have, base(f"passive_n{n}"))) \
                if have else None
        diffs.update({
            f"fresh - passive_n{final}": _diff(fresh["fresh"], fresh.get(f"passive_n{final}")),
            "online - passive (twice the data)": _diff(pool["online"], pool["passive"]),
            "online - control": _diff(pool["online"], pool["control"]),
            "control - initial": _diff(pool["control"], pool["initial"]),
            "online - initial": _diff(pool["online"], pool["initial"]),
            "fresh - online": _diff(fresh["fresh"], fresh["online"]),
            "fresh - initial": _diff(fresh["fresh"], fresh["initial"]),  # a fresh final fit's active - control
            "online - default": None if name == DEFAULT else _diff(pool["online"], d_online),
            "fresh - default fresh": None if name == DEFAULT else _diff(_pool(both, get["fresh"]), d_fresh),
            **({"initial - part initial": _diff(pool["initial"], pool["part initial"])} if v.own_initial else {}),
        })
        row["success"] = {m: _rate((fresh if m == "fresh" else pool).get(m)) for m in ("online", "fresh", "control", "initial", "passive")}
        row["differences"] = diffs
        row["calibration"] = {"online": _calibration(ran, model("online")), "fresh": _calibration(fitted, model("fresh")),
                              "initial": _calibration(ran, own_initial)}
        row["per_seed"] = {str(s.k): {"initial": _rate((own_initial(s) or (None,))[0]),
                                      f"online - passive_n{final}": _diff(per[s.k]["online"][0], (s.base.get(f"passive_n{final}") or ({},))[0]),
                                      f"fresh - passive_n{final}": _diff((per[s.k].get("fresh") or ({},))[0],
                                                                         (s.base.get(f"passive_n{final}") or ({},))[0]),
                                      "queries": _run_facts(out, stages, s, name)} for s in ran}
        row["targets"] = _targets(row, counts) if counts else {}
        res["variants"][name] = row
    res["targets"] = targets(counts) if counts else {}
    return res


def variant_seeds(out: Path, name: str, parts: dict[int, Path] | None = None) -> list[int]:
    """The seeds on which variant ``name`` has its online model evaluated on every test set (``parts``: as summarise's)."""
    return list(summarise(out, parts)["variants"].get(name, {}).get("seeds", []))


def online_minus_default(out: Path, name: str, seeds, parts: dict[int, Path] | None = None) -> float | None:
    """The pooled difference of a variant's online model to the default's over ``seeds`` (None: not all there)."""
    res = summarise(out, parts)
    row = res["variants"].get(name, {})
    if sorted(row.get("seeds", [])) != sorted(seeds):
        return None
    d = (row.get("differences") or {}).get("online - default")
    return None if d is None else d["difference"]


def _pp(d: dict | None) -> str:
    if not d:
        return "-"
    mark = "**" if d.get("survives") else ""
    return f"{mark}{100 * d['difference']:+.1f}{mark} [{100 * d['ci95'][0]:+.1f}, {100 * d['ci95'][1]:+.1f}]"


def _seeds_pp(d: dict | None, n_seeds: int) -> str:
    """A difference, saying over how many seeds when fewer than the row's."""
    return _pp(d) + (f" ({d['n_seeds']} seed{'s' if d['n_seeds'] > 1 else ''})" if d and d.get("n_seeds", n_seeds) < n_seeds else "")


def _markdown(res: dict) -> str:
    counts = res["label_counts"]
    shown = sorted(set(counts[:2] + counts[-1:]))  # 512, 1,024 and 2,048 at paper scale
    head = ["variant", "seeds", "online", *(f"online - passive n{n}" for n in shown),
            *(f"fresh - passive n{n}" for n in shown), "online - control", "control - initial", "online - default", "fresh - default fresh",
            "calibration gap online / fresh (initial)", "no free grasp", "query entropy", "wall [min]"]
    lines = ["# The screen", "",
             "Each variant is the recipe with one change on; pooled over the test sets and the seeds it ran on. Differences in "
             "points with the 95 % interval over objects x seeds; **bold**: survives (interval excludes 0 and sign-flip p < 0.05). "
             "*online*: the active run's own model; *fresh*: the initial data plus its queries fitted as the passive models are; "
             "*passive nN*: the initial data plus N random heuristic grasps.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, row in res["variants"].items():
        if "success" not in row:
            lines.append(f"| {name} | {'stopped' if row.get('stopped_on_seeds') else 'not run'} |" + " |" * (len(head) - 2))
            continue
        d, cal = row["differences"], row["calibration"]
        facts = list(row["per_seed"].values())
        nofree = [f["queries"]["infeasible_share"] for f in facts if f["queries"].get("infeasible_share") is not None]
        ent = [f["queries"]["query_entropy"] for f in facts if f["queries"].get("query_entropy") is not None]
        wall = sum(f["queries"]["wall_time_s"] for f in facts) / 60
        gap = " / ".join("-" if not cal.get(m) else f"{100 * cal[m]['gap']:+.0f}" for m in ("online", "fresh"))
        gap += f" ({100 * cal['initial']['gap']:+.0f})" if cal.get("initial") else ""
        cells = [name, ",".join(map(str, row["seeds"])), f"{100 * row['success']['online']['success_rate']:.1f}",
                 *(_pp(d.get(f"online - passive_n{n}")) for n in shown),
                 *(_seeds_pp(d.get(f"fresh - passive_n{n}"), len(row["seeds"])) for n in shown), _pp(d.get("online - control")), _pp(d.get("control - initial")),
                 _pp(d.get("online - default")), _pp(d.get("fresh - default fresh")), gap,
                 f"{100 * float(np.mean(nofree)):.1f} %" if nofree else "-", f"{float(np.mean(ent)):.1f}" if ent else "-", f"{wall:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    goals = res.get("targets") or {}
    if goals:
        lines += ["", "Issue 31's targets for the chosen default, per variant for its online model and its fresh fit (yes, no; "
                      "- not measured; * on fewer seeds than the row): " + "; ".join(f"*{k}*: {v}" for k, v in goals.items()) + ".", "",
                  "| variant | model | " + " | ".join(goals) + " | met |", "|" + "---|" * (len(goals) + 3)]
        for name, row in res["variants"].items():
            tg = row.get("targets") or {}
            for m, t in ((m, t) for m, t in tg.items() if m in ("online", "fresh")):
                short = tg.get("on_fewer_seeds", {}).get(m, [])
                marks = ["-" if t[k] is None else ("yes" if t[k] else "no") + ("*" if k in short else "") for k in goals]
                lines.append(f"| {name} | {m} | " + " | ".join(marks) + f" | {sum(v is True for v in t.values())} of {len(goals)} |")
    judge = [(name, k, f["queries"]) for name, row in res["variants"].items() for k, f in (row.get("per_seed") or {}).items()
             if f["queries"].get("judge_success")]
    if judge:
        lines += ["", "Judged runs: the planner's success on the judge's held-out scenes, mean of the first and the last quarter "
                      "of the judged rounds; where the judge selected, the full updates that kept the weights they started from:"]
        for name, k, f in judge:
            js, q = f["judge_success"], max(1, len(f["judge_success"]) // 4)
            kept = "the updates not selected on it"
            if "judge_kept_epoch" in f:
                later = [e + 1 for e in f["judge_kept_epoch"] if e is not None and e >= 0]
                kept = (f"{len(js) - len(later)} of {len(js)} full updates kept their start"
                        + (f", the others their epoch {np.median(later):g} (median)" if later else ""))
            lines.append(f"- {name}, seed {k}: {100 * np.mean(js[:q]):.0f} % -> {100 * np.mean(js[-q:]):.0f} % over {len(js)} "
                         f"judged rounds; {kept}")
    own = [(name, row) for name, row in res["variants"].items() if (row.get("differences") or {}).get("initial - part initial")]
    if own:
        lines += ["", "Variants from an initial model of their own (their control - initial is against it): " + "; ".join(
            f"{name}: initial {100 * row['success']['initial']['success_rate']:.1f} %, "
            f"{_pp(row['differences']['initial - part initial'])} over the part's" for name, row in own)]
    lines += ["", "Initial model per seed (pooled success): " + ", ".join(
        f"seed {k}: {100 * v['initial']['success_rate']:.1f} %" for k, v in
        next((r["per_seed"] for r in res["variants"].values() if r.get("per_seed")), {}).items() if v.get("initial")), ""]
    return "\n".join(lines)


def part_records(paths, out: str | Path | None = None) -> dict[int, Path]:
    """Seed -> folder, for the records of seed parts: a part's own folder (``seed-K``) or a merged records folder (every
    seed it holds). With the screen folder ``out``, a seed is read from the folder of the part the screen ran it on
    (its initial model's encoder is the one the screen's fits were made on): a seed that several hold is read from
    that one, and records of another part only are refused; without it (or before the screen fitted that seed), from
    the first folder that holds it."""
    held: dict[int, list[Path]] = {}
    for p in map(Path, paths):
        meta = read_json(p / "experiment.json", hint="give a seed part's folder or a merged records folder")
        part = (meta.get("config") or {}).get("part")
        if isinstance(part, str) and part.startswith("seed-"):
            ks = [int(part[5:])]
        elif part == "merged":
            stages = read_json(p / "stages.json", hint="give a seed part's folder or a merged records folder")
            ks = sorted({int(v["seed_index"]) for v in stages.values() if isinstance(v, dict) and v.get("kind") == "eval"
                         and isinstance(v.get("seed_index"), int)})
        else:
            raise InputError(f"{p} holds no seed part (part {part!r}); give a seed part's folder or a merged records folder")
        for k in ks:
            held.setdefault(k, []).append(p)
    screened = _screened_encoders(Path(out)) if out is not None else {}
    found: dict[int, Path] = {}
    for k, folders in held.items():
        want = screened.get(k)
        if want is None:
            found[k] = folders[0]
            continue
        match = [p for p in folders if _initial_encoder(p, k) == want]
        if not match:
            raise InputError(f"the records given for seed {k} ({', '.join(map(str, folders))}) are of another part than the "
                             f"screen ran seed {k} on (its encoder {want}); give that part's folder or its records")
        found[k] = match[0]
    return found


def _initial_encoder(folder: Path, k: int) -> str | None:
    rec = read_json(folder / "stages.json", hint="give a seed part's folder or a merged records folder").get(f"initial_s{k}")
    return rec.get("encoder") if isinstance(rec, dict) else None


def _screened_encoders(out: Path) -> dict[int, str]:
    """Seed -> the encoder the screen's fresh fits of that seed were made on (the part's initial model's)."""
    stages = read_json(out / "stages.json") if (out / "stages.json").is_file() else {}
    found: dict[int, str] = {}
    for key, rec in stages.items():
        if isinstance(rec, dict) and key.startswith("s") and key.endswith("/fresh") and rec.get("encoder"):
            found.setdefault(int(key.split("/")[0][1:]), rec["encoder"])
    return found


def write_summary(out: str | Path, parts: dict[int, Path] | None = None) -> dict:
    out = Path(out)
    res = summarise(out, parts)
    write_text_atomic(out / "summary.json", json.dumps(res, indent=1, default=str))
    write_text_atomic(out / "summary.md", _markdown(res))
    return res
