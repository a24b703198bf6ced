"""Two experiments on the same scenes, model by model (``activegrasp report --compare A B --out DIR``): A - B for
each method both folders evaluated (heuristic, initial, passive, active, control, and the label-efficiency
checkpoints at each number of extra labels), per test set and pooled over every test set, paired per scene on the
seeds both hold, with the interval over objects x seeds and the sign-flip test over objects
(:func:`activegrasp.metrics.paired_difference`). The recipes differ; the scenes must not: every scene both folders
evaluated must have the same scene seed, or nothing is compared. Writes ``compare.json`` and ``compare.md``."""

from __future__ import annotations

import json
import os
from pathlib import Path

from activegrasp.errors import InputError
from activegrasp.experiment.layout import Layout, records
from activegrasp.experiment.reading import read_json
from activegrasp.metrics import cluster_rate, paired_difference
from activegrasp.outputs import check_output, write_text_atomic

FILES = ("compare.json", "compare.md")
MD_HEAD = "# activegrasp comparison of two experiments"
METHOD_ORDER = ("heuristic", "initial", "passive", "active", "control")


def _is_ours(p: Path) -> bool:
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError):
        return False
    if p.suffix == ".md":
        return text.startswith(MD_HEAD)
    try:
        d = json.loads(text)
    except ValueError:
        return False
    return isinstance(d, dict) and d.get("kind") == "comparison"


class _Run:
    """One experiment folder's evaluations: model name -> test set -> {(seed, set/object, pose): success}, and the
    scene seed of every (set, object, pose)."""

    def __init__(self, folder: str | Path) -> None:
        self.root = Path(folder)
        if not (self.root / "experiment.json").is_file():
            raise InputError(f"{self.root} is not an experiment folder (no experiment.json); --compare takes two")
        self.L = Layout(self.root)
        meta = read_json(self.L.meta)
        self.config = meta.get("config", {})
        stages = read_json(self.L.stages, hint=f"{self.root} has no finished evaluations to compare")
        self.models: dict[str, dict[str, dict]] = {}
        self.scene_seeds: dict[tuple, int] = {}
        for rec in records(stages, "eval"):
            k = rec.get("seed_index")
            self._add(rec["method"], rec["test_set"], self.L.eval_file(rec["test_set"], rec["method"], k), k)
        for rec in records(stages, "label"):
            name = f"{rec['method']} at {int(rec['extra_grasps'])} labels"
            k = rec["seed_index"]
            self._add(name, rec["test_set"], self.L.label_file(rec["method"], k, int(rec["extra_grasps"]), rec["test_set"]), k)

    def _add(self, name: str, test_set: str, path: Path, k) -> None:
        r = read_json(path, hint=f"rerun activegrasp experiment on {self.root} to redo it")
        got = self.models.setdefault(name, {}).setdefault(test_set, {})
        for s in r.get("scenes", []):
            key = (test_set, s["object"], int(s["pose"]))
            got[(k, f"{test_set}/{s['object']}", int(s["pose"]))] = bool(s["success"])
            if s.get("scene_seed") is not None:
                seed = self.scene_seeds.setdefault(key, int(s["scene_seed"]))
                if seed != int(s["scene_seed"]):
                    raise InputError(f"{path} was evaluated on other scenes than the rest of {self.root} ({test_set} "
                                     f"{s['object']} pose {s['pose']}: scene seed {s['scene_seed']} vs {seed}); "
                                     f"rerun activegrasp experiment on {self.root} to redo it")

    def summary(self) -> dict:
        seeds = sorted({key[0] for sets in self.models.values() for sc in sets.values() for key in sc if key[0] is not None})
        return {"folder": str(self.root), "recipe": self.config.get("recipe"), "scale": self.config.get("scale"),
                "seeds": seeds, "robot": self.config.get("robot")}


def _order(name: str) -> tuple:
    base, _, rest = name.partition(" at ")
    n = int(rest.split()[0]) if rest else -1
    return (METHOD_ORDER.index(base) if base in METHOD_ORDER else len(METHOD_ORDER), base, n)


def _same_scenes(a: _Run, b: _Run) -> int:
    shared = sorted(set(a.scene_seeds) & set(b.scene_seeds))
    if not shared:
        raise InputError(f"{a.root} and {b.root} evaluated no scene in common; --compare pairs the same scenes "
                         "(the same experiment seed, test objects and poses)")
    for key in shared:
        if a.scene_seeds[key] != b.scene_seeds[key]:
            raise InputError(f"{a.root} and {b.root} were evaluated on other scenes ({key[0]} {key[1]} pose {key[2]}: "
                             f"scene seed {a.scene_seeds[key]} vs {b.scene_seeds[key]}); --compare pairs the same scenes "
                             "(the same experiment seed, test objects and poses)")
    return len(shared)


def _rate(sc: dict) -> dict:
    keys = sorted(sc, key=repr)
    c = cluster_rate([sc[x] for x in keys], [x[1] for x in keys], [-1 if x[0] is None else x[0] for x in keys])
    return {"success_rate": c["success_rate"], "ci95_objects": list(c["ci95_objects"]), "n": c["n"]}


