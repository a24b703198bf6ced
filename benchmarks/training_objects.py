"""Real training objects (issue 49, lever 3): models trained on heuristic grasps of the generated catalogue, of real
scanned meshes, or of both half and half, at the same budget, side by side on the same scenes.

``run``: the scan folders given (``--scans``, e.g. the KIT and ContactDB folders of ``../shared/objects``) gathered
into one folder of links (``DIR/scans``, one merged manifest), leaving out every scan named like a built-in or test
object; the experiment on them leaves out every scan shaped like a test object (:mod:`activegrasp.sim.resemblance`).
Heuristic sets are collected on the generated catalogue (``DIR/generated``, the experiment's own sets) and on the
scans (``DIR/scanned``), ``--sets`` of each, and per seed three models are trained as the experiment trains its
passive models, each on ``--sets`` sets' worth of grasps: ``generated`` (its sets), ``scans`` (the scans' sets),
``mixed`` (the first half of each). Every model trains its own autoencoder and holds out the same objects (seed 0's
fifth of the catalogue and of the scans), and is evaluated on both held-out sets (where an arm is *chosen*) and on
the test sets (reported), with the experiment's scenes and planner. Every stage is recorded; a killed run goes on.

``pool``: per set (and pooled over the held-out sets and over the test sets), each arm's success and its paired
difference from ``generated``; report.json/md/html in ``--out``.

    python benchmarks/training_objects.py run --out runs/training_objects --scans ../shared/objects/kit,../shared/objects/contactdb \\
        --objects-dir ../shared/objects/ycb --seeds 0,1,2
    python benchmarks/training_objects.py pool runs/training_objects --out benchmarks/results/training_objects
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import _levers

ARMS = ("generated", "scans", "mixed")
HELD = ("heldout_generated", "heldout_scans")


def gather_scans(folders: list[Path], out: Path, taken: set[str]) -> dict:
    """One folder of links to every scan of ``folders`` (their manifests merged), none named as in ``taken``;
    what was gathered and what was left out by name."""
    from activegrasp.sim.mesh_objects import MESH_EXTS

    out.mkdir(parents=True, exist_ok=True)
    manifest, gathered, by_name = {}, [], []
    for folder in folders:
        entries = json.loads((folder / "objects.json").read_text()).get("objects", {}) if (folder / "objects.json").is_file() else {}
        for sub in sorted(p for p in folder.iterdir() if p.is_dir()):
            if not any(f.suffix.lower() in MESH_EXTS for f in sub.iterdir()):
                continue
            if sub.name in taken or sub.name in gathered:
                by_name.append(sub.name)
                continue
            link = out / sub.name
            if not link.exists():
                os.symlink(sub.resolve(), link)
            if sub.name in entries:
                manifest[sub.name] = entries[sub.name]
            gathered.append(sub.name)
    (out / "objects.json").write_text(json.dumps({"objects": manifest}, indent=1))
    return {"gathered": gathered, "left_out_by_name": by_name, "from": [str(f.resolve()) for f in folders]}


def _held(exp) -> tuple[str, ...]:
    from activegrasp.training.train import split_objects

    return tuple(split_objects(sorted(exp.train_objects), exp.train_config(0))[1])


def run(args) -> None:
    from activegrasp.sim.catalogue import ObjectRegistry

    root, seeds = Path(args.out), [int(v) for v in args.seeds.split(",")]
    folders = [Path(p) for p in args.scans.split(",")]
    for f in folders:
        if not f.is_dir():
            raise SystemExit(f"--scans: {f} is not a folder")
    taken = set(ObjectRegistry.default(args.objects_dir).names())
    scans_dir = root / "scans"
    gathered = gather_scans(folders, scans_dir, taken)
    common = {"seeds": max(seeds) + 1}
    gen = _levers.experiment(root / "generated", args.scale, args.workers, args.objects_dir, **common)
    scn = _levers.experiment(root / "scanned", args.scale, args.workers, args.objects_dir, train_objects_dir=str(scans_dir.resolve()),
                             **common)
    held_gen, held_scn = _held(gen), _held(scn)
    heldout = {HELD[0]: (held_gen, None), HELD[1]: (held_scn, str(scans_dir.resolve()))}
    (root / "study.json").write_text(json.dumps({
        "study": "training_objects", "scale": args.scale, "sets": args.sets, "seeds": seeds, "scans": gathered,
        "left_out_resembling_test": scn.left_out, "heldout": {k: list(v[0]) for k, v in heldout.items()},
        "n_train_objects": {"generated": len(gen.train_objects) - len(held_gen), "scans": len(scn.train_objects) - len(held_scn)}},
        indent=1))
    half = args.sets // 2
    with gen.rt.session():
        sets = {}
        for name, exp in (("generated", gen), ("scans", scn)):
            exp.sz = dataclasses.replace(exp.sz, n_sets=args.sets)
            sets[name] = [str(p) for p in exp.heuristic_data()]
        data = {"generated": (gen, sets["generated"], held_gen), "scans": (scn, sets["scans"], held_scn),
                "mixed": (gen, sets["generated"][:half] + sets["scans"][:args.sets - half], held_gen + held_scn)}
        for arm in ARMS:
            exp, files, held = data[arm]
            for k in seeds:
                model = exp.layout.root / "models" / f"{arm}_s{k}.pt"
                cfg = dataclasses.replace(exp.train_config(k), heldout_objects=held)
                exp.stage(f"learn_{arm}_s{k}", lambda files=files, model=model, cfg=cfg: _levers.train(files, model, cfg),
                          kind="learn", method=arm, seed_index=k)
                _levers.evaluations(exp, f"{arm}_s{k}", model, heldout=heldout)


def pool(args) -> None:
    root = Path(args.folder)
    study = json.loads((root / "study.json").read_text())
    seeds = study["seeds"]
    where = {"generated": root / "generated", "scans": root / "scanned", "mixed": root / "generated"}
    sets = sorted({p.name for p in (root / "generated" / "eval").iterdir() if p.is_dir()})
    keyed = {t: {a: {} for a in ARMS} for t in sets}
    for t in sets:
        for a in ARMS:
            for k in seeds:
                f = where[a] / "eval" / t / f"{a}_s{k}.json"
                if f.is_file():
                    keyed[t][a].update(_levers.scenes(f, k))

    def pooled(names):
        return {a: {(key[0], f"{t}/{key[1]}", key[2]): v for t in names for key, v in keyed[t][a].items()} for a in ARMS}

    keyed["heldout (both)"] = pooled([t for t in sets if t in HELD])
    keyed["all tests"] = pooled([t for t in sets if t not in HELD])
    table = {t: _levers.against({a: v for a, v in keyed[t].items() if v}, "generated") for t in keyed}
    report = {"study": study, "arms": list(ARMS), "reference": "generated", "choice_on": "heldout (both)", "table": table}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _levers.write_report(out, report, _markdown(report))


def _markdown(r: dict) -> str:
    s = r["study"]
    lines = ["# Real training objects against generated ones", "",
             f"Scale `{s['scale']}`, seeds {s['seeds']}, every model on {s['sets']} sets' worth of heuristic grasps: `generated` "
             f"(the catalogue, {s['n_train_objects']['generated']} training objects), `scans` ({s['n_train_objects']['scans']} "
             "real scans), `mixed` (half of each). Left out of the scans by name: "
             f"{', '.join(s['scans']['left_out_by_name']) or 'none'}; by shape (resembling a test object): "
             f"{', '.join(f'{a} ~ {chr(47).join(b)}' for a, b in s['left_out_resembling_test'].items()) or 'none'}. "
             f"The choice is read on `{r['choice_on']}`; the test sets report. Differences are paired with `generated`.", ""]
    for t, rows in r["table"].items():
        lines += [f"## {t}", "", "| arm | success [%] | 95 % interval | minus generated [pts] | interval | p | verdict |",
                  "|---|---|---|---|---|---|---|"]
        for a, row in rows.items():
            su, d = row["success"], row.get("minus_reference")
            diff = _levers.diff_cells(d)
            lines.append(f"| {a} | {100 * su['success_rate']:.1f} | [{100 * su['ci95_objects'][0]:.1f}, "
                         f"{100 * su['ci95_objects'][1]:.1f}] | " + " | ".join(diff) + " |")
        lines.append("")
    return "\n".join(lines)


def _options(r) -> None:
    r.add_argument("--scans", required=True, help="folders of scanned meshes, comma-separated")
    r.add_argument("--sets", type=int, default=10, help="heuristic sets' worth of grasps per model (10: the paper's)")
    r.add_argument("--seeds", default="0,1,2")

if __name__ == "__main__":
    _levers.main(__doc__, run, pool, _options)
