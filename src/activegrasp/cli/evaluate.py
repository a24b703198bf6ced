"""``activegrasp evaluate``: success rates of a model or the heuristic, the same scenes for all."""

from __future__ import annotations

from pathlib import Path

from activegrasp.cli import _args

HELP = "success rates of a model or the heuristic on an object set, same scenes for all"


def add_arguments(p) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--model", default=None, help="model file (.pt)")
    g.add_argument("--planner", default=None, choices=["heuristic"], help="evaluate the heuristic planner instead")
    p.add_argument("--objects", default="test", help="test, novel, train, dir, all or a comma-separated list (default test)")
    p.add_argument("--poses-per-object", type=_args.count(10_000), default=5)
    p.add_argument("--out", default=None, help="write the full results (every scene) to this JSON file")
    _args.objects_dir(p)
    _args.robot(p)
    p.add_argument("--plan-space", default="joints", choices=["joints", "palm"],
                   help="with --robot: plan a model's grasps in the arm's joints (the paper's, default) or in the palm's "
                        "pose, each plan then checked by the arm's IK")
    p.add_argument("--extra-tests", default=None, type=_args.extra_tests,
                   help="second labels of every executed grasp beside our lift test: a comma-separated list of "
                        "six_direction (DexGraspBench's pushes), shake, or none (default: both)")
    _args.map_options(p)
    _args.device(p)
    _args.common(p, workers=True)


def run(args) -> dict:
    from activegrasp.evaluation.evaluate import EvalConfig, evaluate

    config = EvalConfig(objects=_args.selected_objects(args), poses_per_object=args.poses_per_object,
                        planner="model" if args.model else "heuristic",
                        model_path=str(Path(args.model).resolve()) if args.model else None, seed=args.seed,
                        objects_dir=str(Path(args.objects_dir).resolve()) if args.objects_dir else None,
                        map=_args.map_config(args, args.model), **_args.robot_settings(args), plan_space=args.plan_space,
                        extra_tests=args.extra_tests)
    r = evaluate(config, args.out, workers=args.workers, quiet=args.quiet, cache_dir=args.cache_dir,
                 backend=_args.backend(args), device=args.device)
    return {**r, "planner_from": args.planner_from}


def human(r: dict) -> str:
    def fmt(b):
        if not b["n"]:
            return "   -   "
        return f"{b['success_rate']:6.1%} [{b['ci95'][0]:.0%}, {b['ci95'][1]:.0%}] ({b['successes']}/{b['n']})"

    lines = [f"{'object':24s} {'success':>24s}   {'side':>24s}   {'overhead':>24s}  plan fails"]
    for name, b in [*r["objects"].items(), ("ALL", r["overall"])]:
        lines.append(f"{name:24s} {fmt(b):>24s}   {fmt(b['side']):>24s}   {fmt(b['overhead']):>24s}  {b['planning_failures']}")
    o = r["overall"]
    for t, what in (("six_direction", "the six-direction test (DexGraspBench's pushes)"), ("shake", "the shake test")):
        if f"success_{t}" in o:
            b = o[f"success_{t}"]
            lines.append(f"under {what}: {b['success_rate']:.1%} [{b['ci95_objects'][0]:.0%}, {b['ci95_objects'][1]:.0%}] "
                         f"({b['successes']}/{b['n']}; our lift test {o['successes']})")
    if o["n"]:
        deff = "-" if o["design_effect"] is None else f"{o['design_effect']:.1f}"
        lines.append(f"over objects: {o['success_rate']:.1%} [{o['ci95_objects'][0]:.0%}, {o['ci95_objects'][1]:.0%}] "
                     f"(resampling {o['n_objects']} objects); design effect {deff}, "
                     f"{o['effective_n']:.0f} effective of {o['n']} attempts")
    if r["config"].get("planner") == "model":
        lines.append(_args.planner_line(r["planner_from"]))
    t = r["plan_time_s"]
    lines.append(f"planning time per grasp: median {t['p50']:.3f} s, 90th percentile {t['p90']:.3f} s")
    if r["overall"]["mean_predicted_success"] is not None:
        lines.append(f"mean predicted success {r['overall']['mean_predicted_success']:.3f} vs observed "
                     f"{r['overall']['observed_success_executed']:.3f} (executed grasps)")
    if r.get("thumb_j0"):
        t = r["thumb_j0"]
        lines.append(f"thumb j0 of the executed grasps: {t['min']:.3f}-{t['max']:.3f} rad, std {t['std']:.3f}, "
                     f"{t['n_distinct']} distinct values")
    return "\n".join(lines)
