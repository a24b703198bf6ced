"""``activegrasp objects``: list the objects (built-in train/test sets and --objects-dir)."""

from __future__ import annotations

from activegrasp.cli import _args

HELP = "list the objects (built-in train/test sets and --objects-dir)"


def add_arguments(p) -> None:
    p.add_argument("--set", default="all", choices=["all", "train", "test", "novel", "dir"], help="which set (default all)")
    _args.objects_dir(p)
    _args.common(p, with_seed=False)


def run(args) -> dict:
    from activegrasp.sim.catalogue import ObjectRegistry

    reg = ObjectRegistry.default(args.objects_dir, cache_dir=args.cache_dir)
    objs = [o for o in reg if args.set == "all" or o.set == args.set]
    return {"objects": [o.summary() for o in objs], "n_objects": len(objs)}


def human(r: dict) -> str:
    lines = [f"{'name':24s} {'set':5s} {'category':9s} {'extents [cm]':>20s} {'mass [kg]':>9s}"]
    for o in r["objects"]:
        ext = " x ".join(f"{e * 100:.1f}" for e in o["extents_m"])
        lines.append(f"{o['name']:24s} {o['set']:5s} {o['category']:9s} {ext:>20s} {o['mass_kg']:9.3f}")
    return "\n".join(lines)
