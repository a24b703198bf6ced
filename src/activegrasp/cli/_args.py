"""Argument types and option groups shared by the commands (argparse only, no library imports)."""

from __future__ import annotations

import argparse
import json
import math


def positive_int(text: str) -> int:
    v = integer(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} is not positive (expected a positive integer)")
    return v


def nonneg_int(text: str) -> int:
    v = integer(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{v} is negative (expected an integer >= 0)")
    return v


def integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def seed(text: str) -> int:
    v = integer(text)
    if not 0 <= v < 2**63:
        raise argparse.ArgumentTypeError(f"{v} is out of range (expected an integer in [0, 2^63))")
    return v


def positive_float(text: str) -> float:
    v = finite_float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{v} is not positive (expected a positive number)")
    return v


def nonneg_float(text: str) -> float:
    v = finite_float(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{v} is negative (expected a number >= 0)")
    return v


def finite_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def common(p: argparse.ArgumentParser, with_seed: bool = True, workers: bool = False) -> None:
    p.add_argument("--json", action="store_true", help="print the result summary as one JSON object (last line)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    if with_seed:
        p.add_argument("--seed", type=seed, default=0, help="master seed (default 0)")
    if workers:
        p.add_argument("--workers", type=positive_int, default=1, help="parallel processes (default 1)")


def objects_dir(p: argparse.ArgumentParser) -> None:
    p.add_argument("--objects-dir", default=None, help="folder of mesh objects (YCB layout or plain meshes)")
    p.add_argument("--cache-dir", default=None, help="where convex decompositions are cached (default ~/.cache/activegrasp)")


def map_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--prior-weight", type=nonneg_float, default=0.5, help="weight of log p(q | z) in the objective (default 0.5)")
    p.add_argument("--starts", type=positive_int, default=16, help="prior samples optimised together (default 16)")
    p.add_argument("--max-iter", type=positive_int, default=40, help="L-BFGS-B iterations (default 40)")
    p.add_argument("--position-margin", type=positive_float, default=0.15, help="palm box: object extents / 2 + this [m]")
    p.add_argument("--max-replans", type=positive_int, default=5, help="plans tried when the preshape collides (default 5)")


def map_config(args):
    from activegrasp.planning.map_inference import MapConfig

    return MapConfig(prior_weight=args.prior_weight, n_starts=args.starts, max_iter=args.max_iter,
                     position_margin=args.position_margin, max_replans=args.max_replans)


def selected_objects(args) -> tuple[str, ...]:
    """The names that ``--objects`` selects (with ``--objects-dir``)."""
    from activegrasp.sim.objects import ObjectRegistry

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
