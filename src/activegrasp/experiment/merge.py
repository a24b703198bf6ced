"""One experiment from its parts: ``activegrasp report --merge PART ... --out DIR``.

A paper-scale experiment too long for one machine or one session runs as parts (``experiment --part
seed-K``, ``ablations``, ``variance``), each in its own folder, side by side or one after another, on
one machine or several. The merge takes a part only when it is finished (its run wrote the ``finished``
record: every stage of its kind ran) and clean (every stage ran from one committed ``src/`` tree, the same
for all parts), and only parts that hold disjoint shares of the experiment (a seed, or a study, at most
once). Stages that several parts run (the heuristic data and evaluation, the seed-0 models that other
parts rebuild) must come out the same when the parts ran on machines of the same arithmetic
(:func:`activegrasp.provenance.same_arithmetic`): there a difference is a bug. From machines of other
CPUs, kernels or thread counts they may differ (contact simulation amplifies last bits): then each part
keeps its own heuristic evaluation, paired with its own seeds (the report's heuristic row pools them), the
first copy of the other shared stages stands in the records, and each part's own heuristic data is named
in its part record. The records (not models, observations or datasets) are copied into one folder whose
report covers them all; that folder can be merged again with parts run later. The folder lists the files
it wrote; a merge into it removes those and refuses to touch anything else.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from activegrasp.errors import InputError
from activegrasp.experiment.config import EXPERIMENT_FORMAT, EXPERIMENT_FORMAT_VERSION
from activegrasp.experiment.layout import FINISHED, MACHINES, META_KINDS, Layout
from activegrasp.experiment.reading import read_json
from activegrasp.outputs import OwnedFolder, is_png, write_text_atomic
from activegrasp.portable import FOLDER_SETTINGS, folder_refs, portable, with_refs
from activegrasp.provenance import code_of

RECORD_SUFFIXES = (".json", ".jsonl", ".png", ".csv")
"""What a merge copies: records and pictures; never models (.pt), datasets (.h5) or stored observations."""
SKIPPED_DIRS = ("observations", "encoders", "heuristic")
WRITTEN_FILES = ("experiment.json", "stages.json", "entropy.json", "report.md", "report.html", "report.json")
"""The files of a merged folder that the merge (or its report) writes itself, never copies."""
SAME_IN_EVERY_PART = {
    "heuristic": ("n_scenes", "n_grasps", "n_success", "n_infeasible"),
    "learn": ("encoder", "heldout.roc_auc", "heldout.ece", "n_train_grasps"),
    "eval": ("successes", "n", "n_objects"),
}
"""The fields of a stage record that two parts running the same stage must agree on (its times and paths differ)."""
MERGED_PART = "merged"


def _read(path: Path) -> dict:
    return read_json(path, hint="is its folder an experiment part (activegrasp experiment --part)?")


def _shared(rec: dict) -> bool:
    """Whether several parts run this stage: the heuristic data and evaluation, and the seed-0 models that the
    other seeds' parts (one encoder per experiment) and the studies rebuild."""
    kind = rec.get("kind")
    return kind == "heuristic" or (kind == "eval" and rec.get("method") == "heuristic") or \
        (kind == "learn" and rec.get("seed_index") == 0 and rec.get("method") in ("initial", "passive"))


def _covers(part: str, seeds: int) -> set[str]:
    """The shares of the experiment that a part holds: seeds and studies."""
    if part == "all":
        return {f"seed-{k}" for k in range(seeds)} | ({"ablations"} | ({"variance"} if seeds > 1 else set()))
    return {part}


def _seeds(covers) -> list[int]:
    return sorted(int(c[5:]) for c in covers if c.startswith("seed-"))


@dataclass
class _Input:
    """One folder given to the merge: a part, or an earlier merge (whose parts join this one)."""

    folder: Path
    meta: dict
    stages: dict
    parts: list[dict] = field(default_factory=list)  # the part records it contributes
    machines: dict = field(default_factory=dict)

    @property
    def covers(self) -> set[str]:
        return {c for p in self.parts for c in p["covers"]}

    @property
    def name(self) -> str:
        return self.parts[0]["part"] if self.meta["config"].get("part") != MERGED_PART else MERGED_PART


