"""One experiment from its parts: ``activegrasp report --merge PART ... --out DIR``.

A paper-scale experiment too long for one machine or one session runs as parts (``experiment --part
seed-K``, ``ablations``, ``variance``), each in its own folder, side by side or one after another. The
merge checks that every part came from the same settings and the same code (package version and git
commit), that the stages two parts both ran (the heuristic data and evaluation, the seed-0 models that
the studies rebuild) came out the same, and copies the parts' records, not their models, observations
or datasets, into one records folder whose report covers them all. That folder is small: it is what a
run commits, and it can be merged again with parts run later (a split run across sessions or machines).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from activegrasp.errors import InputError
from activegrasp.experiment.config import EXPERIMENT_FORMAT, EXPERIMENT_FORMAT_VERSION
from activegrasp.outputs import OwnedFolder, write_text_atomic

RECORD_SUFFIXES = (".json", ".jsonl", ".png", ".csv")
"""What a merge copies: records and pictures; never models (.pt), datasets (.h5) or stored observations."""
SKIPPED_DIRS = ("observations", "encoders", "heuristic")
SKIPPED_FILES = ("experiment.json", "stages.json", "entropy.json", "report.md", "report.html", "report.json")
SAME_IN_EVERY_PART = {
    "heuristic": ("n_scenes", "n_grasps", "n_success", "n_infeasible"),
    "learn": ("encoder", "heldout.roc_auc", "heldout.ece", "n_train_grasps"),
    "eval": ("successes", "n", "n_objects"),
}
"""The fields of a stage record that two parts running the same stage must agree on (its times and paths differ)."""
MERGED_PART = "merged"


def _read(path: Path) -> dict:
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        raise InputError(f"{path} is missing or not JSON: is its folder an experiment part (activegrasp experiment --part)?") from None
    if not isinstance(d, dict):
        raise InputError(f"{path} is not what activegrasp experiment writes")
    return d


def _code(prov: dict) -> tuple:
    """What "the same code" means for two parts: the package version and git's hash of the committed src/ tree
    (two commits that changed only tests or documents run the same code), or the commit where no tree was recorded."""
    return prov.get("package_version"), prov.get("src_tree") or prov.get("git_commit")


def merge_parts(parts: list[str | Path], out: str | Path) -> dict:
    """Check ``parts`` against each other and write their merged records into ``out`` (new, or a merge of
    these same parts made before); returns what was merged. The report is written by the caller."""
    if len(parts) < 1:
        raise InputError("--merge needs at least one experiment part folder")
    folders = [Path(p) for p in parts]
    if len({f.resolve() for f in folders}) != len(folders):
        raise InputError("--merge names a part folder twice")
    metas = []
    for f in folders:
        meta = _read(f / "experiment.json")
        if meta.get("format") != EXPERIMENT_FORMAT or meta.get("format_version") != EXPERIMENT_FORMAT_VERSION:
            raise InputError(f"{f} is not an experiment folder of format {EXPERIMENT_FORMAT_VERSION}")
        metas.append(meta)
    base = {k: v for k, v in metas[0]["config"].items() if k != "part"}
    code = metas[0].get("provenance", {})
    names: list[list[str]] = []  # the parts each input holds: itself, or those an earlier merge holds
    for f, meta in zip(folders, metas, strict=True):
        cfg = meta["config"]
        diff = sorted(k for k in set(base) | set(cfg) if k != "part" and base.get(k) != cfg.get(k))
        if diff:
            raise InputError(f"part {f} was run with other settings than {folders[0]} (differs in: {', '.join(diff)}); "
                             "merge only parts of one experiment")
        prov = meta.get("provenance", {})
        if _code(prov) != _code(code):
            raise InputError(f"part {f} came from other code (commit {prov.get('git_commit')}, src tree {prov.get('src_tree')}, version "
                             f"{prov.get('package_version')}) than {folders[0]} (commit {code.get('git_commit')}, src tree "
                             f"{code.get('src_tree')}); rerun it on the same code")
        if cfg.get("part") == MERGED_PART:  # an earlier merge (a committed records folder): its parts join this one
            inner = meta.get("parts")
            if not isinstance(inner, list) or not inner or not all(isinstance(x, dict) and isinstance(x.get("part"), str) for x in inner):
                raise InputError(f"{f / 'experiment.json'} is a merge that names no parts; merge its part folders instead")
            names.append([x["part"] for x in inner])
        else:
            names.append([cfg.get("part") or "all"])
    flat = [n for ns in names for n in ns]
    if len(set(flat)) != len(flat):
        raise InputError(f"two inputs hold the same part ({', '.join(sorted({n for n in flat if flat.count(n) > 1}))})")

    stages: dict[str, dict] = {}
    origin: dict[str, str] = {}
    entropy: dict[str, dict] = {}
    part_records = []
    for f, meta, held in zip(folders, metas, names, strict=True):
        name = held[0] if len(held) == 1 and meta["config"].get("part") != MERGED_PART else MERGED_PART
        st = _read(f / "stages.json") if (f / "stages.json").is_file() else {}
        for key, rec in st.items():
            if key in stages:
                fields = SAME_IN_EVERY_PART.get(rec.get("kind"), ())
                a, b = stages[key], rec
                bad = [x for x in fields if a.get(x) != b.get(x)]
                if bad:
                    raise InputError(f"stage {key} came out differently in part {f} ({name}) and part {origin[key]} "
                                     f"({bad[0]}: {b.get(bad[0])!r} vs {a.get(bad[0])!r}); the parts do not reproduce each other")
                continue
            stages[key], origin[key] = ({**rec, "part": name} if name != MERGED_PART else rec), str(f)
        if (f / "entropy.json").is_file():
            for key, val in _read(f / "entropy.json").items():
                entropy.setdefault(key, val)
        if name == MERGED_PART:
            part_records.extend(meta["parts"])
        else:
            part_records.append({"part": name, "folder": str(f.resolve()), "provenance": meta.get("provenance"),
                                 "wall_time_s": round(sum(float(r.get("wall_time_s") or 0) for r in st.values()), 1),
                                 "stages": len(st)})

    config = {**base, "part": MERGED_PART}
    owned = OwnedFolder(out, "experiment.json", EXPERIMENT_FORMAT, EXPERIMENT_FORMAT_VERSION, "activegrasp report --merge", key="config")
    owned.check(config, extra={"provenance": code, "parts": part_records})
    out = Path(out)
    if any(out.resolve() == f.resolve() or f.resolve() in out.resolve().parents for f in folders):
        raise InputError(f"--out {out} is one of the parts or inside one; give a new folder")
    owned.open()
    # the stored identity keeps the first merge's parts: write them anew (a merge of more parts is a new folder)
    write_text_atomic(out / "experiment.json", json.dumps({"format": EXPERIMENT_FORMAT, "format_version": EXPERIMENT_FORMAT_VERSION,
                                                            "config": config, "provenance": code, "parts": part_records},
                                                           indent=1, sort_keys=True))
    copied, written = 0, set()
    for f in folders:
        for src in sorted(f.rglob("*")):
            rel = src.relative_to(f)
            if not src.is_file() or src.suffix not in RECORD_SUFFIXES or rel.parts[0] in SKIPPED_DIRS or \
                    (len(rel.parts) == 1 and rel.name in SKIPPED_FILES):
                continue
            dst = out / rel
            if dst in written:
                continue  # the same record from an earlier part (a shared stage, checked above)
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
            written.add(dst)
            copied += 1
    # paths in the records point into the parts' folders: the report reads through the layout, not them
    write_text_atomic(out / "stages.json", json.dumps(stages, indent=1, default=str))
    write_text_atomic(out / "entropy.json", json.dumps(entropy, indent=1, default=str))
    return {"out": str(out), "parts": part_records, "stages": len(stages), "files_copied": copied}
