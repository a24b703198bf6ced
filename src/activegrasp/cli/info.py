"""``activegrasp info``: summarise a dataset."""

from __future__ import annotations

from activegrasp.cli import _args

HELP = "summarise a dataset"


def add_arguments(p) -> None:
    p.add_argument("file")
    _args.common(p, with_seed=False)


def run(args) -> dict:
    from activegrasp.data.store import dataset_info

    return dataset_info(args.file)


def human(r: dict) -> str:
    lines = [
        f"{r['path']}: {r['n_scenes']} scenes, {r['n_grasps']} grasps, {r['n_success']} successes "
        f"({r['success_rate']:.1%}; {r['success_rate_feasible']:.1%} of feasible), {r['n_infeasible']} infeasible",
    ]
    if "scenes_this_run" in r:
        lines.append(f"this run: {r['scenes_this_run']} scenes, {r['trials_this_run']} trials in {r['wall_time_s']:.1f} s "
                     f"with {r['workers']} worker(s)" + (f", resumed after scene {r['resumed_from_scene']}" if r["resumed_from_scene"] else ""))
    for name, o in r["objects"].items():
        lines.append(f"  {name:24s} {o['n_success']:4d}/{o['n_grasps']:<4d} success  {o['n_infeasible']:4d} infeasible")
    return "\n".join(lines)