def _load_input(f: Path, base: dict, code: dict | None, allow_dirty: bool) -> _Input:
    meta = _read(f / "experiment.json")
    if meta.get("format") != EXPERIMENT_FORMAT or meta.get("format_version") != EXPERIMENT_FORMAT_VERSION:
        raise InputError(f"{f} is not an experiment folder of format {EXPERIMENT_FORMAT_VERSION}")
    cfg = with_refs(meta.get("config") or {})
    diff = sorted(k for k in set(base) | set(cfg) if k != "part" and base.get(k) != cfg.get(k))
    if diff:
        raise InputError(f"part {f} was run with other settings than the first part (differs in: {', '.join(diff)}); "
                         "merge only parts of one experiment")
    mine = code_of(meta.get("provenance") or {})
    if code is not None and mine["src_tree"] != code["src_tree"]:
        raise InputError(f"part {f} came from other code (src tree {mine['src_tree']}) than the first part (src tree "
                         f"{code['src_tree']}); rerun it on the same code")
    if mine["dirty"] and not allow_dirty:
        raise InputError(f"part {f} ran from a tree with uncommitted changes in src/; rerun it from a clean checkout "
                         "(or merge work in progress with --allow-dirty)")
    st = _read(f / "stages.json") if (f / "stages.json").is_file() else {}
    inp = _Input(f, meta, {k: v for k, v in st.items() if isinstance(v, dict)})
    if cfg.get("part") == MERGED_PART:  # an earlier merge (a committed records folder)
        inner = meta.get("parts")
        if not isinstance(inner, list) or not inner or not all(isinstance(x, dict) and x.get("finished") is True
                                                               and isinstance(x.get("covers"), list) for x in inner):
            raise InputError(f"{f / 'experiment.json'} is a merge made before parts recorded that they finished; merge its "
                             "part folders instead")
        if not allow_dirty and any((x.get("provenance") or {}).get("git_dirty") for x in inner):
            raise InputError(f"{f} merges a part run from uncommitted changes (merged with --allow-dirty); merge clean parts")
        inp.parts, inp.machines = inner, dict(meta.get("machines") or {})
        return inp
    part = cfg.get("part") or "all"
    fin = st.get(FINISHED)
    if not isinstance(fin, dict):
        raise InputError(f"part {f} ({part}) is unfinished (no '{FINISHED}' record in its stages.json): run its "
                         f"activegrasp experiment command again to finish it, then merge")
    missing = [s for s in fin.get("stages", []) if s not in st]
    if missing:
        raise InputError(f"part {f} ({part}) is damaged: stage {missing[0]} of its finished record is not in its stages.json")
    for key, rec in inp.stages.items():
        if rec.get("kind") in META_KINDS or "reused_from" in rec:
            continue
        c = rec.get("code")
        if not isinstance(c, dict):
            raise InputError(f"part {f}: stage {key} does not name its code (made by an older activegrasp); rerun the part")
        if (c.get("dirty") and not allow_dirty) or c.get("src_tree") != mine["src_tree"]:
            raise InputError(f"part {f}: stage {key} ran from {'uncommitted changes' if c.get('dirty') else 'other code'} "
                             f"(src tree {c.get('src_tree')}); rerun the part from one clean checkout")
    inp.machines = dict((st.get(MACHINES) or {}).get("machines") or {})
    core = [r for r in inp.stages.values() if r.get("kind") not in META_KINDS]
    # the folder it ran in by name: its absolute path means nothing on another machine
    inp.parts = [{"part": part, "folder": f.resolve().name, "provenance": meta.get("provenance"), "finished": True,
                  "covers": sorted(_covers(part, int(cfg.get("seeds") or 1))),
                  "machines": sorted({r["machine"] for r in core if r.get("machine")}),
                  "heuristic_successes": [r.get("n_success") for r in core if r.get("kind") == "heuristic"],
                  "wall_time_s": round(sum(float(r.get("wall_time_s") or 0) for r in core if "reused_from" not in r), 1),
                  "stages": len(core)}]
    return inp


