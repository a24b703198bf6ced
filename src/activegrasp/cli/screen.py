"""``activegrasp screen``: changes of the recipe, one at a time, over the seed parts of one experiment
(:mod:`activegrasp.experiment.screen`), resumable; the table in the folder's summary.md and summary.json."""

from __future__ import annotations

from activegrasp.cli import _args
from activegrasp.experiment.screen_variants import VARIANTS

HELP = "screen changes of the recipe, one at a time, over an experiment's seed parts (active runs, fresh fits, evaluations)"


def add_arguments(p) -> None:
    p.add_argument("parts", nargs="+", metavar="PART", help="the folders of finished seed parts of one experiment (experiment --part seed-K)")
    p.add_argument("--out", required=True, help="the screen folder (created; an existing one of the same experiment is resumed)")
    p.add_argument("--variants", default=None, metavar="V,V,...",
                   help=f"which variants (default: every one that changes the parts' recipe; `default`, the recipe as it is, "
                        f"always): {', '.join(VARIANTS)}")
    p.add_argument("--seeds", default=None, metavar="K,K,...", help="which of the parts' seeds, in this order (default: every part's)")
    p.add_argument("--summary-only", action="store_true",
                   help="write summary.md and summary.json from what the folder holds now, reading each seed's part records "
                        "from PART (a part's folder or a merged records folder, e.g. a checked-in one); run nothing")
    p.add_argument("--objects-dir", action="append", default=[], metavar="DIR",
                   help="an objects folder the parts name (they record it by name and content digest, not by path); repeatable")
    p.add_argument("--cache-dir", default=None, help="where convex decompositions are cached")
    _args.device(p)
    _args.common(p, with_seed=False, workers=True)


def _seeds(text: str | None) -> tuple[int, ...] | None:
    from activegrasp.errors import InputError

    if text is None:
        return None
    items = [s.strip() for s in text.split(",")]
    if not all(s.isdigit() and str(int(s)) == s for s in items) or len(set(items)) != len(items):
        raise InputError(f"--seeds {text!r}: give distinct seed numbers separated by commas (0,1,2)")
    return tuple(int(s) for s in items)


def run(args) -> dict:
    from pathlib import Path

    from activegrasp.errors import InputError
    from activegrasp.experiment.screen import run_screen, variant_names
    from activegrasp.experiment.screen_summary import write_summary
    from activegrasp.runtime import Runtime

    variants, seeds = variant_names(args.variants), _seeds(args.seeds)
    if args.summary_only:
        if not (Path(args.out) / "screen.json").is_file():
            raise InputError(f"--out {args.out} is not a screen folder (no screen.json); run the screen first")
        from activegrasp.experiment.screen_summary import part_records

        return {"out": args.out, "summary": write_summary(args.out, part_records(args.parts, args.out))}
    runtime = Runtime(args.workers, _args.backend(args), args.device, args.cache_dir, args.quiet)
    return {"out": args.out, "summary": run_screen(args.parts, args.out, variants, seeds, runtime=runtime,
                                                         objects_dirs=tuple(args.objects_dir))}


def human(r: dict) -> str:
    ran = {k: v["seeds"] for k, v in r["summary"]["variants"].items() if v.get("seeds")}
    return f"screen in {r['out']}: summary.md and summary.json; " + ", ".join(f"{k} (seeds {','.join(map(str, s))})" for k, s in ran.items())
