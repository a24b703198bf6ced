"""``activegrasp collect``: grasp trials with a planner into an HDF5 dataset (resumable)."""

from __future__ import annotations

from pathlib import Path

from activegrasp.cli import _args
from activegrasp.cli.info import human  # noqa: F401  (the same summary, plus this run's figures)
from activegrasp.errors import ParameterError

HELP = "collect grasp trials with a planner into an HDF5 dataset (resumable)"


def add_arguments(p) -> None:
    p.add_argument("--objects", default="train", help="train, test, novel, dir, all or a comma-separated list of names")
    p.add_argument("--scenes-per-object", type=_args.count(100_000), default=2)
    p.add_argument("--grasps-per-scene", type=_args.count(1000), default=3)
    p.add_argument("--planner", default="heuristic", help="grasp planner (heuristic)")
    p.add_argument("--out", required=True, help="dataset file (.h5); an existing one is resumed, never overwritten")
    _args.objects_dir(p)
    _args.robot(p)
    p.add_argument("--unreachable", default=None, choices=["keep", "redraw"],
                   help="with --robot: draw another heuristic grasp in place of one the arm cannot execute (default), or "
                        "keep it as a failure")
    _args.common(p, workers=True)


def run(args) -> dict:
    from activegrasp.collect import CollectConfig, collect

    out = Path(args.out)
    if out.suffix.lower() not in (".h5", ".hdf5"):
        raise ParameterError("out", f"{out} must end in .h5 or .hdf5")
    config = CollectConfig(
        objects=_args.selected_objects(args),
        scenes_per_object=args.scenes_per_object,
        grasps_per_scene=args.grasps_per_scene,
        planner=args.planner,
        seed=args.seed,
        objects_dir=str(Path(args.objects_dir).resolve()) if args.objects_dir else None,
        **_args.robot_settings(args),
        unreachable=args.unreachable,
    )
    return collect(config, out, workers=args.workers, quiet=args.quiet, cache_dir=args.cache_dir, backend=_args.backend(args))