def _clear_target(out: Path, meta_file: Path) -> None:
    """An earlier merge in ``out``: every file there is one it wrote (its list), its report's or a figure; those
    are removed. Anything else there is refused by name."""
    if not out.is_dir() or not any(out.iterdir()):
        return
    try:
        listed = json.loads(meta_file.read_text()).get("files")
    except (OSError, ValueError, UnicodeDecodeError, AttributeError):
        listed = None
    if not isinstance(listed, list):
        raise InputError(f"--out {out} holds a merge made before merges listed their files; give a new folder")
    ours = {out / x for x in listed} | {out / x for x in WRITTEN_FILES}
    for p in sorted(out.rglob("*")):
        if p.is_file() and p not in ours and not (p.parent == out / "figures" and is_png(p)):
            raise InputError(f"--out {out} holds {p.relative_to(out)}, which no merge wrote; give a new folder")
    for p in sorted(out.rglob("*")):
        if p.is_file() and p != meta_file:
            p.unlink()
    for p in sorted((d for d in out.rglob("*") if d.is_dir()), key=lambda d: -len(d.parts)):
        if not any(p.iterdir()):
            p.rmdir()


def merge_parts(parts: list[str | Path], out: str | Path, allow_dirty: bool = False) -> dict:
    """Check ``parts`` against each other and write their merged records into ``out`` (new, or a merge of
    these same settings made before, whose files are replaced); returns what was merged. The report is written
    by the caller. ``allow_dirty``: take parts run from uncommitted changes (their records say so)."""
    if len(parts) < 1:
        raise InputError("--merge needs at least one experiment part folder")
    folders = [Path(p) for p in parts]
    if len({f.resolve() for f in folders}) != len(folders):
        raise InputError("--merge names a part folder twice")
    out = Path(out)
    if any(out.resolve() == f.resolve() or f.resolve() in out.resolve().parents for f in folders):
        raise InputError(f"--out {out} is one of the parts or inside one; give a new folder")
    first = _read(folders[0] / "experiment.json")
    base = {k: v for k, v in with_refs(first.get("config") or {}).items() if k != "part"}
    code = code_of(first.get("provenance") or {})
    inputs = [_load_input(f, base, code, allow_dirty) for f in folders]
    held: dict[str, Path] = {}
    for inp in inputs:
        for c in sorted(inp.covers):
            if c in held:
                raise InputError(f"{inp.folder} and {held[c]} both hold {c}; merge each seed and study once")
            held[c] = inp.folder
    machines = {k: v for inp in inputs for k, v in inp.machines.items()}

    # the shared stages: one copy where the parts agree; per part where machines of other arithmetic disagree
    stages: dict[str, dict] = {}
    origin: dict[str, _Input] = {}
    differ: list[str] = []
    for inp in inputs:
        for key, rec in inp.stages.items():
            if rec.get("kind") in META_KINDS:
                continue
            rec = {**rec, "part": rec.get("part", inp.name) if inp.name == MERGED_PART else inp.name}
            if key not in stages:
                stages[key], origin[key] = rec, inp
                continue
            if rec.get("kind") == "entropy":  # each part's table of its own runs: entropy.json is merged by run below
                stages[key] = {**stages[key], "runs": sorted(set(stages[key].get("runs", [])) | set(rec.get("runs", [])))}
                continue
            if not (_shared(rec) and _shared(stages[key])):
                raise InputError(f"{inp.folder} and {origin[key].folder} both hold stage {key}; merge each seed and study once")
            a = stages[key]
            bad = [x for x in SAME_IN_EVERY_PART.get(rec.get("kind"), ()) if a.get(x) != rec.get(x)]
            if not bad:
                continue
            if a.get("machine") and a.get("machine") == rec.get("machine"):
                raise InputError(f"stage {key} came out differently in {inp.folder} and {origin[key].folder} ({bad[0]}: "
                                 f"{rec.get(bad[0])!r} vs {a.get(bad[0])!r}) on machines of the same arithmetic; the parts do "
                                 "not reproduce each other")
            differ.append(key)
            if rec.get("kind") == "learn" and "seed-0" in inp.covers:  # the seed that owns the model stands for it
                stages[key], origin[key] = rec, inp
    per_seed = any(stages[k].get("kind") == "eval" for k in differ) or any(
        r.get("kind") == "eval" and r.get("method") == "heuristic" and r.get("seed_index") is not None for r in stages.values())

    config = {**base, "part": MERGED_PART}
    owned = OwnedFolder(out, "experiment.json", EXPERIMENT_FORMAT, EXPERIMENT_FORMAT_VERSION, "activegrasp report --merge", key="config")
    owned.check(config)
    _clear_target(out, owned.marker)
    owned.open()
    layout = Layout(out)
    written: set[Path] = set()
    refs = folder_refs(*[(inp.meta.get("config") or {}).get(k) for inp in inputs for k in FOLDER_SETTINGS])

    def copy(src: Path, dst: Path, root: Path) -> None:
        """A record copied with its paths made portable (relative to the part's folder, whose layout the merge keeps)."""
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.suffix == ".json":
            try:
                data = json.loads(src.read_text())
            except (OSError, ValueError, UnicodeDecodeError):
                raise InputError(f"{src} is not a readable record; rerun the part it belongs to") from None
            write_text_atomic(dst, json.dumps(portable(data, root, refs), indent=1, default=str))
        else:
            shutil.copyfile(src, dst)
        written.add(dst)

    heuristic_files: set[Path] = set()
    if per_seed:  # each seed paired with the heuristic run of its own part
        for key in [k for k, r in stages.items() if r.get("kind") == "eval" and r.get("method") == "heuristic" and r.get("seed_index") is None]:
            stages.pop(key)
        for inp in inputs:
            for rec in [r for r in inp.stages.values() if r.get("kind") == "eval" and r.get("method") == "heuristic"
                        and r.get("seed_index") is None]:
                src = Layout(inp.folder).eval_file(rec["test_set"], "heuristic", None)
                heuristic_files.add(src)
                for k in _seeds(inp.covers):
                    if layout.eval_stage(rec["test_set"], "heuristic", k) not in stages:
                        stages[layout.eval_stage(rec["test_set"], "heuristic", k)] = {**rec, "seed_index": k, "part": inp.name}
                        origin[layout.eval_stage(rec["test_set"], "heuristic", k)] = inp
                        copy(src, layout.eval_file(rec["test_set"], "heuristic", k), inp.folder)
    entropy: dict[str, dict] = {}
    for inp in inputs:
        for src in sorted(inp.folder.rglob("*")):
            rel = src.relative_to(inp.folder)
            if not src.is_file() or src.suffix not in RECORD_SUFFIXES or rel.parts[0] in SKIPPED_DIRS or \
                    (len(rel.parts) == 1 and rel.name in WRITTEN_FILES) or src in heuristic_files or out / rel in written:
                continue  # (a file two parts both hold: a shared stage's, the first copy stands)
            copy(src, out / rel, inp.folder)
        if (inp.folder / "entropy.json").is_file():
            for key, val in _read(inp.folder / "entropy.json").items():
                entropy.setdefault(key, val)
    part_records = [p for inp in inputs for p in inp.parts]
    files = sorted(str(p.relative_to(out)) for p in written)
    # paths in the records point into the parts' folders: the report reads through the layout, not them
    stages = {k: portable(r, origin[k].folder if k in origin else out, refs) for k, r in stages.items()}
    write_text_atomic(out / "stages.json", json.dumps(stages, indent=1, default=str))
    write_text_atomic(out / "entropy.json", json.dumps(entropy, indent=1, default=str))
    write_text_atomic(owned.marker, json.dumps({"format": EXPERIMENT_FORMAT, "format_version": EXPERIMENT_FORMAT_VERSION,
                                                "config": config, "provenance": first.get("provenance"), "parts": part_records,
                                                "machines": machines, "heuristic_per_seed": per_seed,
                                                "differ_by_machine": sorted(set(differ)), "files": files},
                                               indent=1, sort_keys=True))
    return {"out": str(out), "parts": part_records, "stages": len(stages), "files_copied": len(files),
            "differ_by_machine": sorted(set(differ)), "heuristic_per_seed": per_seed}

