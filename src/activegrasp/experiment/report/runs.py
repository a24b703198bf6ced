"""How the report's runs went: the bandit's arms and the updates, the pictures, the training curves, and the
stages with their times, parts and machines."""

from __future__ import annotations

import numpy as np

from activegrasp.experiment.layout import (
    META_KINDS,
    records,
)
from activegrasp.experiment.report.base import PAPER, _load, _load_lines, _num, _pct, _Report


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
        strategy = ((_load(run / "run.json").get("run") or {}).get("config") or {}).get("strategy") if (run / "run.json").is_file() else None
        bandit = strategy in (None, "ucb")
        played = "" if bandit else f"The queries' strategy is `{strategy}`, not the bandit: the rewards are recorded, not acted on."
        title = f"Bandit statistics, {run.name} (paper Table I)" if bandit else f"Arm statistics, {run.name} (paper Table I's columns)"
        rep.md += [f"## {title}", "", *([played, ""] if played else []), *arm_table(arms), ""]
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
