"""``activegrasp report``: write report.md and report.html for an experiment folder, merge the parts of
one experiment (``experiment --part``) into one records folder and report them together, or compare two
experiments on the same scenes (``--compare A B``)."""

from __future__ import annotations

from activegrasp.cli import _args

HELP = ("write report.md and report.html (figures beside them) for an experiment folder, merge its parts (--merge), "
        "or compare two experiments on the same scenes (--compare)")


def add_arguments(p) -> None:
    p.add_argument("folder", nargs="?", default=None, help="an experiment folder (activegrasp experiment --out)")
    p.add_argument("--merge", nargs="+", default=None, metavar="PART",
                   help="experiment part folders (activegrasp experiment --part) to merge into --out: their records, not their models")
    p.add_argument("--compare", nargs=2, default=None, metavar=("A", "B"),
                   help="two experiment folders evaluated on the same scenes (e.g. two recipes): A - B for every model both "
                        "hold, per test set and pooled, paired per scene; writes compare.json and compare.md in --out")
    p.add_argument("--out", default=None, help="with --merge: the merged records folder (new, or an earlier merge of these parts); "
                                               "with --compare: the comparison's folder")
    p.add_argument("--allow-dirty", action="store_true",
                   help="with --merge: take parts run from uncommitted changes too (work in progress; the report marks them)")
    _args.common(p, with_seed=False)


def run(args) -> dict:
    from activegrasp.errors import InputError
    from activegrasp.experiment.report import write_report

    if args.compare is not None:
        if args.merge is not None or args.folder is not None or args.allow_dirty or args.out is None:
            raise InputError("--compare takes two experiment folders and --out DIR (no folder before it, no --merge)")
        from activegrasp.experiment.compare import write_comparison

        return write_comparison(*args.compare, args.out)
    if args.merge is None:
        if args.allow_dirty:
            raise InputError("--allow-dirty is for --merge")
        if args.folder is None or args.out is not None:
            raise InputError("give an experiment folder, or --merge PART ... --out DIR")
        return write_report(args.folder)
    if args.folder is not None or args.out is None:
        raise InputError("--merge takes the part folders after it and needs --out DIR (no folder before it)")
    from activegrasp.experiment.merge import merge_parts
    from activegrasp.experiment.report import check_report_outputs

    check_report_outputs(__import__("pathlib").Path(args.out))
    merged = merge_parts(args.merge, args.out, allow_dirty=args.allow_dirty)
    return {**write_report(args.out), "merged": merged}


def human(r: dict) -> str:
    if r.get("kind") == "comparison":
        lines = [f"A - B, A = {r['a']['folder']} ({r['a']['recipe']}), B = {r['b']['folder']} ({r['b']['recipe']}), pooled:"]
        for name, row in r["rows"].items():
            p = row["pooled"]
            lines.append(f"  {name}: {100 * p['difference']:+.1f} points [{100 * p['ci95'][0]:+.1f}, {100 * p['ci95'][1]:+.1f}] "
                         f"over {p['n_objects']} objects x {p.get('n_seeds', 1)} seeds, {p['verdict']}")
        return "\n".join(lines + [f"comparison: {r['compare_md']} and {r['compare_json']}"])
    head = ""
    if "merged" in r:
        m = r["merged"]
        head = (f"merged {len(m['parts'])} parts ({', '.join(p['part'] for p in m['parts'])}): {m['stages']} stages, "
                f"{m['files_copied']} record files into {m['out']}\n")
    return head + f"report: {r['report_html']} and {r['report_md']} ({len(r['figures'])} figures)"
