"""The folder of one active-learning run: what is in it, and the rule that it is never mixed up.

A run folder holds ``run.json`` (what this run is: its resolved configuration, a hash of the
initial model's weights and the SHA-256 of the heuristic datasets), ``active.h5`` (the queries, the ``collect`` format),
``bandit.jsonl`` (every bandit decision), ``checkpoints/round_NNNN.pt``, ``arms.json``,
``rounds.json`` and ``final.pt``. A folder that holds files but no ``run.json`` of this kind was
not written by ``activegrasp active`` and is refused; one made with other settings is refused too.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from activegrasp.errors import InputError
from activegrasp.outputs import write_text_atomic

RUN_FORMAT = "activegrasp.active_run"
RUN_FORMAT_VERSION = 1


class RunFolderError(InputError):
    """A run folder that this run cannot use."""


class RunFolder:
    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)

    def file(self, name: str) -> Path:
        return self.path / name

    def checkpoint(self, round_done: int) -> Path:
        return self.path / "checkpoints" / f"round_{round_done:04d}.pt"

    def completed_checkpoints(self) -> int:
        """How many consecutive round checkpoints (1, 2, ...) are present."""
        k = 0
        while self.checkpoint(k + 1).is_file():
            k += 1
        return k

    def open(self, identity: dict) -> bool:
        """Create the folder for ``identity``, or check that it holds this same run. Returns True
        when the run is new."""
        p = self.path
        if p.exists() and not p.is_dir():
            raise RunFolderError(f"{p} is a file, not a run folder; give a new or an existing run folder")
        meta = p / "run.json"
        if p.is_dir() and any(p.iterdir()):
            if not meta.is_file():
                raise RunFolderError(f"{p} holds files that activegrasp active did not write; give an empty or new folder")
            try:
                stored = json.loads(meta.read_text())
            except (OSError, ValueError):
                raise RunFolderError(f"{meta} is not a readable run description") from None
            if not isinstance(stored, dict) or stored.get("format") != RUN_FORMAT:
                raise RunFolderError(f"{meta} is not an activegrasp active run ({RUN_FORMAT!r})")
            if stored.get("format_version") != RUN_FORMAT_VERSION:
                raise RunFolderError(f"{meta} has run format version {stored.get('format_version')!r}; this reads {RUN_FORMAT_VERSION}")
            want = json.loads(json.dumps(identity, sort_keys=True))
            if stored.get("run") != want:
                have = stored.get("run") or {}
                diff = sorted(k for k in set(have) | set(want) if have.get(k) != want.get(k))
                raise RunFolderError(f"{p} holds a run made with other settings (differs in: {', '.join(diff)}); "
                                     "use another --out")
            return False
        (p / "checkpoints").mkdir(parents=True, exist_ok=True)
        write_text_atomic(meta, json.dumps({"format": RUN_FORMAT, "format_version": RUN_FORMAT_VERSION, "run": identity},
                                           indent=1, sort_keys=True))
        return True

    def write_json(self, name: str, obj) -> None:
        write_text_atomic(self.path / name, json.dumps(obj, indent=1, sort_keys=True))
