"""Argument types and option groups shared by the commands (argparse only, no library imports)."""

from __future__ import annotations

import argparse
import json
import math
import re


def _checked(parse, ok, problem: str, expected: str):
    """An argparse type: ``parse(text)``, then ``ok(value)`` or "<value> <problem> (expected <expected>)"."""

    def convert(text: str):
        v = parse(text)
        if not ok(v):
            raise argparse.ArgumentTypeError(f"{v} {problem} (expected {expected})")
        return v

    return convert


def integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def finite_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def count(maximum: int):
    """A positive integer of at most ``maximum``: counts are checked before any work, so a typo such
    as 1e20 scenes is refused instead of growing memory until the machine gives out."""
    return _checked(integer, lambda v: 1 <= v <= maximum, "is out of range", f"an integer from 1 to {maximum:,}")


positive_int = count(1_000_000)
nonneg_int = _checked(integer, lambda v: v >= 0, "is negative", "an integer >= 0")
seed = _checked(integer, lambda v: 0 <= v < 2**63, "is out of range", "an integer in [0, 2^63)")
positive_float = _checked(finite_float, lambda v: v > 0, "is not positive", "a positive number")
nonneg_float = _checked(finite_float, lambda v: v >= 0, "is negative", "a number >= 0")


def extra_tests(text: str) -> tuple[str, ...]:
    """``--extra-tests``: ``none`` or distinct names of :data:`activegrasp.sim.trial.EXTRA_TESTS`."""
    names = ("six_direction", "shake")  # (argparse only here: the trial module's EXTRA_TESTS, checked in a test)
    if text.strip() == "none":
        return ()
    parts = [t.strip() for t in text.split(",")]
    bad = [t for t in parts if t not in names]
    if bad or len(set(parts)) != len(parts):
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of distinct tests (expected none, or of: {', '.join(names)})")
    return tuple(parts)


