"""``activegrasp experiment``: the paper's experiment in simulation, end to end, cached and resumable."""

from __future__ import annotations

from pathlib import Path

from activegrasp.cli import _args

HELP = "the paper's experiment: heuristic data, initial / passive / active models, evaluation, entropy, report"


def add_arguments(p) -> None:
    p.add_argument("--scale", default="small", choices=["tiny", "small", "paper"], help="sizes of every stage (default small)")
    p.add_argument("--out", required=True, help="experiment folder (created; an existing one of the same settings is resumed)")
    p.add_argument("--seeds", type=_args.count(10), default=1, help="independent seeds of the learning stages (default 1)")
    p.add_argument("--objects-dir", default=None, help="mesh objects holding the paper's 8 test objects (e.g. the YCB meshes): a second test set")
    p.add_argument("--cache-dir", default=None, help="where convex decompositions are cached")
    _args.device(p)
    _args.common(p, workers=True)


def run(args) -> dict:
    from activegrasp.experiment import ExperimentConfig, run_experiment

    config = ExperimentConfig(scale=args.scale, seed=args.seed, seeds=args.seeds,
                              objects_dir=str(Path(args.objects_dir).resolve()) if args.objects_dir else None)
    return run_experiment(config, args.out, workers=args.workers, quiet=args.quiet, cache_dir=args.cache_dir,
                          backend=_args.backend(args), device=args.device)


def human(r: dict) -> str:
    lines = [f"experiment in {r['out']}: report {r['report']['report_html']} ({r['report']['report_md']})"]
    for k, v in r["stages"].items():
        if k.startswith("eval_"):
            lines.append(f"  {k[5:]:32s} {100 * v['success_rate']:5.1f} % [{100 * v['ci95'][0]:.0f}, {100 * v['ci95'][1]:.0f}] "
                         f"({v['successes']}/{v['n']})")
    return "\n".join(lines)
