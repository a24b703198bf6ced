"""The report's robot-world section: which planned grasps the arm can execute, per method and per object, from the
evaluations' records (each scene's plans rejected, and why). Only for an experiment run with ``--robot``."""

from __future__ import annotations

from activegrasp.experiment.report.base import _pct, _Report

REASON_KINDS = (("unreachable", "unreachable"), ("arm", "_arm_collides_"), ("hand", "_hand_collides_"))
"""What a rejected plan is counted as: out of the arm's reach, the arm touching table or object, the hand touching them."""


def _kind(reason: str) -> str:
    for kind, mark in REASON_KINDS:
        if mark in reason:
            return kind
    return "other"


def _tally(scenes: list[dict]) -> dict:
    planned = [s for s in scenes if s.get("n_attempts")]
    checked = sum(int(s["n_attempts"]) for s in planned)
    rejected = [_kind(r) for s in planned for r in s.get("rejected") or []]
    out = {"scenes": len(scenes), "checked_plans": checked,
           "first_plan_executable": sum(not s.get("rejected") for s in planned) / len(planned) if planned else None,
           "planning_failures": sum(bool(s.get("planning_failure")) for s in scenes) / len(scenes) if scenes else None}
    for kind, _ in (*REASON_KINDS, ("other", "")):
        out[f"rejected_{kind}"] = rejected.count(kind) / checked if checked else None
    return out


def reachability_section(rep: _Report, evals: dict) -> None:
    exp = rep.exp
    if not exp.get("robot"):
        return
    methods: dict[str, list[dict]] = {}
    per_object: dict[str, dict[str, list[dict]]] = {}
    for set_name, by_method in evals.items():
        for method, runs in by_method.items():
            for _, result in runs:
                for s in result.get("scenes", []):
                    methods.setdefault(method, []).append(s)
                    per_object.setdefault(f"{set_name}/{s['object']}", {}).setdefault(method, []).append(s)
    table = {m: _tally(sc) for m, sc in methods.items()}
    rep.data["reachability"] = {"by_method": table, "by_object": {o: {m: _tally(sc) for m, sc in ms.items()}
                                                                   for o, ms in per_object.items()}}
    md = rep.md
    md += [f"## The robot: which planned grasps the arm can execute ({exp['robot']})", "",
           f"Every scene of this experiment is run with the robot `{exp['robot']}` (models "
           + ", ".join(f"`{m}`" for m in exp.get("robot_models") or []) + "): a planned grasp is executed only when the arm "
           "reaches its preshape along a collision-free approach; else it is rejected with its reason and the planner "
           "tries its next plan (up to its re-plans), and a scene with none left is a planning failure. Per method, over "
           "every test set and seed: the share of scenes whose first plan the arm executes, and of all plans checked, the "
           "share rejected as out of reach, for the arm touching the table or the object, for the hand touching them.", "",
           "| method | scenes | first plan executed | plans checked | out of reach | arm collides | hand collides | planning failures |",
           "|---|---|---|---|---|---|---|---|"]
    for m, t in table.items():
        md.append(f"| {m} | {t['scenes']} | {_pct(t['first_plan_executable'])} | {t['checked_plans']} | "
                  f"{_pct(t['rejected_unreachable'])} | {_pct(t['rejected_arm'])} | {_pct(t['rejected_hand'])} | "
                  f"{_pct(t['planning_failures'])} |")
    md.append("")
    shown = [m for m in ("heuristic", "initial", "passive", "active") if m in table]
    md += ["First plan executed, per object:", "", "| object | " + " | ".join(shown) + " |", "|---|" + "---|" * len(shown)]
    for o, ms in sorted(rep.data["reachability"]["by_object"].items()):
        md.append(f"| {o} | " + " | ".join(_pct(ms[m]["first_plan_executable"]) if m in ms else "-" for m in shown) + " |")
    md.append("")
