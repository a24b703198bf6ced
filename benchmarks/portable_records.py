"""Rewrite the checked-in records so that they travel: every absolute path of the machine a record was made on
becomes a path relative to its run folder (the nearest folder above it holding ``experiment.json`` or
``screen.json``; for a benchmark's JSON, its own folder), an objects folder its name and content digest
(``ycb@sha256:...``). Numbers are never touched. Records written since the commands themselves write portable
paths need none of this; this script rewrote those made before (issue 47).

    python benchmarks/portable_records.py [--results benchmarks/results] [--objects-dir ../shared/objects/ycb] [--check]

``--check`` lists what still holds an absolute path and exits 1 if anything does.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from activegrasp.portable import absolute_paths, folder_refs, portable

# Where each run folder of the checked-in records was made (its absolute root on that machine) -> where its
# records are checked in, relative to benchmarks/results. A part's records were merged into one folder keeping
# the part's layout, so a path inside a part names the same file in the merged folder.
MADE_IN = {
    **{f"/work/runs/eu_s{k}": "decisive_default" for k in range(5)}, "/work/runs/eu_var": "decisive_default",
    **{f"/work/runs/eul_s{k}": "decisive_default_lowdata" for k in range(5)},
    **{f"/work/runs/paper_s{k}": "decisive_paper" for k in range(5)},
    "/work/runs/ens_s0": "ensemble_per_seed", "/work/runs/ens_s0_rebuilt": "ensemble_per_seed",
    "/work/runs/ens_s1": "screen/base_s1", "/work/runs/ens_s2": "screen/base_s2",
    "/work/runs/ens_seed-0": "experiment_paper_ensemble", "/work/runs/ens_seed-1": "experiment_paper_ensemble",
    "/work/runs/low0": "experiment_paper_ensemble_lowdata", "/work/runs/paper_seed-0": "experiment_paper_paper",
    "/work/runs/teach0": "experiment_paper_teach", "/work/runs/screen": "screen", "/work/runs/screen_low": "screen_lowdata",
}
# the second part of ensemble_per_seed was seed 1 of the screen's base (its records are the same run's)
CONTEXT = {("ensemble_per_seed", "/work/runs/ens_s1"): "ensemble_per_seed"}
SCRATCH = ("/work/runs/", "/tmp/", "/work/")  # a benchmark's scratch folder: named from there on
REPO = "/work/main/"  # the checkout a command line was run in


def run_folder(f: Path, results: Path) -> Path:
    for d in f.parents:
        if (d / "experiment.json").is_file() or (d / "screen.json").is_file():
            return d
        if d == results:
            break
    return f.parent


MADE_LONGEST_FIRST = sorted(MADE_IN.items(), key=lambda kv: -len(kv[0]))


def rewrite_path(s: str, root: Path, top: str, results: Path, refs: dict[str, str]) -> str:
    if s.startswith(REPO) or f" {REPO}" in s:  # a command line as it was run in the checkout
        return s.replace(REPO, "")
    if not s.startswith("/") or " " in s:
        return s
    if s in refs or any(s.startswith(k + "/") for k in refs):
        return portable(s, root, refs)
    for made, here in MADE_LONGEST_FIRST:
        if s == made or s.startswith(made + "/"):
            here = CONTEXT.get((top, made), here)
            return os.path.relpath(results / here / s[len(made):].lstrip("/"), root).replace(os.sep, "/")
    for prefix in SCRATCH:
        if s.startswith(prefix):
            return s[len(prefix):]
    return s


def rewrite(obj, fix):
    if isinstance(obj, str):
        return fix(obj) if "/" in obj else obj
    if isinstance(obj, dict):
        return {k: rewrite(v, fix) for k, v in obj.items()}
    if isinstance(obj, list):
        return [rewrite(v, fix) for v in obj]
    return obj


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", default="benchmarks/results")
    ap.add_argument("--objects-dir", action="append", default=[], help="an objects folder the records name (repeatable)")
    ap.add_argument("--objects-as", action="append", default=[], metavar="PATH",
                    help="the absolute path that folder had where the records were made, one per --objects-dir")
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args()
    results = Path(args.results).resolve()
    refs: dict[str, str] = {}
    for i, d in enumerate(args.objects_dir):
        ref = folder_refs(d)[str(Path(d).resolve())]
        refs[str(Path(d).resolve())] = ref
        if i < len(args.objects_as):
            refs[args.objects_as[i]] = ref
    left, changed = [], 0
    for f in sorted(results.rglob("*.json")):
        text = f.read_text()
        data = json.loads(text)
        if args.check:
            left += [f"{f.relative_to(results)}: {x}" for x in absolute_paths(data)[:1]]
            continue
        root = run_folder(f, results)
        top = root.relative_to(results).parts[0] if root != results else ""
        new = data
        if f.name == "experiment.json" and isinstance(data.get("parts"), list):  # a merge's parts, by the name of their folder
            new = {**data, "parts": [{**x, "folder": x["folder"].rstrip("/").rsplit("/", 1)[-1]}
                                     if str(x.get("folder", "")).startswith("/") else x for x in data["parts"]]}
        new = rewrite(new, lambda s, root=root, top=top: rewrite_path(s, root, top, results, refs))
        if new != data:
            indent = None if not text.startswith(("{\n", "[\n")) else 2 if text[2:4] == "  " else 1  # as it was written
            keep_order = json.dumps(new, indent=indent, ensure_ascii="\\u" in text)
            f.write_text(keep_order + ("\n" if text.endswith("\n") else ""))
            changed += 1
    if args.check:
        print("\n".join(left[:20]) or "no record holds an absolute path")
        sys.exit(1 if left else 0)
    print(f"rewrote {changed} records under {results}")


if __name__ == "__main__":
    main()
