"""``activegrasp experiment``: the paper's experiment in simulation, end to end, cached and resumable."""

from __future__ import annotations

from pathlib import Path

from activegrasp.cli import _args

HELP = "the paper's experiment: heuristic data, initial / passive / active / control models, evaluation, entropy, report"


def add_arguments(p) -> None:
    # the experiment's recipes are the active learner's, by name
    from activegrasp.active.recipes import DEFAULT, RECIPES, recipes_help

    p.add_argument("--scale", default="small", choices=["tiny", "small", "paper"], help="sizes of every stage (default small)")
    p.add_argument("--out", required=True, help="experiment folder (created; an existing one of the same settings is resumed)")
    p.add_argument("--seeds", type=_args.count(10), default=None,
                   help="independent seeds of the learning stages (default: 5 at paper scale, else 1)")
    p.add_argument("--objects-dir", default=None,
                   help="mesh objects (e.g. the YCB meshes): a third test set of every object in the folder")
    p.add_argument("--test-objects", default=None, help="with --objects-dir: a comma-separated subset of its objects as that test set")
    p.add_argument("--train-objects-dir", default=None,
                   help="mesh objects (your own scans) to train on instead of the built-in catalogue of 216")
    p.add_argument("--poses", type=_args.count(1000), default=None,
                   help="poses per object of every test set (default: the scale's; paper 25 for the paper's 8, 5 for the others)")
    p.add_argument("--recipe", default=DEFAULT, choices=list(RECIPES),
                   help="how the models are made and planned with and how the active learner learns: " + recipes_help())
    p.add_argument("--initial-sets", type=_args.count(100), default=None,
                   help="heuristic sets the initial model (and the shared encoder) trains on (default: the scale's, paper 5 of "
                        "10; 1 is the low-data setting: 924 grasps at paper scale, where queries have room to show)")
    p.add_argument("--part", default=None,
                   help="run one part of the experiment into --out: seed-K (the heuristic data and evaluation, seed K's models, "
                        "active run, control, evaluations, label efficiency), ablations or variance; merge the parts with "
                        "activegrasp report --merge (default: every part, in one folder)")
    p.add_argument("--parts", default=None, metavar="P,P,...",
                   help="several parts (seed-0,seed-1,...) into --out/<part>, merged into --out/merged: one after another "
                        "(the later ones reusing the first's shared stages), or side by side as Ray tasks with --backend ray "
                        "(--out on a file system every node sees)")
    p.add_argument("--encoders", default="shared", choices=["shared", "per-seed"],
                   help="shared (default): every learning seed's heads on seed 0's frozen encoder; per-seed: each seed's "
                        "initial model pre-trains an encoder of its own (the seed spread then holds the encoder's)")
    p.add_argument("--reuse", default=None, metavar="DIR",
                   help="an earlier part's folder of the same experiment and code: its heuristic data, heuristic evaluations "
                        "and (encoders shared) seed-0 initial model are copied from there instead of rebuilt")
    p.add_argument("--cache-dir", default=None, help="where convex decompositions are cached")
    _args.robot(p)
    _args.device(p)
    _args.common(p, workers=True)


def run(args) -> dict:
    from activegrasp.errors import InputError
    from activegrasp.experiment import ExperimentConfig, run_experiment
    from activegrasp.runtime import Runtime

    test_objects = None
    if args.test_objects is not None:
        names = [s.strip() for s in args.test_objects.split(",")]
        if not all(names) or len(set(names)) != len(names):
            raise InputError(f"--test-objects {args.test_objects!r}: give distinct names separated by single commas")
        test_objects = tuple(names)
    config = ExperimentConfig(scale=args.scale, seed=args.seed, seeds=args.seeds,
                              objects_dir=str(Path(args.objects_dir).resolve()) if args.objects_dir else None,
                              test_objects=test_objects, poses=args.poses, recipe=args.recipe, part=args.part, initial_sets=args.initial_sets,
                              encoders=args.encoders, train_objects_dir=str(Path(args.train_objects_dir).resolve()) if args.train_objects_dir else None,
                              **_args.robot_settings(args))
    if args.parts is not None:
        from activegrasp.experiment.parts import run_parts

        if args.part is not None or args.reuse is not None:
            raise InputError("--parts runs several parts (and reuses what they share): give it without --part and --reuse")
        r = run_parts(config, [s.strip() for s in args.parts.split(",")], args.out, args.workers, _args.backend(args), args.device,
                      args.cache_dir, args.quiet)
        return {"out": r["out"], "stages": {}, "report": r["report"], "parts": r["parts"], "merged": r["merged"]}
    runtime = Runtime(args.workers, _args.backend(args), args.device, args.cache_dir, args.quiet)
    return run_experiment(config, args.out, runtime=runtime, reuse=args.reuse)


def human(r: dict) -> str:
    lines = [f"experiment in {r['out']}: report {r['report']['report_html']} ({r['report']['report_md']})"]
    for k, v in r["stages"].items():
        if v.get("kind") == "eval":
            lo, hi = v["ci95_objects"]
            lines.append(f"  {k[5:]:32s} {100 * v['success_rate']:5.1f} % [{100 * lo:.0f}, {100 * hi:.0f}] over "
                         f"{v['n_objects']} objects ({v['successes']}/{v['n']}, {v['effective_n']:.0f} effective)")
    return "\n".join(lines)