def _diff(a: dict, b: dict) -> dict | None:
    p = paired_difference(a, b)
    if not p:
        return None
    if p["wins"] == p["losses"] == 0:  # the same model in both (the heuristic) or the same outcomes
        p = {**p, "verdict": "the same outcomes on every scene", "p_value": 1.0, "survives": False}
    return {k: (list(p[k]) if k == "ci95" else p[k]) for k in ("difference", "ci95", "per_seed", "p_value", "survives", "verdict",
                                                             "wins", "losses", "n_objects", "n_seeds", "n_pairs") if k in p}


def _common_seeds(sa: dict, sb: dict) -> tuple[dict, dict]:
    """Both outcome maps cut to the learning seeds both hold (the heuristic's seed None is kept: it pairs with all)."""
    seeds = {k[0] for k in sa} & {k[0] for k in sb}
    return {k: v for k, v in sa.items() if k[0] in seeds}, {k: v for k, v in sb.items() if k[0] in seeds}


def compare(folder_a: str | Path, folder_b: str | Path) -> dict:
    """A - B for every model both experiments evaluated, on the scenes and seeds both hold."""
    a, b = _Run(folder_a), _Run(folder_b)
    if a.root.resolve() == b.root.resolve():
        raise InputError(f"--compare needs two different experiment folders (got {a.root} twice)")
    n_scenes = _same_scenes(a, b)
    rows = {}
    for name in sorted(set(a.models) & set(b.models), key=_order):
        per_set, pa, pb = {}, {}, {}
        for test_set in sorted(set(a.models[name]) & set(b.models[name])):
            sa, sb = _common_seeds(a.models[name][test_set], b.models[name][test_set])
            d = _diff(sa, sb)
            if d:
                per_set[test_set] = d
                pa.update(sa)
                pb.update(sb)
        if not per_set:
            continue
        rows[name] = {"a": _rate(pa), "b": _rate(pb), "sets": sorted(per_set), "per_set": per_set,
                      "pooled": _diff(pa, pb) if len(per_set) > 1 else per_set[next(iter(per_set))]}
    if not rows:
        raise InputError(f"{a.root} and {b.root} share no evaluated model on common seeds; nothing to compare")
    return {"kind": "comparison", "a": a.summary(), "b": b.summary(), "n_scenes_checked": n_scenes, "rows": rows}


def _pp(d: dict | None) -> str:
    if not d:
        return "-"
    ci = d.get("ci95") or [float("nan")] * 2
    return f"{100 * d['difference']:+.1f} [{100 * ci[0]:+.1f}, {100 * ci[1]:+.1f}]"


def _world(run: dict) -> str:
    return f"robot `{run['robot']}`" if run.get("robot") else "the floating hand"


def markdown(res: dict) -> str:
    a, b = res["a"], res["b"]
    sets = sorted({s for r in res["rows"].values() for s in r["sets"]})
    md = [MD_HEAD, "",
          f"A = `{a['folder']}` (recipe `{a['recipe']}`, {_world(a)}, seeds {a['seeds']}); B = `{b['folder']}` (recipe "
          f"`{b['recipe']}`, {_world(b)}, seeds {b['seeds']}). The same scenes ({res['n_scenes_checked']} scene seeds checked equal); each row on the seeds "
          "both hold. A − B in points, paired per scene, [95 % interval over objects x seeds], the sign-flip test over "
          "objects; survives = interval excludes 0 and p < 0.05.", "",
          "| model | A | B | A − B pooled | p | verdict | seeds | " + " | ".join(f"A − B {s}" for s in sets) + " |",
          "|---|---|---|---|---|---|---|" + "---|" * len(sets)]
    for name, r in res["rows"].items():
        p = r["pooled"]
        md.append(f"| {name} | {100 * r['a']['success_rate']:.1f} % | {100 * r['b']['success_rate']:.1f} % | {_pp(p)} | "
                  f"{p['p_value']:.3g} | {p['verdict']} | {p.get('n_seeds', '-')} | "
                  + " | ".join(_pp(r["per_set"].get(s)) for s in sets) + " |")
    return "\n".join(md) + "\n"


def write_comparison(folder_a: str | Path, folder_b: str | Path, out: str | Path) -> dict:
    """Compare and write ``compare.json`` and ``compare.md`` in ``out`` (new, or an earlier comparison's folder)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file; give a folder")
    for name in FILES:
        check_output(out / name, "--out", "a comparison", _is_ours)
    res = compare(folder_a, folder_b)
    for side, folder in (("a", folder_a), ("b", folder_b)):  # named from the comparison's folder: the record travels
        res[side]["folder"] = os.path.relpath(Path(folder).resolve(), out.resolve()).replace(os.sep, "/")
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "compare.json", json.dumps(res, indent=1, sort_keys=True))
    write_text_atomic(out / "compare.md", markdown(res))
    return {**res, "compare_json": str(out / "compare.json"), "compare_md": str(out / "compare.md")}
