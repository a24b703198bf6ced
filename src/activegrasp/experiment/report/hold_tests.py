"""The report's section on the field's other success tests: every method's success under our lift test and, on the
same trials, under DexGraspBench's six pushes and the shake (the evaluations' second labels, sim/trial.py), pooled
over every test set, objects x seeds resampled. Only where the evaluations ran them (records of before leave it out)."""

from __future__ import annotations

from activegrasp.experiment.report.base import _ci, _pct, _Report
from activegrasp.metrics import cluster_rate
from activegrasp.sim.trial import EXTRA_TESTS

TEST_NAMES = {"success": "our lift test", "six_direction": "six pushes (DexGraspBench)", "shake": "shake"}


def _scenes(runs) -> list[tuple[int, dict]]:
    return [(-1 if k is None else k, s) for k, r in runs for s in r.get("scenes", [])]


def hold_tests_section(rep: _Report, evals: dict) -> None:
    by_method: dict[str, list] = {}
    for by_m in evals.values():
        for m, runs in by_m.items():
            by_method.setdefault(m, []).extend(_scenes(runs))
    tests = [t for t in EXTRA_TESTS if any(by_method.values()) and
             all(t in s for sc in by_method.values() for _, s in sc)]
    if not tests:
        return
    table = {}
    for m, sc in by_method.items():
        if not sc:
            continue
        objects, seeds = [s["object"] for _, s in sc], [k for k, _ in sc]
        table[m] = {t: cluster_rate([bool(s[t]) for _, s in sc], objects, seeds) for t in ("success", *tests)}
        pushed = [s for _, s in sc if s.get("push_failed")]
        table[m]["push_failed"] = {d: sum(s["push_failed"] == d for s in pushed) for d in sorted({s["push_failed"] for s in pushed})}
    rep.data["hold_tests"] = {m: {t: ({"success_rate": r["success_rate"], "ci95_objects": list(r["ci95_objects"]), "n": r["n"]}
                                      if t != "push_failed" else r) for t, r in row.items()} for m, row in table.items()}
    md = rep.md
    md += ["## Success under the field's other tests (the same trials)", "",
           "Our label is a lift test (the object 0.10 m up and touched after a 0.15 m lift and a 0.5 s hold). Every "
           "successful trial of the evaluations was also judged, from the state its hold ended in, by "
           + ("DexGraspBench's six-direction test (gravity off, the object's weight pushed along ±x, ±y, ±z in turn, "
              "1 s each: held if it moves under 10 cm)" if "six_direction" in tests else "")
           + (" and " if len(tests) == 2 else "") + ("a shake (2 cm at 2 Hz sideways for 0.5 s, then our rule)" if "shake" in tests else "")
           + "; a trial that fails ours fails those. Pooled over every test set, objects x seeds resampled. No model is "
           "trained on these labels.", "",
           "| method | " + " | ".join(TEST_NAMES[t] for t in ("success", *tests)) + " | pushes that failed first |",
           "|---|" + "---|" * (len(tests) + 2)]
    for m, row in table.items():
        fails = ", ".join(f"{d} {n}" for d, n in row["push_failed"].items()) or "-"
        md.append(f"| {m} | " + " | ".join(f"{_pct(row[t]['success_rate'])} {_ci(row[t]['ci95_objects'])}" for t in ("success", *tests))
                  + f" | {fails} |")
    md.append("")
