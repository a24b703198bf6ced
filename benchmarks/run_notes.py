"""Write each checked-in run folder's ``NOTES.md``: how its records were made (the experiment or screen, each part's
commit, code, machine, stages and wall time, the stage times by kind), generated from its ``experiment.json`` or
``screen.json`` and ``stages.json``, between markers. What no record says (a part run beside another, one made
again on another machine) is written by hand outside the markers and kept when the notes are made again.

    python benchmarks/run_notes.py [FOLDER ...]        (default: every run folder under benchmarks/results)
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
BEGIN = "<!-- notes:begin (benchmarks/run_notes.py writes what is between these markers; the rest is kept) -->"
END = "<!-- notes:end -->"


def _cpu(m: dict) -> str:
    cpu = m.get("cpu") or {}
    fam = cpu.get("family_model", "")
    return f"{cpu.get('model', '?')}" + (f" family {fam.split('/')[0]} model {fam.split('/')[1]}" if "/" in fam else "") + \
        f", {m.get('logical_cpus', '?')} cores, {m.get('blas', '?')}, torch kernels {m.get('torch_cpu_capability', '?')}, " \
        f"{m.get('torch_threads', '?')} threads" + (f", GPU {m['gpu']}" if m.get("gpu") else ", no GPU")


def _min(s: float) -> str:
    return f"{s / 60:.1f}"


def _settings(cfg: dict) -> str:
    keep = ("scale", "recipe", "seeds", "encoders", "initial_sets", "objects_dir", "train_objects_dir", "poses", "test_objects",
            "robot")
    return ", ".join(f"{k} `{cfg[k]}`" for k in keep if cfg.get(k) is not None)


def _command(cfg: dict) -> str:
    flags = [f"--scale {cfg['scale']}", f"--recipe {cfg['recipe']}"]
    if cfg.get("encoders") == "per-seed":
        flags.append("--encoders per-seed")
    if cfg.get("initial_sets"):
        flags.append(f"--initial-sets {cfg['initial_sets']}")
    if cfg.get("objects_dir"):
        flags.append("--objects-dir DIR")
    if cfg.get("robot"):
        flags.append(f"--robot {cfg['robot']} --robots-dir ROBOTS")
    return "activegrasp experiment " + " ".join(flags) + " --workers 2 --part PART --out runs/FOLDER"


def _stage_times(stages: dict) -> list[str]:
    """Wall time by part and stage kind, in minutes (stages another part made, reused, not counted)."""
    by: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for rec in stages.values():
        if isinstance(rec, dict) and rec.get("wall_time_s") is not None and "reused_from" not in rec and rec.get("kind"):
            by[rec.get("part", "-")][rec["kind"]] += float(rec["wall_time_s"])
    if not by:
        return []
    kinds = sorted({k for v in by.values() for k in v})
    rows = ["| part | " + " | ".join(kinds) + " | all |", "|---|" + "---|" * (len(kinds) + 1)]
    for part in sorted(by):
        v = by[part]
        rows.append(f"| {part} | " + " | ".join(_min(v[k]) if k in v else "-" for k in kinds) + f" | {_min(sum(v.values()))} |")
    return ["Stage wall time by kind, minutes (a stage reused from another part is counted where it ran):", "", *rows, ""]


def experiment_notes(folder: Path) -> list[str]:
    meta = json.loads((folder / "experiment.json").read_text())
    stages = json.loads((folder / "stages.json").read_text()) if (folder / "stages.json").is_file() else {}
    cfg = meta["config"]
    machines = meta.get("machines") or (stages.get("machines") or {}).get("machines") or {}
    out = [f"Experiment: {_settings(cfg)}.", "", "Each part was made with", "", "```bash", _command(cfg), "```", ""]
    if cfg.get("objects_dir"):
        out += [f"DIR: the objects folder `{cfg['objects_dir']}` (its name and content digest).", ""]
    if cfg.get("robot"):
        out += ["ROBOTS: the folder of the robot's model files (Menagerie's layout), the models "
                + ", ".join(f"`{m}`" for m in cfg.get("robot_models") or []) + " (their names and content digests).", ""]
    parts = meta.get("parts") or [{"part": cfg.get("part") or "all", "provenance": meta.get("provenance"),
                                   "machines": sorted(machines)}]
    out += ["| part | folder it ran in | commit | src tree | machine | stages | wall time [min] | heuristic successes |",
            "|---|---|---|---|---|---|---|---|"]
    for p in parts:
        prov = p.get("provenance") or {}
        ms = "; ".join(_cpu(machines[k]) for k in p.get("machines", []) if k in machines) or "-"
        hs = p.get("heuristic_successes")
        out.append(f"| {p.get('part')} | {p.get('folder', '-')} | `{(prov.get('git_commit') or '?')[:7]}`"
                   f"{' (dirty)' if prov.get('git_dirty') else ''} | `{(prov.get('src_tree') or '?')[:7]}` | {ms} | "
                   f"{p.get('stages', '-')} | {_min(p['wall_time_s']) if p.get('wall_time_s') else '-'} | "
                   f"{sum(hs) if hs else '-'} |")
    out.append("")
    if cfg.get("part") == "merged":
        out += [f"Merged with `activegrasp report --merge PART ... --out {folder.name}` (the merge takes parts of one src tree; "
                "it records each part's folder by name).", ""]
    if meta.get("differ_by_machine"):
        out += [f"Stages that came out differently on the parts' machines: {', '.join(meta['differ_by_machine'])}.", ""]
    return out + _stage_times(stages)


def screen_notes(folder: Path) -> list[str]:
    meta = json.loads((folder / "screen.json").read_text())
    stages = json.loads((folder / "stages.json").read_text())
    prov = meta.get("provenance") or {}
    machines = meta.get("machines") or {}
    out = [f"Screen of the experiment {_settings(meta['experiment'])}; first run from commit "
           f"`{(prov.get('git_commit') or '?')[:7]}` (src tree `{(prov.get('src_tree') or '?')[:7]}`).", "",
           "Seed parts (the folders the screen read): " + ", ".join(f"seed {k}: {v}" for k, v in (meta.get("parts") or {}).items())
           + ".", "", "| seed / variant | stages | wall time [min] | code (src tree) | machine |", "|---|---|---|---|---|"]
    by: dict[str, list[dict]] = defaultdict(list)
    for name, rec in stages.items():
        if isinstance(rec, dict):
            by["/".join(name.split("/")[:2])].append(rec)
    for key in sorted(by, key=lambda k: (k.split("/")[0], k)):
        recs = by[key]
        trees = sorted({(r.get("code") or {}).get("src_tree", "?")[:7] for r in recs})
        ms = sorted({r.get("machine") for r in recs if r.get("machine")})
        out.append(f"| {key} | {len(recs)} | {_min(sum(float(r.get('wall_time_s') or 0) for r in recs))} | "
                   f"{', '.join(f'`{t}`' for t in trees)} | {'; '.join(_cpu(machines[m]) for m in ms if m in machines) or '-'} |")
    return [*out, ""]


def compare_notes(folder: Path) -> list[str]:
    c = json.loads((folder / "compare.json").read_text())
    a, b = c["a"], c["b"]
    return [f"A comparison of two experiments on the same scenes: A `{a['folder']}` (recipe `{a['recipe']}`, seeds "
            f"{', '.join(map(str, a['seeds']))}) and B `{b['folder']}` (recipe `{b['recipe']}`), {c['n_scenes_checked']} "
            "scenes checked to be the same in both, made with", "", "```bash",
            f"activegrasp report --compare A B --out {folder.name}", "```", ""]


def render(folder: Path) -> str:
    """The folder's NOTES.md as it should be: its generated block made anew, the text around it kept."""
    notes = folder / "NOTES.md"
    old = notes.read_text() if notes.is_file() else f"# {folder.relative_to(RESULTS)}: how these records were made\n\n{BEGIN}\n{END}\n"
    if BEGIN not in old or END not in old:
        raise SystemExit(f"{notes} has no {BEGIN} ... {END} block")
    head, rest = old.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    body = (experiment_notes(folder) if (folder / "experiment.json").is_file() else
            screen_notes(folder) if (folder / "screen.json").is_file() else compare_notes(folder))
    return head + BEGIN + "\n" + "\n".join(body).rstrip() + "\n" + END + tail


def write_notes(folder: Path) -> Path:
    notes = folder / "NOTES.md"
    notes.write_text(render(folder))
    return notes


def run_folders() -> list[Path]:
    marks = sorted({*RESULTS.rglob("experiment.json"), *RESULTS.rglob("screen.json"), *RESULTS.rglob("compare.json")})
    return [m.parent for m in marks]


def main(argv: list[str]) -> int:
    import argparse

    ap = argparse.ArgumentParser(description="write the NOTES.md of checked-in run folders")
    ap.add_argument("folders", nargs="*", help="run folders under benchmarks/results (default: every one)")
    folders = [Path(a).resolve() for a in ap.parse_args(argv).folders] or run_folders()
    bad = [f for f in folders if not f.is_relative_to(RESULTS) or not any(
        (f / n).is_file() for n in ("experiment.json", "screen.json", "compare.json"))]
    if bad:
        print(f"run_notes: {bad[0]} is not a run folder under {RESULTS} (one holding experiment.json, screen.json or "
              "compare.json)", file=sys.stderr)
        return 2
    for f in folders:
        print(write_notes(f))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
