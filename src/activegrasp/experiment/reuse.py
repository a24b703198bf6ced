"""A part run after another on the same machine takes the other's shared stages instead of rebuilding them
(``activegrasp experiment --part seed-K --reuse DIR``)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from activegrasp.errors import InputError
from activegrasp.experiment.config import EXPERIMENT_FORMAT, EXPERIMENT_FORMAT_VERSION
from activegrasp.experiment.reading import read_json
from activegrasp.portable import with_refs
from activegrasp.provenance import code_of


class ReusedPart:
    """An earlier part's folder whose shared stages this part copies instead of running them again: the same
    settings but for the part (and the seeds), the same code. Its files are copied (hard-linked where the file
    system allows), its records taken with their paths moved here and ``reused_from`` naming the folder."""

    def __init__(self, path: str | Path, config: dict, code: dict) -> None:
        config = json.loads(json.dumps(config, sort_keys=True, default=str))  # as stored
        self.root = Path(path)
        meta_file = self.root / "experiment.json"
        hint = "--reuse names an earlier part's folder of this experiment"
        meta, stages = read_json(meta_file, hint=hint), read_json(self.root / "stages.json", hint=hint)
        if meta.get("format") != EXPERIMENT_FORMAT or meta.get("format_version") != EXPERIMENT_FORMAT_VERSION:
            raise InputError(f"--reuse {path}: not an experiment folder of format {EXPERIMENT_FORMAT_VERSION}")
        theirs = with_refs(meta.get("config") or {})
        diff = sorted(k for k in set(theirs) | set(config) if k not in ("part", "seeds") and theirs.get(k) != config.get(k))
        if diff:
            raise InputError(f"--reuse {path} was run with other settings (differs in: {', '.join(diff)}); reuse a part of this experiment")
        if theirs.get("part") == "merged":
            raise InputError(f"--reuse {path} is a merge (records only); reuse a part's own folder")
        if code_of(meta.get("provenance") or {}) != code:
            raise InputError(f"--reuse {path} came from other code (src tree {code_of(meta.get('provenance') or {})['src_tree']}, "
                             f"this {code['src_tree']}); reuse a part run on the same code")
        self.stages = stages

    def take(self, name: str, files, root: Path) -> dict | None:
        """Stage ``name``'s record with its files (paths relative to the folder) copied into ``root``, or None
        when the earlier part has not finished it (or lost a file)."""
        rec = self.stages.get(name)
        if not isinstance(rec, dict) or any(not (self.root / f).is_file() for f in files(rec)):
            return None
        for f in files(rec):
            dst = root / f
            dst.parent.mkdir(parents=True, exist_ok=True)
            tmp = dst.with_name(dst.name + ".reuse-tmp")
            tmp.unlink(missing_ok=True)
            try:
                os.link(self.root / f, tmp)
            except OSError:
                shutil.copyfile(self.root / f, tmp)
            os.replace(tmp, dst)
        src = str(self.root.resolve())
        moved = {k: (str(root.resolve()) + v[len(src):] if isinstance(v, str) and v.startswith(src) else v) for k, v in rec.items()}
        return {**moved, "reused_from": src}