def common(p: argparse.ArgumentParser, with_seed: bool = True, workers: bool = False) -> None:
    p.add_argument("--json", action="store_true", help="print the result summary as one JSON object (last line)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    if with_seed:
        p.add_argument("--seed", type=seed, default=0, help="master seed (default 0)")
    if workers:
        p.add_argument("--workers", type=count(1024), default=1, help="parallel processes (default 1)")
        p.add_argument("--backend", default="local", choices=["local", "ray"],
                       help="where the workers run: local processes or Ray actors (pip install 'activegrasp[ray]')")
        p.add_argument("--ray-address", default=None,
                       help="with --backend ray: auto or host:port joins a running cluster (default: a private one here)")


def _device_name(text: str) -> str:
    if not re.fullmatch(r"cpu|auto|cuda(:\d+)?", text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a device (expected cpu, cuda, cuda:N or auto)")
    return text


def device(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", type=_device_name, default="cpu", help="torch device for the networks: cpu, cuda, cuda:N or auto (default cpu)")


def backend(args):
    from activegrasp.pipeline.executor import Backend

    return Backend(args.backend, args.ray_address)


def objects_dir(p: argparse.ArgumentParser) -> None:
    p.add_argument("--objects-dir", default=None, help="folder of mesh objects (YCB layout or plain meshes)")
    p.add_argument("--cache-dir", default=None, help="where convex decompositions are cached (default ~/.cache/activegrasp)")


def robot(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default=None, metavar="NAME",
                   help="grasp with a robot from its model files instead of the built-in floating hand: allegro-iiwa14 "
                        "(the Allegro hand on a KUKA LBR iiwa 14, the paper's LBR4's successor; MuJoCo Menagerie's models)")
    p.add_argument("--robots-dir", default=None, metavar="DIR",
                   help="a folder of MuJoCo Menagerie's model folders (default: MENAGERIE_ROOT, else the mujoco-menagerie "
                        "package, which downloads them on first use)")


def robot_settings(args) -> dict:
    """``robot``, ``robots_dir`` (absolute) of the commands' configs."""
    from pathlib import Path

    return {"robot": args.robot, "robots_dir": str(Path(args.robots_dir).resolve()) if args.robots_dir else None}


def map_options(p: argparse.ArgumentParser) -> None:
    """The planner's options; one not given takes the model checkpoint's recorded setting (the recipe it was
    made with), else the default shown."""
    p.add_argument("--prior-weight", type=nonneg_float, default=None, help="weight of log p(q | z) in the objective (default 0.5)")
    p.add_argument("--starts", type=_checked(integer, lambda v: 0 <= v <= 4096, "is out of range", "an integer from 0 to 4,096"),
                   default=None, help="prior samples optimised together (default 16; 0 with --candidates: sample and rank only)")
    p.add_argument("--candidates", type=_checked(integer, lambda v: 0 <= v <= 65536, "is out of range", "an integer from 0 to 65,536"),
                   default=None, help="further prior samples scored by the same objective, unoptimised, and ranked with the "
                                      "optimised ones (best-of-N; default 0)")
    p.add_argument("--start-pool", type=_checked(integer, lambda v: 0 <= v <= 65536, "is out of range", "an integer from 0 to 65,536"),
                   default=None, metavar="N", help="draw N prior samples, rank them by the objective and optimise the best "
                                                  "--starts of them (default 0: the first --starts samples, as the paper)")
    p.add_argument("--pessimism", type=nonneg_float, default=None, metavar="KAPPA",
                   help="plan on an ensemble's lower confidence bound sigmoid(mean - KAPPA std) of the members' logits "
                        "(default: the model's recorded recipe, kappa 1 for an ensemble; 0: the predictive mean; no effect "
                        "on one network)")
    p.add_argument("--max-iter", type=positive_int, default=None, help="L-BFGS-B iterations (default 40)")
    p.add_argument("--position-margin", type=positive_float, default=None, help="palm box: object extents / 2 + this [m] (default 0.15)")
    p.add_argument("--max-replans", type=count(1000), default=None, help="plans tried when the preshape collides (default 5)")


MAP_OPTIONS = {"prior_weight": "prior_weight", "starts": "n_starts", "candidates": "n_candidates", "pessimism": "pessimism",
               "max_iter": "max_iter", "position_margin": "position_margin", "max_replans": "max_replans",
               "start_pool": "start_pool"}
"""option (argparse name) -> MapConfig field"""


def map_config(args, model: str | None = None):
    """The planner's settings: each option given, else the checkpoint ``model``'s recorded one, else the
    default; ``args.planner_from`` says which for each setting (option, checkpoint or default)."""
    from activegrasp.planning.config import MapConfig

    recorded = {}
    if model is not None:
        from activegrasp.models.grasp_model import read_checkpoint

        cfg = read_checkpoint(model, need_encoder=False)["config"]
        recorded = (json.loads(cfg) if isinstance(cfg, str) else cfg).get("planner") or {}
    values, source = {}, {}
    for opt, fld in MAP_OPTIONS.items():
        v = getattr(args, opt, None)
        if v is not None:
            values[fld], source[fld] = v, "option"
        elif fld in recorded:
            values[fld], source[fld] = recorded[fld], "checkpoint"
        else:
            source[fld] = "default"
    config = MapConfig(**values)
    args.planner_from = {f: {"value": getattr(config, f), "from": s} for f, s in source.items()}
    return config


def planner_line(planner_from: dict) -> str:
    """One line of the planner settings used and where each came from."""
    return "planner: " + ", ".join(f"{f} {v['value']:g} ({v['from']})" for f, v in planner_from.items())


def selected_objects(args) -> tuple[str, ...]:
    """The names that ``--objects`` selects (with ``--objects-dir``)."""
    from activegrasp.sim.catalogue import ObjectRegistry

    reg = ObjectRegistry.default(args.objects_dir, cache_dir=args.cache_dir)
    return tuple(o.name for o in reg.select(args.objects))


def jsonable(x):
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def dumps(result: dict) -> str:
    return json.dumps(result, default=jsonable)
